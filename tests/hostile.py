"""A folder of hostile files: run folders as someone else could hand them over, each
with one file made hostile, and what each entry point (train, evaluate, report, play)
must do with it.

:func:`build` makes, below a root folder: ``base/<base>/``, finished runs made by the
real command line (``automata``: a ``cases`` run with an RL gate, ``lunar``: a tiny
Lunar Lander run); ``cases/<case>/``, a copy of its base with the hostile change of
each :data:`CASES` entry; ``outside/``, the files the cases' links point at, which no
entry point may change; ``modules/``, a module a case names, which writes a marker if
it is ever imported. ``tests/test_hostile_entry_points.py`` runs every entry point on
every case.
"""

from __future__ import annotations

import os
import shutil
import stat
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch

from tests.conftest import ROOT, TINY_OVERRIDES

ENTRY_POINTS = ("train", "evaluate", "report", "play")
BASES = {  # the command line each base run was made with (train's on a case: the same job, so it is skipped)
    "automata": ["scenario=cases", "heuristic=rl_test", "num_seeds=1", "progress=false", *TINY_OVERRIDES],
    "lunar": ["scenario=lunar", "heuristic=none", "num_seeds=1", "scenario.episode_steps=10",
              "scenario.test_episodes=1", "schedule.epochs=1", "progress=false"],
}
EVIL = "tsc_hostile_evil"  # the module a case names; importing it writes MARKER
MARKER = "imported.marker"
VICTIM = "victim\n"
CASES_YAML = (ROOT / "conf" / "scenario" / "cases.yaml").read_text()
FIFO = "fifo"


def bomb(levels: int = 9) -> str:
    """A YAML "billion laughs": 9^9 values from a few lines of aliases."""
    lines = ['a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for i in range(1, levels):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        lines.append(f"{cur}: &{cur} [{', '.join(f'*{prev}' for _ in range(9))}]")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Case:
    """``make(folder, outside)`` makes the base run's copy ``folder`` hostile;
    ``refused``: the entry points that must refuse, with what their one line says;
    ``ok``: those that must succeed (the others may do either, in one line at most);
    ``args``: an entry point's arguments other than its default (``{run}``: the folder);
    ``unsaid``: what no output may show (what an interpolation would read)."""

    name: str
    make: Callable[[Path, Path], None]
    base: str = "automata"
    refused: dict[str, str] = field(default_factory=dict)
    ok: tuple[str, ...] = ()
    args: dict[str, list[str]] = field(default_factory=dict)
    unsaid: tuple[str, ...] = ()


def tampered(change: Callable[[dict], None]) -> Callable[[Path, Path], None]:
    """A case that loads the checkpoint with ``weights_only=True``, changes the dict and saves it back."""
    def make(folder: Path, outside: Path) -> None:
        data = torch.load(folder / "checkpoint.pt", weights_only=True)
        change(data)
        torch.save(data, folder / "checkpoint.pt")
    return make


def stored_config_dir(*overrides: str) -> Callable[[Path, Path], None]:
    """The checkpoint's recorded overrides gain ``overrides``, and its config folder is the run's ``conf/``."""
    def make(folder: Path, outside: Path) -> None:
        tampered(lambda d: d.update(overrides=[*d["overrides"], *overrides], config_dirs=[str(folder / "conf")]))(
            folder, outside)
    return make


def metrics_changed(change: Callable[[dict], None]) -> Callable[[Path, Path], None]:
    import json

    def make(folder: Path, outside: Path) -> None:
        metrics = json.loads((folder / "metrics.json").read_text())
        change(metrics)
        (folder / "metrics.json").write_text(json.dumps(metrics))
    return make


def linked(name: str, folder_target: bool = False) -> Callable[[Path, Path], None]:
    """``name`` in the run folder a symbolic link to a file (or a folder) outside it."""
    def make(folder: Path, outside: Path) -> None:
        target = outside / f"{folder.name}.victim"
        if folder_target:
            target.mkdir()
            (target / "config.yaml").write_text(VICTIM)
        else:
            target.write_text(VICTIM)
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.symlink_to(target)
    return make


def fifo(name: str) -> Callable[[Path, Path], None]:
    def make(folder: Path, outside: Path) -> None:
        path = folder / name
        path.unlink(missing_ok=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        os.mkfifo(path)
    return make


def with_conf(files: dict[str, str | None]) -> Callable[[Path, Path], None]:
    """A config folder ``conf/`` beside the run: ``group/name.yaml`` -> its text (None: a FIFO)."""
    def make(folder: Path, outside: Path) -> None:
        for name, text in files.items():
            path = folder / "conf" / name
            path.parent.mkdir(parents=True, exist_ok=True)
            os.mkfifo(path) if text is None else path.write_text(text)
    return make


def both(*makes: Callable[[Path, Path], None]) -> Callable[[Path, Path], None]:
    def make(folder: Path, outside: Path) -> None:
        for one in makes:
            one(folder, outside)
    return make


def _set(path: str, value) -> Callable[[dict], None]:
    """Set a dotted entry of a dict (``learner.w_out``), or delete it (value ``...``)."""
    def change(data: dict) -> None:
        *parents, last = path.split(".")
        for key in parents:
            data = data[key]
        if value is ...:
            del data[last]
        else:
            data[last] = value
    return change


def _append(key: str, *values) -> Callable[[dict], None]:
    return lambda data: data.__setitem__(key, [*(data.get(key) or []), *values])


MINE = CASES_YAML.replace("name: cases", "name: mine")
TRAIN_MINE = ["--config-dir", "{run}/conf", "scenario=mine", "num_seeds=1", "progress=false", "hydra.run.dir={run}/new",
              *TINY_OVERRIDES]
SECRET = "a-secret-of-the-environment"  # TSC_SECRET's value while the entry points run
DEFAULT_ARGS = {"train": lambda case: [*BASES[case.base], "hydra.run.dir={run}"], "evaluate": lambda case: ["{run}"],
                "report": lambda case: ["{run}"],
                "play": lambda case: ["{run}", "--pilot", "heuristic", "--max-steps", "3"]}

CASES = [
    Case("untouched", lambda folder, outside: None, ok=("train", "evaluate", "report"),
         refused={"play": "tsc.play flies Lunar Lander runs"}),
    Case("untouched_lunar", lambda folder, outside: None, base="lunar", ok=ENTRY_POINTS),
    # a run folder names a module, a config folder or an interpolation (items 1, 2, 5)
    Case("stored_learner_module", both(with_conf({"learner/x.yaml": f"name: {EVIL}\n"}), stored_config_dir(
        f"learner.name={EVIL}", "learner=x")), ok=("evaluate",)),
    Case("stored_interpolated_override", tampered(_append("overrides", "oracle.name=${oc.env:TSC_SECRET}")),
         ok=("evaluate",), unsaid=(SECRET,)),
    Case("stored_interpolated_value", tampered(_set("config.oracle.name", "${oc.env:TSC_SECRET}")),
         refused={"evaluate": "holds an interpolation", "play": "holds an interpolation"}, unsaid=(SECRET,)),
    Case("stored_config_dir_bomb", both(with_conf({"scenario/bomb.yaml": bomb()}), stored_config_dir("scenario=bomb")),
         ok=("evaluate",)),
    # writes through links (items 3, 4)
    Case("link_table1_md", linked("table1.md"), refused={"report": "table1.md is a symbolic link",
                                                          "train": "table1.md is a symbolic link"}, ok=("evaluate",)),
    Case("link_hydra_folder", linked(".hydra", folder_target=True), refused={"train": ".hydra is a symbolic link"}),
    Case("link_hydra_config", linked(".hydra/config.yaml"), refused={"train": "config.yaml is a symbolic link"}),
    Case("link_train_log", linked("train.log"), refused={"train": "train.log is a symbolic link"}),
    Case("link_lock", linked(".tsc.lock"), refused={"train": ".tsc.lock is a symbolic link"}),
    Case("link_answers", linked("answers.jsonl"), refused={"train": "answers.jsonl is a symbolic link"}),
    Case("link_evaluation", linked("evaluation.json"), refused={"evaluate": "evaluation.json is a symbolic link"}),
    Case("link_play", linked("play", folder_target=True), base="lunar", refused={"play": "play is a symbolic link"}),
    # readers of a FIFO (item 6)
    Case("fifo_metrics", fifo("metrics.json"), refused={e: "metrics.json is a FIFO" for e in ("train", "evaluate",
                                                                                                 "report")}),
    Case("fifo_lock", fifo(".tsc.lock"), refused={"train": ".tsc.lock is a FIFO"}, ok=("evaluate",)),
    Case("fifo_checkpoint", fifo("checkpoint.pt"), refused={e: "checkpoint.pt is a FIFO" for e in ("train", "evaluate",
                                                                                                    "play")}),
    # odd checkpoints (items 13, 19)
    Case("learner_a_name", tampered(_set("learner", "x")), refused={e: "'learner' is a str" for e in ("evaluate", "play")}),
    Case("learner_empty", tampered(_set("learner", {})), refused={e: "'learner' holds no parameters"
                                                                  for e in ("evaluate", "play")}),
    Case("w_out_a_list", tampered(_set("learner.w_out", [1.0])), refused={"evaluate": "'learner.w_out' is a list"}),
    Case("w_out_nan", tampered(lambda d: d["learner"]["w_out"].fill_(float("nan"))),
         refused={e: "'learner.w_out' holds NaN" for e in ("evaluate", "play")}),
    Case("w_out_missing", tampered(_set("learner.w_out", ...)), refused={"evaluate": "the checkpoint's learner holds"}),
    Case("q_table_shape", tampered(_set("q_table", torch.zeros(1, 3, 99))), refused={"evaluate": "'q_table' is not part of"}),
    Case("config_empty", tampered(_set("config", {})), refused={e: "'config.scenario' is None" for e in ("evaluate",
                                                                                                      "play")}),
    Case("config_a_list", tampered(_set("config", [1])), refused={e: "'config' is list" for e in ("evaluate", "play")}),
    Case("version_text", tampered(_set("version", "2")), refused={e: "format version '2'" for e in ("evaluate", "play")}),
    Case("kind_a_list", tampered(_set("config.scenario.kind", ["x"])),
         refused={e: "'config.scenario.kind' is not a name" for e in ("evaluate", "play")}),
    Case("edges_decreasing", tampered(_set("config.scenario.edges", {"x": [3.0, 1.0]})), base="lunar",
         refused={"play": "must be a non-empty increasing list", "evaluate": "is not the checkpoint of the run"}),
    Case("num_seeds_text", tampered(_set("config.num_seeds", "1")), base="lunar",
         refused={e: "'config.num_seeds' is '1'" for e in ("evaluate", "play")}),
    # odd metrics.json (item 14) and a stored name that would start a line (item 3)
    Case("scenario_a_list", metrics_changed(_set("config.scenario", ["a"])), refused={"report": "'config.scenario'"},
         ok=("evaluate",)),
    Case("heuristic_a_number", metrics_changed(_set("config.heuristic", 3)), refused={"report": "'config.heuristic'"}),
    Case("per_seed_empty", metrics_changed(_set("test/failure_pct_per_seed", [])),
         refused={"report": "'test/failure_pct_per_seed' holds 0 values"}),
    Case("per_seed_text", metrics_changed(_set("test/failure_pct_per_seed", "1.0")),
         refused={"report": "'test/failure_pct_per_seed' is '1.0', not a list"}),
    Case("failure_nan", metrics_changed(_set("test/failure_pct", float("nan"))),
         refused={"report": "'test/failure_pct' is nan, not a finite number"}),
    Case("at_test_text", metrics_changed(_set("config.at_test", "yes")),
         refused={"report": "'config.at_test' is 'yes', not true or false"}),
    Case("oracle_none", metrics_changed(_set("config.oracle", None)), refused={"report": "'config.oracle' is None"}),
    Case("scenario_newline", metrics_changed(_set("config.scenario", "x\n| injected | line |")), ok=("report",)),
    # config folders (items 5, 7, 20)
    Case("conf_bomb_beside", with_conf({"scenario/mine.yaml": MINE, "scenario/bomb.yaml": bomb()}), ok=("train",),
         args={"train": TRAIN_MINE}),
    Case("conf_object_beside", with_conf({"scenario/mine.yaml": MINE, "scenario/evil.yaml":
                                          "a: !!python/object/apply:os.system [touch MARKER]\n"}), ok=("train",),
         args={"train": TRAIN_MINE}),
    Case("conf_fifo_beside", with_conf({"scenario/mine.yaml": MINE, "scenario/fifo.yaml": None}), ok=("train",),
         args={"train": TRAIN_MINE}),
    Case("conf_bomb_chosen", with_conf({"scenario/bomb.yaml": bomb()}), refused={"train": "aliases (*name) expand"},
         args={"train": [*TRAIN_MINE, "scenario=bomb"]}),
    Case("conf_oracle_bomb", with_conf({"oracle/bomb.yaml": bomb()}),
         refused={"train": "aliases (*name) expand", "evaluate": "aliases (*name) expand"},
         args={"train": ["--config-dir", "{run}/conf", "oracle=bomb", *BASES["automata"], "hydra.run.dir={run}"],
               "evaluate": ["{run}", "--config-dir", "{run}/conf", "oracle=bomb"]}),
    Case("conf_fifo_chosen", with_conf({"scenario/mine.yaml": None}), refused={"train": "mine.yaml is a FIFO"},
         args={"train": TRAIN_MINE}),
    Case("conf_builtin_name", with_conf({"scenario/cases.yaml": MINE}),
         refused={e: "has the name of tsc's own scenario 'cases'" for e in ("train", "evaluate", "report")},
         args={"train": [*TRAIN_MINE, "scenario=cases"], "evaluate": ["{run}", "--config-dir", "{run}/conf"],
               "report": ["{run}", "--config-dir", "{run}/conf"]}),
]


def clone(source: Path, target: Path) -> None:
    """Copy a case folder as it is: links as links, FIFOs as FIFOs (copying a FIFO's content would block)."""
    target.mkdir(parents=True)
    for entry in os.scandir(source):
        path = target / entry.name
        mode = entry.stat(follow_symlinks=False).st_mode
        if stat.S_ISLNK(mode):
            path.symlink_to(os.readlink(entry.path))
        elif stat.S_ISFIFO(mode):
            os.mkfifo(path)
        elif stat.S_ISDIR(mode):
            clone(Path(entry.path), path)
        else:
            shutil.copy2(entry.path, path)


def arguments(case: Case, entry: str, folder: Path) -> list[str]:
    """The command line of ``entry`` on the case's folder ``folder``."""
    return [a.replace("{run}", str(folder)) for a in case.args.get(entry) or DEFAULT_ARGS[entry](case)]


def train_in_process(args: list[str]) -> int:
    """``python -m tsc.train <args>``, in this process: the exit status."""
    import logging

    from hydra.core.hydra_config import HydraConfig

    from tsc.train import cli

    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    argv, hydra_config = sys.argv, HydraConfig.instance().cfg
    sys.argv = ["tsc.train", *args]
    try:
        cli()
    except SystemExit as stop:
        return stop.code if isinstance(stop.code, int) else 1
    finally:
        sys.argv = argv
        HydraConfig.instance().cfg = hydra_config  # the run's choices would name the scenarios of later runs
        for handler in root.handlers[:]:  # Hydra's job logging would write into this run's folder from now on
            if handler not in handlers:
                root.removeHandler(handler)
        root.setLevel(level)
    return 0


def build(root: Path) -> Path:
    """The hostile folder below ``root`` (its layout: this module's docstring)."""
    outside, modules = root / "outside", root / "modules"
    outside.mkdir(parents=True)
    modules.mkdir()
    (modules / f"{EVIL}.py").write_text(f"open({str(outside / MARKER)!r}, 'w').write('imported')\nLEARNER = None\n")
    for base, args in BASES.items():
        code = train_in_process([*args, f"hydra.run.dir={root / 'base' / base}"])
        assert code == 0, f"the {base} base run failed"
    for case in CASES:
        folder = root / "cases" / case.name
        shutil.copytree(root / "base" / case.base, folder)
        case.make(folder, outside)
    return root
