"""The docs cannot drift: the generated configuration reference lists and describes
every option and field there is, the README stays short, nothing points outside the
repository, every code block that says it runs does, and the site builds with
``mkdocs build --strict``, its API pages with parameter tables and resolved
cross-references.

A code block runs in a test when an HTML comment on the line before its fence says so
(a block with ``exec="on"`` runs when the site is built, by markdown-exec, its output
shown below it: the build test runs those):

- ``<!-- runs -->``: as it is;
- ``<!-- runs with: ARGS -->``: with ``ARGS`` (a tiny budget, say) added to every
  ``tsc.train``/``tsc-train`` command in it.

A page's ``python`` blocks run in order as one script (a tutorial's state carries
on); a ``bash`` block runs alone (``bash -e``). Both run in an empty folder, with this
environment's ``python`` first on the ``PATH``. Every ``python`` block says whether it
runs: ``<!-- runs -->`` or ``<!-- not run: why -->``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = ("../shared", "SPEC.md", "SPEC §")
# pages whose content others own, with references still to fix (see their authors);
# remove an entry once its file is clean, and the test keeps it clean


def load_hook():
    spec = importlib.util.spec_from_file_location("docs_options_hook", ROOT / "docs" / "hooks" / "options.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def page() -> str:
    return load_hook().options_markdown(ROOT)


def sections(markdown: str) -> dict[str, str]:
    """Each ``### title`` of the page and its text."""
    parts = re.split(r"^### (.+)$", markdown, flags=re.M)
    return {title.strip(): body for title, body in zip(parts[1::2], parts[2::2])}


def test_every_option_of_every_config_group_is_listed(page):
    found = sections(page)
    groups = {}
    for folder, _, files in os.walk(ROOT / "conf"):
        options = sorted(Path(f).stem for f in files if f.endswith((".yaml", ".yml")))
        if options and Path(folder) != ROOT / "conf":
            groups[Path(folder).relative_to(ROOT / "conf").as_posix()] = options
    assert {"scenario", "oracle", "heuristic", "experiment", "hydra/launcher"} <= set(groups)
    for group, options in groups.items():
        body = found.get(f"`{group}`")
        assert body is not None, f"config group {group} has no section in the configuration reference"
        for option in options:
            assert f"| `{option}` |" in body, f"{group}={option} is missing from the configuration reference"


def schema_fields() -> list[str]:
    """Every field of every schema, as a dotted path: TrainConfig walked through its
    nested dataclasses, each built-in domain's scenario schema, and every schema
    stored in Hydra's ConfigStore under ``schema/<group>``."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from tsc.config import TrainConfig
    from tsc.configstore import register_configs
    from tsc.domains import builtin_domains

    paths = []

    def walk(cls, prefix):
        for f in dataclasses.fields(cls):
            paths.append(prefix + f.name)
            factory = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            value = factory() if factory else f.default
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                walk(type(value), f"{prefix}{f.name}.")

    walk(TrainConfig, "")
    for domain in builtin_domains():
        walk(domain.schema, "scenario.")
    register_configs()
    stored = ConfigStore.instance().repo["schema"]
    for group, entries in stored.items():
        for entry in entries.values() if isinstance(entries, dict) else [entries]:
            cls = OmegaConf.get_type(entry.node)
            if dataclasses.is_dataclass(cls) and cls.__module__.split(".")[0] == "tsc":  # not a test's, stored in passing
                walk(cls, f"{group.removesuffix('.yaml')}.")
    return paths


def test_every_field_of_every_schema_is_listed(page):
    fields = schema_fields()
    assert {"seed", "heuristic.beta", "heuristic.epsilon", "oracle.members", "schedule.epochs",
            "scenario.operator", "scenario.driver"} <= set(fields)
    for path in fields:
        assert f"| `{path}` |" in page, f"field {path} is missing from the configuration reference"


def test_the_launcher_plugin_options_are_listed(page):
    assert "| `tsc_batched` |" in sections(page)["`hydra/launcher`"]
    assert "| `hydra.launcher.n_jobs` |" in page


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; move detail into docs/"


def test_readme_links_exist():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#\s]+)", readme):
        if not re.match(r"[a-z]+://", target):
            assert (ROOT / target).exists(), f"README.md links to {target}, which does not exist"


def test_nothing_points_outside_the_repository(page):
    files = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
    for path in files:
        name = path.relative_to(ROOT).as_posix()
        text = path.read_text(encoding="utf-8")
        for word in FORBIDDEN:
            assert word not in text, f"{name} mentions {word!r}: the docs must stand alone"
    for word in FORBIDDEN:
        assert word not in page, f"the generated configuration reference mentions {word!r}"


def test_mkdocs_build_strict(tmp_path):
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    # not --quiet: it hides the warnings from the count that --strict fails on (a broken link would pass)
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    said = [line for line in (done.stdout + done.stderr).splitlines() if "WARNING" in line or "Abort" in line]
    assert done.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(said or [done.stderr[-3000:]])
    assert (tmp_path / "site" / "reference" / "configuration" / "index.html").is_file()
    torchrl = (tmp_path / "site" / "torchrl" / "index.html").read_text(encoding="utf-8")
    assert "episodes begun" in torchrl and "Traceback" not in torchrl  # its examples ran, their output shown
    api = {p.parent.name: p.read_text(encoding="utf-8") for p in (tmp_path / "site" / "api").glob("*/index.html")}
    assert {"envs_highway", "envs_oracle", "rng"} <= set(api) and "HighwaySharedEnv" in api["envs_highway"]
    for name, html in api.items():
        assert not re.search(r"<code>~|:(class|func|meth|mod|attr|data|exc):", html), f"api/{name}: a literal reference"
        assert "instance-attribute" not in html, f"api/{name} shows an instance attribute as a source line"
    assert 'href="../rng/#tsc.rng.CounterRNG"' in api["envs_automata"]  # ~tsc.rng.CounterRNG, resolved
    assert 'href="../config/#tsc.config.TrainConfig"' in api["domains"]
    assert api["experiment"].count("Parameters:") >= 10  # a table for each function
    assert "Parameters:" in api["config"] and "the first run's seed" in api["config"]  # a field's comment


def table_rows(page: str, columns: int) -> list[list[str]]:
    """The rows of the page's tables of ``columns`` columns (header and rule left out)."""
    rows = []
    for line in page.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if len(cells) == columns and cells[0].startswith("`"):
            rows.append(cells)
    return rows


def test_every_option_and_field_has_a_description(page):
    options = [row for row in table_rows(page, 3)]
    fields = [row for row in table_rows(page, 4)]
    assert len(options) >= 50 and len(fields) >= 100
    assert not [o[0] for o in options if not o[1]], "options with no description in the configuration reference"
    assert not [f[0] for f in fields if not f[3]], "fields with no description in the configuration reference"


def test_a_fields_help_metadata_is_its_description():
    hook = load_hook()

    @dataclasses.dataclass
    class Gate:
        """A gate: ``threshold``: from the docstring."""

        threshold: float = dataclasses.field(default=0.5, metadata={"help": "from the metadata"})
        budget: int = 3  # from its comment

    assert hook.field_descriptions(Gate) == {"threshold": "from the metadata", "budget": "from its comment"}


FENCE = re.compile(r"(?:^<!-- (?P<mark>runs(?: with: (?P<args>.*?))?|not run: .*?) -->\n)?^```(?P<lang>\w*)"
                   r"(?P<attrs>[^\n]*)\n(?P<code>.*?)^```$", re.M | re.S)
BUILT = 'exec="on"'  # a block markdown-exec runs when the site is built (test_mkdocs_build_strict runs it)


def doc_blocks():
    """Every fenced block of the docs: ``(page, language, code, mark, args)``."""
    for path in sorted((ROOT / "docs").rglob("*.md")):
        for m in FENCE.finditer(path.read_text(encoding="utf-8")):
            mark = "built" if BUILT in m["attrs"] else m["mark"] or ""
            yield path.relative_to(ROOT).as_posix(), m["lang"], m["code"], mark, m["args"]


def with_args(code: str, args: str | None) -> str:
    """``args`` added to every tsc.train command of a shell block (before its comment)."""
    if not args:
        return code
    lines = []
    for line in code.replace("\\\n", " ").splitlines():
        command, _, comment = line.partition(" # ")
        command = " && ".join(f"{part.strip()} {args}" if re.search(r"tsc[.-]train", part) else part.strip()
                              for part in command.split("&&"))
        lines.append(command.rstrip() + (f"  # {comment}" if comment else ""))
    return "\n".join(lines) + "\n"


def runnable() -> list:
    python, shell = defaultdict(list), []
    for page, lang, code, mark, args in doc_blocks():
        if mark.startswith("runs"):
            assert lang in ("python", "bash"), f"{page}: a block marked to run is {lang or 'plain text'}"
            if lang == "python":
                python[page].append(code)
            else:
                shell.append(pytest.param("bash", with_args(code, args), id=f"{page}:bash{len(shell)}"))
    return [pytest.param("python", "\n".join(codes), id=f"{page}:python") for page, codes in python.items()] + shell


def test_every_python_block_says_whether_it_runs():
    unmarked = [page for page, lang, _, mark, _ in doc_blocks() if lang == "python" and not mark]
    assert not unmarked, f"python blocks with neither <!-- runs --> nor <!-- not run: why --> in {unmarked}"


def test_a_shell_blocks_commands_get_the_args():
    code = "python -m tsc.train a=1 \\\n    b=2   # why\npython -m tsc.train -m c=3 && python -m tsc.report x\n"
    assert with_args(code, "n=1") == ("python -m tsc.train a=1      b=2 n=1  # why\n"
                                      "python -m tsc.train -m c=3 n=1 && python -m tsc.report x\n")


@pytest.mark.parametrize("lang,code", runnable())
def test_the_docs_code_blocks_run(tmp_path, lang, code):
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    command = [sys.executable, "-c", code] if lang == "python" else ["bash", "-e", "-c", code]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"the block failed ({done.returncode}):\n{code}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
