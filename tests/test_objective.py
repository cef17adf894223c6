"""``objective=``: what the Hydra task function returns, a metric or a list of them,
checked before training; a two-objective Optuna study over util's beta."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest
import yaml

from tsc.config import Schedule, TrainConfig
from tsc.gates.util import UtilConfig
from tsc.experiment import ConfigError, objective_of, run_experiment, validate
from tests.conftest import ROOT, TINY, TINY_OVERRIDES


def config(scenario: str = "strategy", objective="test/failure_pct") -> TrainConfig:
    raw = yaml.safe_load((ROOT / "conf" / "scenario" / f"{scenario}.yaml").read_text())
    raw.pop("defaults", None)
    return TrainConfig(scenario={**raw, "name": scenario}, heuristic=UtilConfig(beta=0.9),
                       schedule=Schedule(**TINY), num_seeds=2, progress=False, checkpoint=False, objective=objective)


def test_the_objective_names_what_is_returned(tmp_path):
    metrics = run_experiment(config(), tmp_path / "a")
    assert objective_of("test/failure_pct", metrics) == metrics["test/failure_pct"]
    assert objective_of(["test/failure_pct", "train/queries_per_200_steps"], metrics) == [
        metrics["test/failure_pct"], metrics["train/queries_per_200_steps"]]


def test_another_objective_is_the_same_job(tmp_path):
    """The objective decides what a sweeper reads, not the numbers: a folder holding the job is skipped."""
    first = run_experiment(config(), tmp_path)
    again = run_experiment(config(objective=["train/queries_total"]), tmp_path)
    assert again == json.loads((tmp_path / "metrics.json").read_text())
    assert again["time/total_seconds"] == first["time/total_seconds"]


@pytest.mark.parametrize("objective,message", [
    ("test/failur_pct", r"objective: 'test/failur_pct' is not a metric this job reports: did you mean test/failure_pct\?"),
    (["test/failure_pct", "queries"], r"objective: 'queries' is not a metric this job reports"),
    ([], r"objective=\[\] must be a metric's name or a list of them"),
    (3, r"objective=3 must be a metric's name or a list of them"),
])
def test_an_unknown_objective_is_refused_before_training(tmp_path, objective, message):
    with pytest.raises(ConfigError, match=message):
        run_experiment(config(objective=objective), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_domains_metrics_can_be_objectives():
    validate(config("lunar", objective=["test/total_reward", "test/failure_pct"]))
    with pytest.raises(ConfigError, match="test/total_reward"):  # the automata domain has no reward
        validate(config("strategy", objective="test/total_reward"))
    if importlib.util.find_spec("highway_env") is not None:
        validate(config("highway", objective="test/crashes_per_100_episodes"))


def test_the_command_line_refuses_an_unknown_objective_with_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "scenario=cases", "objective=[test/failure_pct,foo]",
                           f"hydra.run.dir={tmp_path}/run", *TINY_OVERRIDES], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("[tsc] objective: 'foo' is not a metric this job reports")
    assert not (tmp_path / "run").exists()


@pytest.mark.skipif(importlib.util.find_spec("hydra_plugins.hydra_optuna_sweeper") is None,
                    reason="hydra-optuna-sweeper is not installed (pip install -e '.[optuna]')")
def test_a_two_objective_optuna_study_over_utils_beta(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "-m", "hydra/sweeper=optuna", "hydra.sweeper.n_trials=3",
                           "hydra.sweeper.direction=[minimize,minimize]", "hydra.sweeper.sampler.seed=0",
                           "heuristic=util", "heuristic.beta=interval(0.5,0.999)", "scenario=strategy",
                           "objective=[test/failure_pct,train/queries_per_200_steps]", "num_seeds=2",
                           "progress=false", f"hydra.sweep.dir={tmp_path}", *TINY_OVERRIDES],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    trials = {}
    for path in tmp_path.glob("*/metrics.json"):
        metrics = json.loads(path.read_text())
        trials[round(metrics["config"]["beta"], 12)] = [metrics["test/failure_pct"],
                                                        metrics["train/queries_per_200_steps"]]
    assert len(trials) == 3
    study = yaml.safe_load((tmp_path / "optimization_results.yaml").read_text())
    assert study["solutions"], "no Pareto solution"
    for solution in study["solutions"]:  # each Pareto point is a trial's two objectives, as its job reported them
        assert trials[round(solution["params"]["heuristic.beta"], 12)] == pytest.approx(solution["values"])
