"""Installed like a library: the wheel carries its configs and runs outside the checkout."""

import json
import subprocess
import sys
import sysconfig

from tests.conftest import ROOT, TINY_OVERRIDES


def test_the_wheel_runs_from_a_fresh_venv_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                    str(ROOT)], check=True, capture_output=True)
    (wheel,) = wheels.glob("tsc-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # the dependencies come from this environment (a path, so its editable tsc is not loaded)
    with open(f"{site}/dependencies.pth", "w") as fh:
        fh.write(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, capture_output=True)
    work = tmp_path / "elsewhere"
    work.mkdir()

    def run(tool, *args):
        return subprocess.run([str(venv / "bin" / tool), *args], cwd=work, capture_output=True, text=True, timeout=300)

    where = subprocess.run([str(python), "-c", "import tsc, tsc.config; print(tsc.__file__, tsc.config.config_dir())"],
                           cwd=work, check=True, capture_output=True, text=True).stdout
    assert where.startswith(site) and f"{site}/tsc/conf" in where and str(ROOT) not in where
    assert run("tsc-train", "--version").stdout.strip() == "tsc 0.1.0"

    single = run("tsc-train", "scenario=cases", "num_seeds=1", "hydra.run.dir=run", *TINY_OVERRIDES)
    assert single.returncode == 0, single.stderr[-2000:]
    assert json.loads((work / "run" / "metrics.json").read_text())["config"]["scenario"] == "cases"

    sweep = run("tsc-train", "-m", "scenario=cases,strategy", "heuristic=none,util", "hydra/launcher=tsc_batched",
                "hydra.launcher.n_jobs=2", "hydra.sweep.dir=sweep", "num_seeds=1", *TINY_OVERRIDES)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    assert len(list((work / "sweep").glob("*/metrics.json"))) == 4

    report = run("tsc-report", "sweep")
    assert report.returncode == 0, report.stderr[-2000:]
    assert "No Oracle" in (work / "sweep" / "table1.md").read_text()
