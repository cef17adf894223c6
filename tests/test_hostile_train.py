"""Hostile inputs to tsc.train (single runs and sweeps), tsc.evaluate and scenario
files: each is refused with an exit status != 0 and one line naming the field or the
file, without a traceback, and writes or changes nothing."""

import fcntl
import json
import re
import shutil
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT, TINY_OVERRIDES
from tsc import evaluate as evaluate_cli
from tsc.checkpoint import CheckpointError
from tsc.configstore import register_configs
from tsc.evaluate import evaluate
from tsc.experiment import LOCK, ConfigError, DivergedError, run_experiment
from tsc.scenarios import ScenarioError, check_scenario_file, parse_scenario

register_configs()
CASES = (ROOT / "conf" / "scenario" / "cases.yaml").read_text()


def _compose(overrides, searchpath=None):
    extra = [f"hydra.searchpath=[file://{searchpath}]"] if searchpath else []
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*overrides, *extra])


def _files(root):
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


def _cli(module, *args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _refused(out: str, code: int, *named: str) -> None:
    out = out.strip()
    assert code != 0, out
    assert "Traceback" not in out, out
    assert len(out.splitlines()) == 1, out
    for name in named:
        assert name in out, out


def _cli_refuses(module, args, named, cwd, timeout=120):
    before = _files(cwd)
    proc = _cli(module, *args, cwd=cwd, timeout=timeout)
    _refused(proc.stdout + proc.stderr, proc.returncode, *named)
    assert _files(cwd) == before, "a refused command wrote or changed files"


# --- values (items 8, 9, 10, 11): refused before any work ---------------------------

BAD_VALUES = [
    ("+heuristic.betta=0.3", "did you mean heuristic.beta?"),
    ("+num_sedes=3", "did you mean num_seeds?"),
    ("+scenario.actoins=[a]", "did you mean scenario.actions?"),
    ("+learner.hiden_size=3", "did you mean learner.hidden_size?"),
    ("+oracle.zzz=1", "oracle.zzz is not a known field"),
    ("learner.lr=nan", "learner.lr=nan must be a finite number"),
    ("learner.lr=inf", "learner.lr=inf must be a finite number"),
    ("learner.clip_norm=-1", "learner.clip_norm=-1.0 must be >= 0"),
    ("learner.forget_bias=-inf", "learner.forget_bias=-inf must be a finite number"),
    ("heuristic=rl heuristic.reward_success=nan", "heuristic.reward_success=nan must be a finite number"),
    ("heuristic=entropy +heuristic.weighted=true", "heuristic.weighted is not a field of heuristic=entropy; it is one "
     "of heuristic=util"),
    ("heuristic.budget=99999999999999999999", "heuristic.budget=99999999999999999999 is outside the 64-bit"),
    ("seed=1180591620717411303424", "seed=1180591620717411303424 is outside the 64-bit"),
    ("num_seeds=2 seed=9223372036854775807", "seed + num_seeds - 1, exceeds 2^63-1"),
    ("schedule.test_steps=4294967296", "schedule.test_steps=4294967296 must be <= 2^31-1"),
    ("num_seeds=10000000 schedule.epochs=1", "more than half of this machine's"),
    ("scenario=lunar scenario.edges.x=[0,nan]", "scenario.edges.x[1]=nan must be a finite number"),
    ("scenario=lunar num_seeds=1 scenario.edges={" + ",".join(
        f"{d}:[{','.join(str(v) for v in range(30))}]" for d in ("x", "y", "vx", "vy", "angle", "angular_velocity"))
     + "}", "887503681 control states x 2 actions"),
]


@pytest.mark.parametrize("override,message", BAD_VALUES, ids=[v[0][:40] for v in BAD_VALUES])
def test_bad_values_are_refused_before_any_work(tmp_path, override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        run_experiment(_compose([*TINY_OVERRIDES, *override.split()]), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_run_whose_parameters_become_nan_fails(tmp_path, monkeypatch):
    from tsc.trainer import Trainer

    train = Trainer.train

    def diverging(self, *args, **kwargs):
        train(self, *args, **kwargs)
        self.learner.params["w_out"][1].fill_(float("nan"))

    monkeypatch.setattr(Trainer, "train", diverging)
    with pytest.raises(DivergedError, match=r"seed\(s\) \[1\] has NaN or infinite parameters"):
        run_experiment(_compose(["scenario=cases", "num_seeds=2", *TINY_OVERRIDES]), tmp_path)
    assert not (tmp_path / "metrics.json").exists()


# --- scenario files (item 13) ----------------------------------------------------------

def _bomb(levels=9):
    lines = ['a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for i in range(1, levels):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        lines.append(f"{cur}: &{cur} [{', '.join(f'*{prev}' for _ in range(9))}]")
    return "\n".join(lines) + "\n"


BAD_FILES = {
    "duplicate_state": ("actions: [a]\ncontrol: {initial: g1, transitions: {g1: {a: g1}, g1: {a: g1}}}\n",
                        "line 2: 'control.transitions.g1' is given twice"),
    "duplicate_move": ("actions: [a, b]\ncontrol:\n  initial: g1\n  transitions:\n    g1: {a: g1, a: g1}\n",
                       "line 5: 'control.transitions.g1.a' is given twice"),
    "int_and_str_keys": ("actions: [a]\nblack_box: {initial: 1, transitions: {1: {a: 1}, \"1\": {a: 2}}}\n",
                         "'black_box.transitions.1' is given as 1 and as '1'"),
    "a_list": ("- actions\n- control\n", "must be a mapping of fields"),
    "alias_bomb": (_bomb(), "expand to more than 1,000,000 values"),
    "not_yaml": ("actions: [a\n", "not valid YAML"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_malformed_scenario_files_name_file_and_entry(tmp_path, case):
    text, message = BAD_FILES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=f"scenario file '{path}'.*" + message.replace("(", r"\(")):
        check_scenario_file(path)


@pytest.mark.parametrize("raw,message", [
    ({"actions": ["a", "b"], "control": {"initial": "g1", "transitions": {"g1": ["a", "b"]}},
      "black_box": {"initial": "e1", "transitions": {"e1": {"a": "e1"}}}},
     r"mine.yaml: 'control.transitions.g1' must map actions to states \(\{action: state, ...\}\), got \['a', 'b'\]"),
    (["actions", "control"], "mine.yaml: a scenario must be a mapping of fields"),
])
def test_a_list_where_a_mapping_is_needed_names_the_entry(raw, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(raw, where="mine.yaml")


def test_train_refuses_bad_scenario_files_before_hydra_reads_them(tmp_path):
    (tmp_path / "mine" / "scenario").mkdir(parents=True)
    (tmp_path / "mine" / "scenario" / "bomb.yaml").write_text(_bomb())
    (tmp_path / "mine" / "scenario" / "lists.yaml").write_text(
        CASES.replace("name: cases\n", "").replace("{g1: {a: g2}, g2: {b: g1, c: g1}}", "{g1: [a, b]}"))
    _cli_refuses("tsc.train", ["--config-dir", "mine", "scenario=bomb"], ["mine/scenario/bomb.yaml"], tmp_path, timeout=60)
    _cli_refuses("tsc.train", ["-m", "--config-dir", "mine", "scenario=cases,bomb"], ["bomb.yaml", "aliases"], tmp_path,
                 timeout=60)
    _cli_refuses("tsc.train", ["--config-dir", "mine", "scenario=lists", *TINY_OVERRIDES],
                 ["scenario file 'lists.yaml': 'control.transitions.g1' must map actions to states"], tmp_path)


# --- run folders (items 3, 14, 15) -------------------------------------------------------

@pytest.mark.parametrize("args,named", [
    (["num_threads=0"], "num_threads=0 must be >= 1"),  # item 14: no outputs/runs/<time> folder
    (["+heuristic.betta=0.3"], "heuristic.beta"),
    (["heuristic=entropy", "heuristic.weighted=true"], "heuristic.weighted is not a field of heuristic=entropy; it is "
     "one of heuristic=util"),  # Hydra's composition error, said as tsc says it
    (["learner.lr=nan"], "learner.lr=nan"),
    (["heuristic.budget=99999999999999999999"], "heuristic.budget"),
    (["num_seeds=10000000", "schedule.epochs=1"], "GiB"),  # fast: no 10^7 runs built first
    (["hydra.run.dir=/proc/probe"], "cannot write the run folder /proc/probe"),
    (["output_dir=/proc/probe"], "cannot write the run folder /proc/probe"),
])
def test_train_refuses_with_one_line_and_writes_nothing(tmp_path, args, named):
    _cli_refuses("tsc.train", [*args, *TINY_OVERRIDES], [named], tmp_path, timeout=60)


def test_a_folder_of_another_job_is_refused_and_the_same_job_skipped(tmp_path):
    run = ["hydra.run.dir=run", *TINY_OVERRIDES]
    first = _cli("tsc.train", "scenario=strategy", "num_seeds=2", *run, cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    _cli_refuses("tsc.train", ["scenario=cases", "num_seeds=3", *run],
                 ["holds another job's results", "force=true"], tmp_path)
    again = _cli("tsc.train", "scenario=strategy", "num_seeds=2", "progress=false", "logger=csv", *run, cwd=tmp_path)  # run-only settings
    assert again.returncode == 0 and "skipping" in again.stdout + again.stderr, again.stderr[-2000:]
    with open(tmp_path / "run" / LOCK) as held:  # a second writer, while another process writes there
        fcntl.flock(held, fcntl.LOCK_EX)
        _cli_refuses("tsc.train", ["scenario=strategy", "num_seeds=2", "force=true", *run], ["another tsc run is writing into"],
                     tmp_path)


def test_a_sweep_job_whose_folder_holds_another_job_fails_alone(tmp_path):
    args = ["-m", "scenario=cases", "heuristic=none,always", "hydra/launcher=tsc_batched", "hydra.sweep.dir=sweep",
            "num_seeds=2", *TINY_OVERRIDES]
    assert _cli("tsc.train", *args, cwd=tmp_path).returncode == 0
    (other,) = (tmp_path / "sweep").glob("*heuristic=always*/metrics.json")
    metrics = json.loads(other.read_text())
    other.write_text(json.dumps({**metrics, "job": {**metrics["job"], "seed": 7}}))  # as if another job wrote it
    before = _files(tmp_path / "sweep")
    proc = _cli("tsc.train", *args, cwd=tmp_path)
    assert proc.returncode != 0 and "holds another job's results" in proc.stderr, proc.stderr[-2000:]
    assert "skipping" in proc.stdout + proc.stderr
    assert all(before[k] == v for k, v in _files(tmp_path / "sweep").items() if k.endswith("metrics.json"))


# --- tsc.evaluate (items 1, 16, 18) ----------------------------------------------------

@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for name in ("cases", "combination_lock"):
        run_experiment(_compose([f"scenario={name}", "num_seeds=1", "logger=none", *TINY_OVERRIDES]), root / name)
    return root


def _evaluate_cli(capsys, *argv):
    capsys.readouterr()  # what ran before
    code = evaluate_cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out + captured.err


def _tampered(runs, tmp_path, **changes):
    """A run folder holding the cases run's checkpoint with ``changes`` to its stored config."""
    folder = tmp_path / "shared"
    folder.mkdir()
    data = torch.load(runs / "cases" / "checkpoint.pt", weights_only=True)
    data["config"]["scenario"].update(changes.pop("scenario", {}))
    data.update(changes)
    torch.save(data, folder / "checkpoint.pt")
    return folder


def test_a_checkpoint_cannot_make_evaluate_import_a_module(runs, tmp_path):
    folder = _tampered(runs, tmp_path, scenario={"kind": "evilmod"})
    (folder / "evilmod.py").write_text(f"open({str(folder / 'marker')!r}, 'w').write('ran')\n")
    _cli_refuses("tsc.evaluate", ["."], ["scenario kind 'evilmod'", "--domain evilmod"], folder)
    assert not (folder / "marker").exists()


def test_stored_kinds_name_only_built_in_domains(runs, tmp_path, capsys):
    folder = _tampered(runs, tmp_path, scenario={"kind": "this"})
    before = _files(folder)
    code, out = _evaluate_cli(capsys, folder)
    _refused(out, code, "scenario kind 'this'", "--domain this")
    assert "Beautiful is better" not in out and "this" not in sys.modules
    assert _files(folder) == before


def test_a_domain_module_runs_when_the_user_names_it(tmp_path, capsys):
    (tmp_path / "scenario").mkdir()
    (tmp_path / "scenario" / "pattern.yaml").write_text("kind: tests.toy_domain\nname: pattern\npattern: abb\n")
    run_experiment(_compose(["scenario=pattern", "num_seeds=1", *TINY_OVERRIDES], tmp_path), tmp_path / "run")
    code, out = _evaluate_cli(capsys, tmp_path / "run")
    _refused(out, code, "--domain tests.toy_domain")
    assert evaluate(tmp_path / "run", domains=["tests.toy_domain"])["test/failure_pct_per_seed"]
    assert evaluate(tmp_path / "run", config_dirs=[str(tmp_path)], name="mine")["test/failure_pct_per_seed"]


def test_a_checkpoint_of_another_run_is_refused(runs, tmp_path, capsys):
    folder = tmp_path / "mixed"
    shutil.copytree(runs / "cases", folder)
    shutil.copy(runs / "combination_lock" / "checkpoint.pt", folder / "checkpoint.pt")
    before = _files(folder)
    code, out = _evaluate_cli(capsys, folder)
    _refused(out, code, "is not the checkpoint of the run in", "combination_lock")
    assert _files(folder) == before
    with pytest.raises(CheckpointError, match="is not the checkpoint"):  # a run of older tsc: no job in its metrics
        metrics = json.loads((folder / "metrics.json").read_text())
        del metrics["job"]
        (folder / "metrics.json").write_text(json.dumps(metrics))
        evaluate(folder)


def test_a_run_of_a_scenario_file_without_a_name_evaluates(tmp_path):
    (tmp_path / "mine" / "scenario").mkdir(parents=True)
    (tmp_path / "mine" / "scenario" / "doors.yaml").write_text(CASES.replace("name: cases\n", ""))
    run = _cli("tsc.train", "--config-dir", "mine", "scenario=doors", "num_seeds=1", "hydra.run.dir=run",
               *TINY_OVERRIDES, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["config"]["scenario"] == "doors"
    assert evaluate(tmp_path / "run")["test/failure_pct_per_seed"] == metrics["test/failure_pct_per_seed"]
