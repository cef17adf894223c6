import importlib.util
import json
import statistics
import textwrap

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import open_dict

from tests.conftest import ROOT, TINY_OVERRIDES
from tsc.configstore import register_configs
from tsc.experiment import ConfigError, run_experiment
from tsc.scenarios import ScenarioError

register_configs()
CONF = str(ROOT / "conf")


def _compose(overrides, config_dir=CONF):
    with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


@pytest.mark.parametrize("group", ["scenario", "oracle", "heuristic", "learner"])
def test_every_config_in_every_group_composes_and_validates(group):
    from tsc.experiment import to_config, validate

    options = sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))
    assert options
    for option in options:
        if option in ("highway",) and importlib.util.find_spec("highway_env") is None:
            continue
        cfg = _compose([f"{group}={option}", "heuristic.budget=3"])  # (a person is asked at most 3 times)
        assert cfg[group] is not None
        validate(to_config(cfg))


def test_unknown_option_fails_at_composition():
    with pytest.raises(ConfigCompositionException, match="heuristic/foo"):
        _compose(["heuristic=foo"])
    with pytest.raises(ConfigCompositionException) as err:
        _compose(["scenario=nope"])
    options = str(err.value).split("Available options")[1].split("Config search path")[0]
    assert "cases" in options and "schema" not in options  # schemas are not options


def test_table1_preset_queries_at_test_in_its_entropy_and_util_columns():
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+experiment=table1"], return_hydra_config=True)
        heuristics = str(cfg.hydra.sweeper.params.heuristic).split(",")
        assert "entropy_test" in heuristics and "util_test" in heuristics and "entropy" not in heuristics
        for name in ("entropy_test", "util_test"):
            h = compose(config_name="config", overrides=[f"heuristic={name}"]).heuristic
            assert h.at_test and h.name == name.split("_")[0]
        assert compose(config_name="config", overrides=["+experiment=table1_50"]).num_seeds == 50


def test_wrong_type_and_unknown_field_fail_at_composition():
    with pytest.raises(ConfigCompositionException, match="heuristic.beta=abc"):
        _compose(["heuristic=util", "heuristic.beta=abc"])
    with pytest.raises(ConfigCompositionException, match="betta"):
        _compose(["heuristic=util", "heuristic.betta=0.3"])
    with pytest.raises(ConfigCompositionException, match="Could not override 'heuristic.beta'"):
        _compose(["heuristic.beta=0.3"])  # a field of another gate: heuristic=always has no beta


@pytest.mark.parametrize("override,message", [
    ("heuristic=util heuristic.beta=1.5", r"heuristic.beta=1.5 is outside \[0, 1\]"),
    ("heuristic.budget=-3", r"heuristic.budget=-3 is outside \[-1, inf\)"),
    ("oracle.error_rate=2", r"oracle.error_rate=2.0 is outside \[0, 1\]"),
    ("heuristic=margin heuristic.delta=-0.1", r"heuristic.delta=-0.1 is outside \[0, 1\]"),
    ("oracle=lazy oracle.p_silent=1.5", r"oracle.p_silent=1.5 is outside \[0, 1\]"),
    ("heuristic.name=psychic", "unknown heuristic 'psychic'"),
    ("learner.grad_mode=bptt", "learner.grad_mode=.bptt. is unknown; choose one of"),
    ("rollouts=some", "rollouts='some' is unknown"),
    ("schedule.max_length=0", "schedule.max_length=0 must be >= 1"),
    ("schedule.test_executions=0", "schedule.test_executions=0 must be >= 1"),
    ("schedule.test_steps=0", "schedule.test_steps=0 must be >= 1"),
    ("num_threads=0", "num_threads=0 must be >= 1"),
    ("env_workers=0", "env_workers=0 must be >= 1"),
    pytest.param("logger=wandb", "logger=wandb needs the wandb package",
                 marks=pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="wandb is installed")),
])
def test_out_of_range_values_fail_before_work(tmp_path, override, message):
    cfg = _compose(TINY_OVERRIDES + override.split())
    with pytest.raises(ConfigError, match=message):
        run_experiment(cfg, tmp_path)
    assert not (tmp_path / "metrics.json").exists()


BAD_SCENARIOS = {
    "unknown_action": ("{g1: {a: g2, z: g1}, g2: {b: g1}}", "{e1: {a: e1}}", "unknown action 'z'"),
    "dead_end": ("{g1: {a: g2}}", "{e1: {a: e1}}", "state 'g2' has no enabled action"),
    "bad_initial": ("{g1: {a: g1}}", "{e1: {a: e1}}", "initial state 'g9' is not a state"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_malformed_scenario_names_file_and_entry(tmp_path, case):
    control, black_box, message = BAD_SCENARIOS[case]
    initial = "g9" if case == "bad_initial" else "g1"
    (tmp_path / "scenario").mkdir()
    (tmp_path / "scenario" / f"{case}.yaml").write_text(textwrap.dedent(f"""\
        defaults: [/schema/scenario/automata@_here_, _self_]
        actions: [a, b]
        control: {{initial: {initial}, transitions: {control}}}
        black_box: {{initial: e1, transitions: {black_box}}}
        """))
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"scenario={case}", "hydra.searchpath=[file://" + str(tmp_path) + "]"] + TINY_OVERRIDES,
                      return_hydra_config=False)
    with pytest.raises(ScenarioError, match=message):
        run_experiment(cfg, tmp_path / "out")
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_missing_initial_state_is_reported(tmp_path):
    from tsc.scenarios import parse_scenario

    with pytest.raises(ScenarioError, match=r"mine.yaml: 'control.initial' is missing"):
        parse_scenario({"actions": ["a"], "control": {"transitions": {"g": {"a": "g"}}},
                        "black_box": {"initial": "e", "transitions": {"e": {"a": "e"}}}}, where="mine.yaml")


def test_run_without_hydra_and_resume_skip(tmp_path):
    cfg = _compose(["scenario=cases", "heuristic=util", "num_seeds=2", "logger=none"] + TINY_OVERRIDES)
    first = run_experiment(cfg, tmp_path)
    stored = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("test/failure_pct", "test/failure_pct_std", "test/failure_pct_per_seed", "test/queries_per_execution",
                "train/queries_per_epoch", "train/failure_pct_per_epoch"):
        assert key in stored
    assert len(stored["test/failure_pct_per_seed"]) == 2 and len(stored["train/queries_per_epoch"]) == 2
    assert stored["test/failure_pct_std"] == pytest.approx(statistics.stdev(stored["test/failure_pct_per_seed"]))
    (tmp_path / "metrics.json").write_text(json.dumps({**stored, "marker": 1}))
    assert run_experiment(cfg, tmp_path)["marker"] == 1  # complete: skipped
    cfg.force = True
    assert "marker" not in run_experiment(cfg, tmp_path)  # force re-runs
    assert first["test/failure_pct"] == stored["test/failure_pct"]


def test_rollouts_all_and_lunar_render(tmp_path):
    from tsc.rollouts import load_rollouts

    cfg = _compose(["scenario=cases", "heuristic=util", "num_seeds=2", "logger=none", "rollouts=all"] + TINY_OVERRIDES)
    run_experiment(cfg, tmp_path / "auto")
    rollouts, names = load_rollouts(tmp_path / "auto")
    assert rollouts["train"].shape[0] == 2 and {"epoch", "execution"} <= set(rollouts["train"].keys())
    assert rollouts["test"].shape == (2, 3, 10) and names["control_states"] == ["g1", "g2"]

    cfg = _compose(["scenario=lunar", "heuristic=always_test", "num_seeds=1", "logger=none", "scenario.render=true",
                    "scenario.episode_steps=15", "scenario.test_episodes=1", "schedule.epochs=1"])
    metrics = run_experiment(cfg, tmp_path / "lunar")
    assert (tmp_path / "lunar" / "test_episode.gif").stat().st_size > 1000
    assert metrics["test/failure_pct"] == 0.0 and sum(metrics["test/outcomes"].values()) == 1


def test_a_domain_of_one_module_and_one_yaml(tmp_path):
    """tests/toy_domain.py and a scenario file naming it as its kind: nothing else."""
    from tsc.report import report

    (tmp_path / "scenario").mkdir()
    (tmp_path / "scenario" / "pattern.yaml").write_text("kind: tests.toy_domain\nname: pattern\npattern: abb\n")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scenario=pattern", "hydra.searchpath=[file://" + str(tmp_path) + "]",
                                                       "num_seeds=2"] + TINY_OVERRIDES)
    metrics = run_experiment(cfg, tmp_path / "sweep" / "job")
    assert metrics["config"]["kind"] == "tests.toy_domain" and len(metrics["test/failure_pct_per_seed"]) == 2
    assert "pattern/teacher" in report(tmp_path / "sweep", trusted={"tests.toy_domain"})[0].read_text()
    (tmp_path / "scenario" / "bad.yaml").write_text("kind: tests.toy_domain\npattern: abc\n")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scenario=bad", "hydra.searchpath=[file://" + str(tmp_path) + "]"])
    with pytest.raises(ScenarioError, match="pattern must be a non-empty string of a and b"):
        run_experiment(cfg, tmp_path / "bad")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scenario=cases", "scenario.kind=nowhere.domain"])
    with pytest.raises(ScenarioError, match="unknown scenario kind 'nowhere.domain'"):
        run_experiment(cfg, tmp_path / "unknown")


def test_progress_lines_say_the_epochs_and_the_test(tmp_path, monkeypatch, capsys, caplog):
    import logging

    import tsc.experiment

    caplog.set_level(logging.INFO, logger="tsc")
    monkeypatch.setattr(tsc.experiment, "PROGRESS_EVERY", 0.0)  # every epoch, and the test counts as long
    cfg = _compose(["scenario=cases", "heuristic=none", "num_seeds=1", "logger=none"] + TINY_OVERRIDES)
    run_experiment(cfg, tmp_path)
    out = capsys.readouterr().out + caplog.text  # printed, or logged where logging is set up
    assert "epoch 1/2" in out and "epoch 2/2" in out and "(1 runs): testing" in out


@pytest.mark.parametrize("group", ["scenario", "oracle", "heuristic", "learner"])
def test_config_container_is_omegaconfs_conversion_of_the_whole_config(group):
    """What metrics.json's ``job`` and the checkpoint keep of a config (``config_container``:
    its parts each converted once per process) is OmegaConf's conversion of the whole
    config, types included (``repr``: 1 is not 1.0): for every option of every group,
    after a value changed since the first conversion, with an int in a float field of a
    config made in Python, and with interpolations (converted whole)."""
    import dataclasses

    from omegaconf import OmegaConf

    from tsc.experiment import config_container, to_config

    def check(cfg):
        assert repr(config_container(cfg)) == repr(OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True))

    for option in sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml")):
        if option in ("highway",) and importlib.util.find_spec("highway_env") is None:
            continue
        cfg = to_config(_compose([f"{group}={option}", "heuristic=util"] if group != "heuristic" else [f"{group}={option}"]))
        check(dataclasses.replace(cfg, output_dir="/tmp/a job"))
        check(cfg)
    cfg = to_config(_compose(["heuristic=util", "scenario=strategy"]))
    check(cfg)
    cfg.heuristic.beta, cfg.scenario.name = 0.5, "renamed"  # the same objects, changed: converted again
    check(cfg)
    cfg.heuristic.beta = 1  # an int where the schema says float: OmegaConf's 1.0
    check(cfg)
    check(dataclasses.replace(cfg, output_dir="${scenario.name}"))
    cfg.heuristic.name = "${scenario.kind}"  # an interpolation that reads another part
    check(cfg)


def test_config_files_read_as_omegaconf_loads_them_each_time_afresh(tmp_path):
    """Hydra reads each file through tsc's guard, which parses a text once per process:
    every config file gives what OmegaConf.load gives (types included), a fresh config
    each time (a change to one is not in the next), and a changed file is read anew."""
    from hydra._internal.core_plugins.file_config_source import FileConfigSource
    from omegaconf import OmegaConf

    source = FileConfigSource(provider="test", path=f"file://{ROOT / 'conf'}")
    for path in sorted((ROOT / "conf").rglob("*.yaml")):
        name = str(path.relative_to(ROOT / "conf"))
        first = source.load_config(name).config
        assert OmegaConf.to_yaml(first) == OmegaConf.to_yaml(OmegaConf.load(path)), name
        with open_dict(first):
            first["changed"] = 1
        assert "changed" not in source.load_config(name).config
    own = FileConfigSource(provider="test", path=f"file://{tmp_path}")
    (tmp_path / "a.yaml").write_text("x: 1\n")
    assert own.load_config("a.yaml").config.x == 1
    (tmp_path / "a.yaml").write_text("x: 2.5\n")
    assert own.load_config("a.yaml").config.x == 2.5
