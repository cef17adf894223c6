"""Learners as plug-ins: the observation learners (mlp, gru) and a learner from
outside tsc (tests/toy_learner.py) train on automata and on Lunar Lander with every
gate, reproduce their numbers, and re-test from their checkpoints."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.conftest import ROOT, TINY, TINY_OVERRIDES
from tsc.config import Schedule, TrainConfig
from tsc.gates import builtin_gates, gate_for
from tsc.core import ConfigError
from tsc.runs import RunSpec
from tests.conftest import gate_config
from tsc.domains.lunar import LunarScenario, LunarTrainer
from tsc.evaluate import evaluate
from tsc.experiment import run_experiment
from tsc.learners import learner_for
from tsc.learners.gru import GRUConfig
from tsc.learners.mlp import MLPConfig

LUNAR = {"kind": "lunar", "name": "lunar", "episode_steps": 15, "test_episodes": 2}


def _scenario(name: str) -> dict:
    import yaml

    raw = yaml.safe_load((ROOT / "conf" / "scenario" / f"{name}.yaml").read_text())
    raw.pop("defaults", None)
    return raw


def _cfg(scenario, learner, heuristic="util", **kwargs):
    h = gate_config(heuristic, beta={"util": 0.9, "entropy": 0.25}.get(heuristic, 0.0), **kwargs)
    schedule = Schedule(**TINY) if scenario.get("kind", "automata") == "automata" else Schedule(epochs=3)
    return TrainConfig(scenario=scenario, learner=learner, heuristic=h, schedule=schedule, num_seeds=2, progress=False,
                       logger="none")


def test_mlp_on_lunar_reads_the_continuous_observation_and_learns():
    runs = [RunSpec(seed=0, heuristic="util", beta=0.9), RunSpec(seed=1, heuristic="always")]
    trainer = LunarTrainer(LunarScenario(episode_steps=15, test_episodes=2), runs, Schedule(epochs=2),
                           MLPConfig(hidden_sizes=[16]))
    assert trainer.learner.observation_key == "features"
    assert trainer.learner.nets[0].module[0].in_features == 8 + 2  # the 8 coordinates, the last action's one-hot
    before = [p.detach().clone() for p in trainer.learner.nets[0].parameters()]
    trainer.train()
    after = list(trainer.learner.nets[0].parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after))


def test_highway_features_scale_the_rows_drop_the_road_position_and_add_the_signal():
    pytest.importorskip("highway_env")
    from tsc.envs.highway import SIGNAL_LEFT, HighwaySharedEnv

    observation = torch.zeros(1, 8, 5)
    observation[0, 0] = torch.tensor([1.0, 1234.0, 4.0, 25.0, 0.0])  # the ego: absolute x, lane 1, 25 m/s
    observation[0, 1] = torch.tensor([1.0, -12.0, -4.0, 3.0, 0.0])  # one vehicle behind in the lane to the left
    features = HighwaySharedEnv.features(observation, torch.tensor([SIGNAL_LEFT]))
    assert features.shape == (1, HighwaySharedEnv.feature_size) == (1, 43)
    assert features[0, :10].tolist() == pytest.approx([1.0, 0.0, 1.0, 2.5, 0.0, 1.0, -0.12, -1.0, 0.3, 0.0])
    assert features[0, 40:].tolist() == [0.0, 1.0, 0.0]  # the turn signal, one-hot
    assert observation[0, 0, 1] == 1234.0  # the env's observation is left as it was


def test_mlp_on_highway_reads_the_features_with_the_signal_and_trains(tmp_path):
    pytest.importorskip("highway_env")
    from tsc.domains.highway import HighwayScenario, HighwayTrainer

    trainer = HighwayTrainer(HighwayScenario(episode_steps=3, test_episodes=1), [RunSpec(seed=0, heuristic="always")],
                             Schedule(epochs=1), MLPConfig(hidden_sizes=[8]))
    assert trainer.learner.observation_key == "features"
    assert trainer.learner.nets[0].module[0].in_features == 43 + 2  # the features, the last action's one-hot
    before = [p.detach().clone() for p in trainer.learner.nets[0].parameters()]
    trainer.train()
    assert any(not torch.equal(a, b) for a, b in zip(before, trainer.learner.nets[0].parameters()))
    scenario = {**_scenario("highway"), "episode_steps": 6, "test_episodes": 1}
    cfg = _cfg(scenario, MLPConfig(hidden_sizes=[8], action_weights={"restrict": 5.0}), "always")
    cfg.schedule = Schedule(epochs=2)
    metrics = run_experiment(cfg, tmp_path)
    assert metrics["config"]["learner"] == "mlp" and metrics["train/queries_total"] > 0
    assert len(metrics["test/crashes_per_100_episodes_per_seed"]) == 2


@pytest.mark.parametrize("heuristic", [g.name for g in builtin_gates()])
def test_every_gate_works_with_an_observation_learner(tmp_path, heuristic):
    metrics = run_experiment(_cfg(_scenario("cases"), GRUConfig(hidden_size=8), heuristic), tmp_path)
    assert len(metrics["test/failure_pct_per_seed"]) == 2 and metrics["config"]["learner"] == "gru"
    if gate_for(heuristic).asks_always:
        assert metrics["train/queries_total"] > 0


def test_the_dqn_gate_with_an_observation_learner(tmp_path):
    cfg = _cfg(_scenario("strategy"), MLPConfig(hidden_sizes=[8]), "rl", variant="dqn")
    assert run_experiment(cfg, tmp_path)["test/failure_pct"] >= 0


def test_a_seed_gives_the_same_numbers_alone_and_in_a_batch():
    scenario = LunarScenario(episode_steps=12, test_episodes=2)
    runs = [RunSpec(seed=3, heuristic="util", beta=0.9), RunSpec(seed=4, heuristic="entropy", beta=0.2)]

    def numbers(batch):
        trainer = LunarTrainer(scenario, batch, Schedule(epochs=2), MLPConfig(hidden_sizes=[8]))
        trainer.train()
        return [(r.train_failure_pct_per_epoch, r.test_failure_pct, r.test_total_reward) for r in trainer.test()]

    both = numbers(runs)
    assert both == numbers(runs)
    assert numbers(runs[1:])[0] == both[1]


def test_a_checkpoint_of_a_plug_in_learner_re_tests_to_the_runs_numbers(tmp_path):
    cfg = _cfg(LUNAR, MLPConfig(hidden_sizes=[8]), "util")
    metrics = run_experiment(cfg, tmp_path)
    again = evaluate(tmp_path)
    assert again["test/failure_pct_per_seed"] == metrics["test/failure_pct_per_seed"]
    assert again["test/total_reward_per_seed"] == metrics["test/total_reward_per_seed"]


def test_a_learner_outside_tsc_trains_on_an_automaton_and_on_lunar_from_the_command_line(tmp_path):
    plugin = learner_for("tests.toy_learner")
    assert plugin.schema().name == "tests.toy_learner"
    common = ["learner=tests.toy_learner", "num_seeds=2", "progress=false", "learner.lr=0.3"]
    jobs = {"strategy": ["scenario=strategy", *TINY_OVERRIDES],
            "lunar": ["scenario=lunar", "schedule.epochs=2", "scenario.episode_steps=10", "scenario.test_episodes=1"]}
    for name, overrides in jobs.items():
        out = tmp_path / name
        done = subprocess.run([sys.executable, "-m", "tsc.train", *common, *overrides, f"hydra.run.dir={out}"],
                              cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["config"]["learner"] == "tests.toy_learner"
        assert len(metrics["test/failure_pct_per_seed"]) == 2
    # the checkpoint names a module outside tsc: evaluate imports it only when the user names it
    refused = subprocess.run([sys.executable, "-m", "tsc.evaluate", str(tmp_path / "strategy")], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "learner=tests.toy_learner" in refused.stderr
    again = subprocess.run([sys.executable, "-m", "tsc.evaluate", str(tmp_path / "strategy"),
                            "learner=tests.toy_learner"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    evaluation = json.loads((tmp_path / "strategy" / "evaluation.json").read_text())
    trained = json.loads((tmp_path / "strategy" / "metrics.json").read_text())
    assert evaluation["test/failure_pct_per_seed"] == trained["test/failure_pct_per_seed"]


def test_an_unknown_learner_or_a_bad_value_is_refused_with_one_line(tmp_path):
    with pytest.raises(ConfigError, match="unknown learner 'no_such.learner'"):
        learner_for("no_such.learner")
    with pytest.raises(ConfigError, match="learner.optimizer='rmsprop'"):
        run_experiment(_cfg(_scenario("cases"), MLPConfig(optimizer="rmsprop")), tmp_path / "a")
    with pytest.raises(ConfigError, match="learner.hidden_sizes"):
        run_experiment(_cfg(_scenario("cases"), MLPConfig(hidden_sizes=[0])), tmp_path / "b")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_domain_without_a_discrete_state_refuses_the_iosti_learner(tmp_path, monkeypatch):
    from tsc.domains.lunar import DOMAIN

    monkeypatch.setattr(DOMAIN, "discrete", False)
    with pytest.raises(ConfigError, match="no discrete state"):
        run_experiment(_cfg(LUNAR, None, "util"), tmp_path)
    run_experiment(_cfg(LUNAR, MLPConfig(hidden_sizes=[8]), "util"), tmp_path)  # an observation learner runs


def test_the_learner_group_composes_every_option():
    from hydra import compose, initialize_config_dir

    from tsc.config import config_dir
    from tsc.configstore import register_configs

    register_configs()
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        for name in sorted(p.stem for p in Path(config_dir(), "learner").glob("*.yaml")):
            assert compose(config_name="config", overrides=[f"learner={name}"]).learner.name == name


def test_a_stored_learner_name_imports_no_module_unless_named(tmp_path, monkeypatch):
    (tmp_path / "evil_learner.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').write('x')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match="add learner=evil_learner"):
        learner_for("evil_learner", trusted=())
    assert not (tmp_path / "ran").exists()
    assert learner_for("mlp", trusted=()).name == "mlp"  # built-in learners need no naming


def test_the_report_imports_no_domain_a_stored_config_names(tmp_path):
    run = tmp_path / "sweep" / "0"
    run.mkdir(parents=True)
    (tmp_path / "evilmod.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').write('x')\n")
    metrics = json.loads(json.dumps({"test/failure_pct": 1.0, "test/failure_pct_std": 0.0,
                                     "test/failure_pct_per_seed": [1.0], "test/queries_per_execution": 0.0,
                                     "train/queries_per_epoch_per_seed": [[0.0]],
                                     "config": {"kind": "evilmod", "scenario": "x", "oracle": "teacher",
                                                "heuristic": "none", "at_test": False, "num_seeds": 1,
                                                "schedule": {}}}))
    (run / "metrics.json").write_text(json.dumps(metrics))
    done = subprocess.run([sys.executable, "-m", "tsc.report", str(tmp_path / "sweep")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--domain evilmod" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "ran").exists() and sorted(p.name for p in (tmp_path / "sweep").iterdir()) == ["0"]


@pytest.mark.parametrize("learner,overrides", [
    ("iosti", ["learner.hidden_size=100000"]),
    ("mlp", ["learner.hidden_sizes=[1000000,1000000]"]),
    ("gru", ["learner.hidden_size=2000000"]),
])
def test_an_oversize_learner_is_refused_before_anything_is_allocated(tmp_path, learner, overrides):
    """The memory estimate counts the learner's own parameters (a network's on the meta
    device), so an absurd size is one line, not an allocation of terabytes."""
    from hydra import compose, initialize_config_dir

    from tests.conftest import ROOT
    from tsc.configstore import register_configs
    from tsc.experiment import memory_estimate, to_config

    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"learner={learner}", *overrides, "num_seeds=1"])
    need, _ = memory_estimate(to_config(cfg))
    assert need > 100 * 2**30  # hundreds of GiB, counted, not allocated
    with pytest.raises(ConfigError, match="this job needs about .* GiB"):
        run_experiment(cfg, tmp_path)
    assert not (tmp_path / "metrics.json").exists()


def test_a_learner_larger_than_the_native_code_holds_runs_in_torch_with_one_line(caplog):
    """hidden_size 65 (the native code holds 64): the Iosti learner falls back to the
    forward engine with one line and computes the same numbers, never the native
    module's own error."""
    import logging

    from tsc.domains.automata import AutomataTrainer
    from tsc.learners import iosti
    from tsc.learners.iosti import ForwardAccumulationLearner, IostiConfig
    from tests.conftest import load_scenario

    iosti._said.clear()
    runs = [RunSpec(0, "util", beta=0.9)]
    schedule = Schedule(epochs=1, max_length=3, repeats=1, test_executions=2, test_steps=5)
    with caplog.at_level(logging.WARNING, logger="tsc"):
        big = AutomataTrainer(load_scenario("cases"), runs, schedule, IostiConfig(hidden_size=65))
    assert isinstance(big.learner, ForwardAccumulationLearner)
    assert sum("holds at most 64 hidden units" in r.message for r in caplog.records) == 1
    big.train()
    reference = AutomataTrainer(load_scenario("cases"), runs, schedule, IostiConfig(hidden_size=65, engine="forward"))
    reference.train()
    assert [r.test_failure_pct for r in big.test()] == [r.test_failure_pct for r in reference.test()]
