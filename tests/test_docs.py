"""The docs cannot drift: the generated configuration reference lists every option
and field there is, the README stays short, nothing points outside the repository,
and the site builds with ``mkdocs build --strict``."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = ("../shared", "SPEC.md", "SPEC §")
# pages whose content others own, with references still to fix (see their authors);
# remove an entry once its file is clean, and the test keeps it clean
NOT_YET_CLEAN = {"docs/performance.md", "docs/results/README.md"}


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

    from tsc.config import TrainConfig, register_configs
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
            if dataclasses.is_dataclass(cls):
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
        if name in NOT_YET_CLEAN:
            continue
        text = path.read_text(encoding="utf-8")
        for word in FORBIDDEN:
            assert word not in text, f"{name} mentions {word!r}: the docs must stand alone"
    for word in FORBIDDEN:
        assert word not in page, f"the generated configuration reference mentions {word!r}"


def test_mkdocs_build_strict(tmp_path):
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                           "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    assert (tmp_path / "site" / "reference" / "configuration" / "index.html").is_file()
