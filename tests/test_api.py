"""tsc.make_env and tsc.make_policy: tsc's envs and control in a TorchRL user's code.

The env of any domain keeps TorchRL's contract with its oracle's answers injected;
the policy keeps its recurrent state in the tensordict (restarted at ``is_init``), a
``Collector`` drives it, and given a trained run it acts exactly as that run's own
test did, step for step.
"""

import importlib.util

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy, check_env_specs

import tsc
from tsc.checkpoint import CheckpointError
from tsc.config import config_dir
from tsc.core import ConfigError, stream
from tsc.gates import builtin_gates
from tsc.oracles import builtin_oracles
from tsc.experiment import run_experiment
from tsc.rollouts import load_rollouts

HIGHWAY = importlib.util.find_spec("highway_env") is not None
needs_highway = pytest.mark.skipif(not HIGHWAY, reason="needs the highway extra: pip install -e '.[highway]'")
LUNAR = ["scenario.episode_steps=25"]
SCENARIOS = [("strategy", []), ("lunar", LUNAR),
             pytest.param("highway", ["scenario.episode_steps=4"], marks=needs_highway)]


def actions_of(env, seed: int, steps: int = 12):
    """A random policy's rollout, drawn from torch's generator seeded with ``seed``."""
    torch.manual_seed(seed)
    return env.rollout(steps, RandomPolicy(env.action_spec), break_when_any_done=False)


@pytest.mark.parametrize("scenario,overrides", SCENARIOS)
def test_make_env_gives_the_domains_env_with_its_oracle(scenario, overrides):
    env = tsc.make_env(scenario, oracle="expert", num_envs=3, seed=4, overrides=overrides)
    check_env_specs(env)
    env.set_seed(4)  # check_env_specs stepped it: from the start again
    td = actions_of(env, 0)
    # the expert's answer is one of the actions it names, for every copy and step
    answer = td["oracle", "action"]
    assert bool(td["oracle", "available"].gather(-1, answer.unsqueeze(-1)).all())
    same = actions_of(tsc.make_env(scenario, oracle="expert", num_envs=3, seed=4, overrides=overrides), 0)
    assert torch.equal(td["oracle", "action"], same["oracle", "action"])
    assert torch.equal(td["next", "reward"], same["next", "reward"])


def test_set_seed_seeds_the_oracles_answers_too():
    """Copies differ, seeds differ, and the oracle's stream is not the env's."""
    answers = {}
    for seed in (1, 2):
        env = tsc.make_env("strategy", oracle="teacher", num_envs=4, overrides=["oracle.error_rate=0.5"])
        env.set_seed(seed)
        answers[seed] = actions_of(env, 0, 30)["oracle", "erred"]
    assert not torch.equal(answers[1], answers[2])
    assert not all(torch.equal(answers[1][0], answers[1][k]) for k in range(1, 4))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Small trained runs with their test rollouts, by (scenario, heuristic, learner)."""
    folder = tmp_path_factory.mktemp("trained")

    def train(scenario: str, heuristic: str, learner: str, overrides=()):
        out = folder / f"{scenario}_{heuristic}_{learner}"
        if not out.exists():
            cfg = tsc.make_config(scenario, heuristic=heuristic, learner=learner, overrides=[
                "seed=5", "num_seeds=2", "schedule.epochs=3", "schedule.test_executions=3", "schedule.test_steps=20",
                "rollouts=test", "progress=false", *overrides])
            run_experiment(cfg, out)
        return out

    return train


@pytest.mark.parametrize("scenario,heuristic,learner,overrides", [
    ("strategy", "util_test", "iosti", []),
    ("cases", "entropy_test", "gru", ["schedule.epochs=1"]),  # the general loop: fewer epochs
    ("strategy", "rl_test", "mlp", ["schedule.epochs=1"]),
    ("lunar", "always_test", "iosti", [*LUNAR, "scenario.test_episodes=3", "heuristic.budget=4"]),
])
def test_a_trained_runs_policy_acts_as_its_test_did(trained, scenario, heuristic, learner, overrides):
    """make_policy(run=...) in a TorchRL rollout, on make_env's env keyed as tsc's test
    keys it: the same probabilities, queries and actions as the run's saved test."""
    folder = trained(scenario, heuristic, learner, overrides)
    saved = load_rollouts(folder)[0]["test"]
    for k, seed in enumerate((5, 6)):
        policy = tsc.make_policy(run=str(folder), seed=seed)
        env = tsc.make_env(scenario, num_envs=3, overrides=overrides).append_transform(policy.make_tensordict_primer())
        keys = torch.tensor([seed])
        env.base_env.set_stream_keys(stream(keys, "test/env", 3))
        env.oracle.set_stream_keys(stream(keys, "test/oracle", 3))
        policy.loop.trainer.begin_execution(env.base_env, "test", 0)  # the episodes' seeds (gymnasium domains)
        mine = env.rollout(saved.shape[-1], policy, break_when_any_done=False)
        theirs = saved[k]
        # the test counts each copy's steps until its episode ends; the rollout goes on into a new one
        running = torch.cat([torch.ones(3, 1, dtype=torch.bool),
                             ~theirs["next", "done"].squeeze(-1).cumsum(-1).bool()[:, :-1]], -1)
        for key in ("action", ("gate", "query"), ("learner", "action"), ("learner", "probs"), "control_state"):
            assert torch.equal(mine[key][running], theirs[key][running]), (seed, key)
        assert bool(theirs["gate", "query"][running].any()), "a test that never queries checks no gate"


def test_the_recurrent_state_lives_in_the_tensordict_and_restarts_at_is_init():
    policy = tsc.make_policy("strategy", heuristic="entropy")
    env = tsc.make_env("strategy", num_envs=2).append_transform(policy.make_tensordict_primer())
    td = env.rollout(6, policy, break_when_any_done=False)
    h, c = (("learner", f"recurrent_state_{x}") for x in "hc")
    assert set(policy.shapes) == {"h", "c"}
    assert torch.equal(td[h][:, 1:], td[("next", *h)][:, :-1])  # carried from step to step, as TorchRL's modules do
    assert bool(td[("next", *h)].abs().sum() > 0)
    start = env.reset()
    zero = policy(start.clone())
    start.set(h, torch.randn(2, 5))
    start.set(c, torch.randn(2, 5))
    garbage = policy(start.clone())  # is_init: the state given is not read
    assert torch.equal(zero["learner", "probs"], garbage["learner", "probs"])
    assert torch.equal(zero[("next", *h)], garbage[("next", *h)])
    later = td[:, 3].clone()
    later.set(h, torch.randn(2, 5))  # past the start the state given is the state used
    assert not torch.equal(policy(later.clone())[("next", *h)], td[:, 3][("next", *h)])


def test_a_policy_without_the_primer_says_so():
    policy = tsc.make_policy("strategy")
    with pytest.raises(ConfigError, match="make_tensordict_primer"):
        tsc.make_env("strategy").rollout(3, policy)


def collect(seed: int):
    policy = tsc.make_policy("lunar", heuristic="always", seed=seed, phase="train", overrides=[*LUNAR,
                                                                                              "heuristic.budget=2"])
    env = tsc.make_env("lunar", num_envs=4, seed=seed, overrides=LUNAR).append_transform(
        policy.make_tensordict_primer())
    collector = Collector(env, policy, frames_per_batch=400, total_frames=2000)
    data = torch.cat(list(collector), dim=1)
    collector.shutdown()
    return data


def test_a_collector_drives_the_policy_over_lunar_copies():
    data = collect(3)
    assert data.batch_size == (4, 500)
    started = data["is_init"].squeeze(-1)
    assert bool(started[:, 0].all()) and int(started.sum()) > 4 * 2  # partial resets, several episodes a lander
    # every episode starts from a reset with zero recurrent state, and the gate's budget (2) restarts with it
    assert float(data["learner", "recurrent_state_h"][started].abs().max()) == 0.0
    episode = started.long().cumsum(-1)
    for copy in range(4):
        queries = torch.zeros(int(episode[copy].max()) + 1, dtype=torch.long).index_add_(
            0, episode[copy], data["gate", "query"][copy].long())[1:]
        assert bool((queries[:-1] == 2).all()), queries  # every finished episode asked twice, no more
    starts = data["observation"][started]
    assert len(torch.unique(starts, dim=0)) == len(starts)  # episodes start apart
    assert torch.equal(collect(3)["observation"], data["observation"])  # the same seed, the same frames


def test_bad_input_is_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="scenario"):
        tsc.make_env("nowhere")
    with pytest.raises(ConfigError, match="num_envs"):
        tsc.make_env("strategy", num_envs=0)
    with pytest.raises(ConfigError, match="phase"):
        tsc.make_policy("strategy", phase="later")
    with pytest.raises(ConfigError, match="human"):
        tsc.make_policy("strategy", oracle="human")
    with pytest.raises(ConfigError, match="heuristic.beta"):
        tsc.make_policy("strategy", heuristic="util", overrides=["heuristic.beta=7"])
    with pytest.raises(CheckpointError):
        tsc.make_policy(run=str(tmp_path))


def test_a_seed_must_be_the_runs(trained):
    folder = trained("strategy", "util_test", "iosti")
    with pytest.raises(ConfigError, match="not a seed of the run"):
        tsc.make_policy(run=str(folder), seed=0)
    with pytest.raises(ConfigError, match="leave scenario and learner out"):
        tsc.make_policy("strategy", run=str(folder))


def test_make_config_leaves_a_hydra_app_its_state():
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        before = GlobalHydra.instance().hydra
        cfg = tsc.make_config("cases", heuristic="util", overrides=["heuristic.beta=0.5"])
        assert GlobalHydra.instance().hydra is not None and GlobalHydra.instance().is_initialized()
        assert compose(config_name="config", overrides=["scenario=strategy"]).scenario.name == "strategy"
        assert before is not None
    assert (cfg.scenario.name, cfg.heuristic.name, cfg.heuristic.beta) == ("cases", "util", 0.5)


GATES = [gate.name for gate in builtin_gates()]
ORACLES = [oracle.name for oracle in builtin_oracles() if not oracle.person]


@pytest.mark.parametrize("heuristic,oracle", [*((g, "teacher") for g in GATES), *(("always", o) for o in ORACLES)])
def test_every_gate_and_oracle_acts_in_the_policy(heuristic, oracle):
    """From the registries: each built-in gate and oracle in make_policy, in a TorchRL
    rollout; the action is the oracle's answer where the control queried and the
    oracle answered (and was followed), else the learner's (the Random baseline's own)."""
    policy = tsc.make_policy("strategy", heuristic=heuristic, oracle=oracle, phase="train")
    env = tsc.make_env("strategy", oracle=oracle, num_envs=3, seed=1).append_transform(policy.make_tensordict_primer())
    td = env.rollout(30, policy, break_when_any_done=False)
    used = td["gate", "query"]
    for key in ("answered", "followed"):
        if ("oracle", key) in td.keys(True):
            used = used & td["oracle", key]
    if heuristic != "random":
        expected = torch.where(used, td["oracle", "action"], td["learner", "action"])
        assert torch.equal(td["action"], expected)
    if heuristic in ("always", "none"):
        assert bool(td["gate", "query"].all()) == (heuristic == "always")
