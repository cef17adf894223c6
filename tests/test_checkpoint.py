"""Train -> checkpoint.pt -> tsc.evaluate gives the run's own test numbers back."""

import json
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT, TINY_OVERRIDES
from tsc.checkpoint import CheckpointError, load
from tsc.configstore import register_configs
from tsc.evaluate import evaluate
from tsc.experiment import run_experiment

register_configs()
TESTED = ("test/failure_pct_per_seed", "test/queries_per_execution_per_seed")


def _compose(overrides, config_dir=str(ROOT / "conf")):
    with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def _same_test(metrics, evaluation, keys=TESTED):
    for key in keys:
        assert evaluation[key] == metrics[key], key


@pytest.mark.parametrize("overrides", [
    ["scenario=strategy", "heuristic=rl_test"],  # a learned gate
    ["scenario=combination_lock", "heuristic=util_test", "oracle=expert"],
    ["scenario=cases", "heuristic=rl_test", "heuristic.variant=dqn"],  # the DQN gate's network
])
def test_evaluate_gives_the_run_its_numbers_back(tmp_path, overrides):
    metrics = run_experiment(_compose([*overrides, "num_seeds=2", *TINY_OVERRIDES]), tmp_path)
    before = (tmp_path / "metrics.json").stat().st_mtime_ns
    _same_test(metrics, evaluate(tmp_path))
    assert json.loads((tmp_path / "evaluation.json").read_text())["overrides"] == []
    changed = evaluate(tmp_path, ["schedule.test_executions=7"], name="seven")
    assert len(changed["config"]["schedule"]) and changed["config"]["schedule"]["test_executions"] == 7
    assert (tmp_path / "evaluation_seven.json").exists()
    assert (tmp_path / "metrics.json").stat().st_mtime_ns == before  # never over metrics.json


def test_lunar_checkpoint_evaluates_to_its_numbers(tmp_path):
    cfg = _compose(["scenario=lunar", "heuristic=rl", "num_seeds=2", "scenario.episode_steps=20",
                    "scenario.test_episodes=2", "schedule.epochs=2"])
    metrics = run_experiment(cfg, tmp_path)
    _same_test(metrics, evaluate(tmp_path), TESTED + ("test/total_reward_per_seed", "test/outcomes"))


def test_cli_run_and_a_batched_sweep_job_evaluate_to_their_numbers(tmp_path):
    run = subprocess.run([sys.executable, "-m", "tsc.train", "scenario=strategy", "oracle=expert", "heuristic=entropy_test",
                          "num_seeds=2", f"hydra.run.dir={tmp_path}/run", *TINY_OVERRIDES], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert load(tmp_path / "run")["overrides"][:3] == ["scenario=strategy", "oracle=expert", "heuristic=entropy_test"]
    ev = subprocess.run([sys.executable, "-m", "tsc.evaluate", str(tmp_path / "run"), "oracle=teacher"], cwd=tmp_path,
                        capture_output=True, text=True)
    assert ev.returncode == 0, ev.stderr
    assert json.loads((tmp_path / "run" / "evaluation.json").read_text())["config"]["oracle"]["name"] == "teacher"
    sweep = subprocess.run([sys.executable, "-m", "tsc.train", "-m", "scenario=cases,combination_lock", "heuristic=rl_test",
                            "hydra/launcher=tsc_batched", "hydra.launcher.n_jobs=1", "num_seeds=2", "logger=none",
                            f"hydra.sweep.dir={tmp_path}/sweep", *TINY_OVERRIDES], cwd=ROOT, capture_output=True, text=True)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    for job in (tmp_path / "sweep").glob("*/metrics.json"):  # both use cases trained in one batch
        metrics = json.loads(job.read_text())
        assert metrics["time/batched_runs"] == 4
        _same_test(metrics, evaluate(job.parent))


def test_bad_checkpoints_fail_with_what_to_do(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load(tmp_path / "nowhere")
    with pytest.raises(CheckpointError, match="no checkpoint.pt .* checkpoint=true"):
        load(tmp_path)
    run_experiment(_compose(["scenario=cases", "num_seeds=1", *TINY_OVERRIDES]), tmp_path / "run")
    path = tmp_path / "run" / "checkpoint.pt"
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load(tmp_path / "run")
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(CheckpointError, match="not a tsc checkpoint"):
        load(tmp_path / "run")
    path.write_bytes(good)
    data = load(tmp_path / "run")
    torch.save({**data, "version": data["version"] + 1}, path)
    with pytest.raises(CheckpointError, match="newer than this tsc reads"):
        load(tmp_path / "run")
    path.write_bytes(good)
    with pytest.raises(CheckpointError, match="'num_seeds' differs"):
        evaluate(tmp_path / "run", ["num_seeds=3"])


def test_a_checkpoint_is_evaluated_on_the_scenario_it_stores(tmp_path):
    conf = tmp_path / "mine" / "scenario"
    conf.mkdir(parents=True)
    text = (ROOT / "conf" / "scenario" / "cases.yaml").read_text()
    text = text.replace("name: cases", "name: mycase")
    (conf / "mycase.yaml").write_text(text)
    run = subprocess.run([sys.executable, "-m", "tsc.train", "--config-dir", str(tmp_path / "mine"), "scenario=mycase",
                          "num_seeds=1", f"hydra.run.dir={tmp_path}/run", *TINY_OVERRIDES], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    trained = json.loads((tmp_path / "run" / "metrics.json").read_text())["test/failure_pct_per_seed"]
    assert evaluate(tmp_path / "run")["test/failure_pct_per_seed"] == trained
    (conf / "mycase.yaml").write_text(text.replace("e5: {a: e3}", "e5: {a: e3, b: e1}"))  # the file is never read
    assert evaluate(tmp_path / "run", config_dirs=[str(tmp_path / "mine")])["test/failure_pct_per_seed"] == trained
    with pytest.raises(CheckpointError, match=r"the scenario differs from the trained run's \('mycase'\)"):
        evaluate(tmp_path / "run", ["scenario.control.initial=g2"])
