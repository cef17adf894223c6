"""Installed the way a user gets it: the wheel (``tsc-shared-control``, MIT, typed),
resolved from its own declared dependencies into a fresh venv, runs a training, the
table1 preset's launcher and the report from a folder outside the checkout, and every
console script answers ``--version`` and ``--help`` in its own name.

The dependencies come from a local wheelhouse, offline: pip cannot be relied on to
reach an index here, and a venv with ``--system-site-packages`` (or a ``.pth`` onto
this environment) would hide a dependency the wheel forgot to declare. So the
distributions this environment already has installed are packed back into wheels
(their files, as listed in their RECORD, zipped uncompressed: seconds, where
``pip wheel`` of each would rebuild from source) — the closure of every requirement
of this environment's tsc, extras and all, so the wheelhouse holds more than the
wheel declares (joblib, for one, which the dev extras bring) — and pip installs the
wheel with ``--no-index``, taking only what the wheel's metadata asks for. A wheel
that already lies in pip's ``find-links`` (torch in ``/opt/wheels`` on the project's
machines) is used from there instead of being packed again. If the wheelhouse cannot
be made, the test fails: it is never skipped.
"""

import base64
import csv
import hashlib
import io
import json
import os
import re
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.conftest import ROOT

NAME = "tsc-shared-control"  # on the package index (the name tsc there is another project's); imported as tsc
TINY = ["schedule.epochs=1", "schedule.max_length=2", "schedule.repeats=1", "schedule.test_executions=2",
        "schedule.test_steps=5", "num_seeds=1"]


def closure(name: str) -> dict[str, metadata.Distribution]:
    """This environment's distributions that ``name`` needs, with every extra any of them asks for."""
    found, extras_of = {}, {}
    todo = [(name, {"dev", "launchers", "notebook", "highway", "tensorboard", "wandb", "mlflow", "optuna", "ray"})]
    while todo:
        key, extras = todo.pop()
        try:
            dist = metadata.distribution(key)
        except metadata.PackageNotFoundError:
            continue  # an extra's package this environment does not have: not needed by the wheel either
        key = canonicalize_name(key)
        if key in found and extras <= extras_of[key]:
            continue  # seen with these extras (a package asked for again with another extra is looked at again)
        found[key], extras_of[key] = dist, extras_of.get(key, set()) | extras
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in extras | {""}):
                todo.append((req.name, set(req.extras)))
    return found


def _find_links() -> list[Path]:
    links = os.environ.get("PIP_FIND_LINKS", "") + " " + subprocess.run(
        [sys.executable, "-m", "pip", "config", "get", "global.find-links"], capture_output=True, text=True).stdout
    return [Path(p) for p in links.split() if Path(p).is_dir()]


def _record_line(name: str, data: bytes) -> list[str]:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return [name, f"sha256={digest}", str(len(data))]


def repack(dist: metadata.Distribution, folder: Path) -> Path:
    """An installed distribution as a wheel again: its files under site-packages and
    its dist-info (scripts outside are made again by pip from its entry points)."""
    tags = [line.split(": ", 1)[1].split("-") for line in dist.read_text("WHEEL").splitlines() if line.startswith("Tag:")]
    tag = "-".join(".".join(dict.fromkeys(part)) for part in zip(*tags))  # py2.py3-none-any: every tag it has
    name = re.sub(r"[-_.]+", "_", dist.metadata["Name"])
    wheel = folder / f"{name}-{dist.version}-{tag}.whl"
    site = Path(dist.locate_file(""))
    info = next(str(f).split("/")[0] for f in dist.files if str(f).split("/")[0].endswith(".dist-info"))
    record = []
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_STORED) as zf:
        for file in dist.files:
            path = site / file
            if str(file).startswith("..") or str(file).endswith("RECORD") or "__pycache__" in file.parts \
                    or not path.is_file():
                continue
            data = path.read_bytes()
            zf.writestr(str(file), data)
            record.append(_record_line(str(file), data))
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerows(record + [[f"{info}/RECORD", "", ""]])
        zf.writestr(f"{info}/RECORD", out.getvalue())
    return wheel


def wheelhouse(folder: Path) -> list[Path]:
    """The find-links folders for an offline install: ``folder``, filled, and pip's own."""
    folder.mkdir()
    links = _find_links()
    have = {p.name.split("-")[0].lower() + "-" + p.name.split("-")[1] for link in links for p in link.glob("*.whl")}
    for key, dist in closure(NAME).items():
        if key == NAME or f"{re.sub(r'[-_.]+', '_', key)}-{dist.version}".lower() in have:
            continue
        repack(dist, folder)
    return [folder, *links]


def check_wheel(wheel: Path) -> None:
    """The wheel's metadata: its name, the MIT license (declared and shipped), classifiers,
    authors, and ``py.typed``."""
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
        meta = zf.read(f"{info}/METADATA").decode()
        assert "tsc/py.typed" in names and f"{info}/licenses/LICENSE" in names
        assert zf.read(f"{info}/licenses/LICENSE").decode().startswith("MIT License")
    fields = [line.split(": ", 1) for line in meta.split("\n\n")[0].splitlines() if ": " in line]
    assert ["Name", NAME] in fields and ["License-Expression", "MIT"] in fields and ["License-File", "LICENSE"] in fields
    classifiers = [value for key, value in fields if key == "Classifier"]
    assert "Typing :: Typed" in classifiers and any(c.startswith("Programming Language :: Python :: 3") for c in classifiers)
    assert any(key in ("Author", "Author-email") for key, _ in fields)


def test_the_wheel_resolves_its_own_dependencies_and_runs_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                    str(ROOT)], check=True, capture_output=True)
    (wheel,) = wheels.glob("tsc_shared_control-0.1.0-*.whl")
    check_wheel(wheel)
    links = wheelhouse(tmp_path / "wheelhouse")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    # --no-compile: byte-compiling torch and sympy here would take minutes; imports compile what they use
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-compile",
                              "--no-index", *(f"--find-links={link}" for link in links), str(wheel)],
                             capture_output=True, text=True)
    assert install.returncode == 0, install.stderr[-3000:]
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    work = tmp_path / "elsewhere"
    work.mkdir()

    def run(tool, *args):
        return subprocess.run([str(venv / "bin" / tool), *args], cwd=work, capture_output=True, text=True, timeout=300)

    where = subprocess.run([str(python), "-c", "import tsc, tsc.config; print(tsc.__file__, tsc.config.config_dir())"],
                           cwd=work, check=True, capture_output=True, text=True).stdout
    assert where.startswith(site) and f"{site}/tsc/conf" in where and str(ROOT) not in where
    for tool in ("tsc-train", "tsc-report", "tsc-evaluate", "tsc-play"):
        assert run(tool, "--version").stdout.strip() == "tsc 0.1.0", tool
        help_text = run(tool, "--help").stdout
        assert tool in help_text.splitlines()[0] and "python -m" not in help_text.splitlines()[0], tool
        assert "``" not in help_text, f"{tool} --help shows raw markup"
    package = subprocess.run([str(python), "-c", "import importlib.metadata as m, tsc; "
                              f"print(tsc.__version__, m.version('{NAME}'), tsc.__doc__.splitlines()[0])"],
                             cwd=work, check=True, capture_output=True, text=True).stdout.split(" ", 2)
    assert package[:2] == ["0.1.0", "0.1.0"] and package[2].startswith("tsc: shared control")

    single = run("tsc-train", "scenario=cases", "hydra.run.dir=run", *TINY)
    assert single.returncode == 0, single.stderr[-2000:]
    assert json.loads((work / "run" / "metrics.json").read_text())["config"]["scenario"] == "cases"

    # the table1 preset as a user runs it (its launcher: tsc_batched, whose local pool is joblib's), cut down
    sweep = run("tsc-train", "-m", "+experiment=table1", "scenario=cases,strategy", "oracle=teacher",
                "heuristic=none,util_test", "hydra.launcher.n_jobs=2", "hydra.sweep.dir=sweep", *TINY)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    assert len(list((work / "sweep").glob("*/metrics.json"))) == 4

    report = run("tsc-report", "sweep")
    assert report.returncode == 0, report.stderr[-2000:]
    table = (work / "sweep" / "table1.md").read_text()
    assert "No Oracle" in table and "Util Train+Test" in table and "strategy/teacher" in table
