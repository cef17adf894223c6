import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from tsc.envs.lunar import (
    DEFAULT_EDGES, DIMENSIONS, INJECT, WITHHOLD, DiscretizeTransform, LunarSharedEnv, Operator, observation_bounds,
    uniform_edges,
)
from tsc.core import TABLES
from tsc.gates import builtin_gates, gate_for
from tsc.domains.lunar import LunarScenario, LunarTrainer, restriction_oracle_tables
from tsc.config import Schedule
from tsc.runs import RunSpec
from tests.conftest import run
from tsc.rng import CounterRNG, derive_keys


def test_specs():
    check_env_specs(TransformedEnv(LunarSharedEnv(2), DiscretizeTransform()))


@pytest.mark.parametrize("wanted,control,executed,failure", [
    (2, INJECT, 2, False),    # operator fires the main engine, fuel flows: success
    (2, WITHHOLD, 0, True),   # operator fires, fuel withheld: the lander idles, failure
    (0, WITHHOLD, 0, False),  # operator idles, nothing injected: success
    (0, INJECT, 0, True),     # fuel injected for nothing: failure
    (1, INJECT, 1, False), (3, WITHHOLD, 0, True),
])
def test_restriction_protocol_and_success_rule(wanted, control, executed, failure):
    env = LunarSharedEnv(1)
    td = env.reset()
    td["black_box", "action"] = torch.tensor([wanted])
    td["action"] = torch.tensor([control])
    nxt = env.step(td)["next"]
    assert nxt["executed_action"].item() == executed
    assert nxt["failure"].item() is failure
    assert nxt["last_action"].item() == control


def test_discretisation_edges():
    d = DiscretizeTransform({"x": [-1.0, 0.0, 1.0, 2.0]})
    assert d.num_states == 5 ** 6
    obs = torch.tensor([[-5.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0, 0.0, 0.0], [9.0, 2.0, 7.0, 7.0, 4.0, 7.0]])
    bins = d.bin_indices(obs)
    assert bins[:, 0].tolist() == [0, 2, 4]
    assert bins[2].tolist() == [4] * 6
    assert d._apply_transform(obs)[2].item() == 5 ** 6 - 1
    with pytest.raises(ValueError, match="increasing"):
        DiscretizeTransform({"y": [1.0, 0.0]})
    with pytest.raises(ValueError, match="unknown discretisation dimension"):
        DiscretizeTransform({"z": [0.0]})


@pytest.mark.parametrize("edges", [None, {"x": [0.0], "y": [-1.0, 0.0, 1.0, 2.0, 3.0, 4.0]}, {"angle": [0.0, 0.0, 1.0]}])
def test_the_control_state_is_the_bins_of_torch_bucketize_in_mixed_radix(edges):
    """The state is computed for all coordinates at once; it must be what binning each
    with ``torch.bucketize`` gives, on the edges, at the infinities and for NaN too."""
    d = DiscretizeTransform(edges)
    obs = torch.randn(3000, 8, generator=torch.Generator().manual_seed(0)) * 3
    on_edges = torch.tensor([e[0].item() for e in d.edges] + [0.0, 0.0])
    obs[:100] = on_edges
    obs[100:200] = torch.nextafter(on_edges, torch.tensor(math.inf))
    obs[200:300] = torch.nextafter(on_edges, torch.tensor(-math.inf))
    obs[300:310, :6], obs[310:320, :6], obs[320:330, :3] = math.inf, -math.inf, math.nan
    bins = torch.stack([torch.bucketize(obs[:, i].contiguous(), e) for i, e in enumerate(d.edges)], -1)
    expected = torch.zeros(len(obs), dtype=torch.long)
    for i, b in enumerate(d.bins):
        expected = expected * b + bins[:, i]
    assert torch.equal(d.bin_indices(obs), bins)
    assert torch.equal(d.state_of(obs), expected)
    assert torch.equal(d.state_of(obs.view(30, 100, 8)), expected.view(30, 100))


def test_the_noisy_operators_action_is_rng_choice_over_the_four():
    keys = derive_keys(0, torch.arange(500))
    noisy = Operator("noisy", p=1.0, num_landers=500)
    expected = CounterRNG(keys)
    expected.uniform()
    assert torch.equal(noisy(torch.zeros(500, dtype=torch.long), CounterRNG(keys)),
                       expected.choice(torch.ones(500, 4, dtype=torch.bool)))


def test_a_partial_reset_forgets_only_the_reset_landers_last_action():
    laggy = Operator("laggy", p=0.0, num_landers=3)  # p = 0: it follows the pilot, and remembers
    laggy.last = torch.tensor([3, 2, 1])
    laggy.reset(torch.tensor([False, True, False]))
    assert laggy.last.tolist() == [3, 0, 1]
    wanted = laggy(torch.tensor([2, 2, 2]), CounterRNG(derive_keys(0, torch.arange(3))), torch.tensor([True, False, False]))
    assert wanted.tolist() == [2, 2, 2] and laggy.last.tolist() == [2, 0, 1]  # only the lander that started


def test_default_edges_are_equal_width_over_the_observation_space():
    low, high = observation_bounds()
    assert low[0] == -2.5 and high[4] == pytest.approx(2 * math.pi)
    for d, lo, hi in zip(DIMENSIONS, low, high):
        widths = np.diff([lo, *DEFAULT_EDGES[d], hi])
        assert np.allclose(widths, (hi - lo) / 5, atol=1e-5), d
    conf = yaml.safe_load((Path(__file__).parents[1] / "conf/scenario/lunar.yaml").read_text())
    assert conf["edges"] == uniform_edges() == DEFAULT_EDGES  # the config shows the code's default
    # a coordinate the lander never leaves falls in one bin: the centre one
    assert DiscretizeTransform().bin_indices(torch.zeros(6)).tolist() == [2] * 6


def test_operators():
    env = LunarSharedEnv(4)
    env.set_episode_seeds([1, 2, 3, 4])
    seen = env.reset_copies()
    from gymnasium.envs.box2d.lunar_lander import heuristic

    expected = [heuristic(e, o) for e, o in zip(env.landers, seen["observation"])]
    assert seen["pilot"].tolist() == expected  # the pilot's actions, read by each lander's copy
    pilot = torch.as_tensor(seen["pilot"])
    assert Operator("heuristic", num_landers=4)(pilot, env.rng).tolist() == expected
    laggy = Operator("laggy", p=1.0, num_landers=4)
    laggy.last = torch.tensor([3, 3, 3, 3])
    assert laggy(pilot, env.rng).tolist() == [3, 3, 3, 3]  # always repeats
    noisy = Operator("noisy", num_landers=2000)
    acts = noisy(torch.full((2000,), 2), CounterRNG(derive_keys(0, torch.arange(2000))))
    changed = (acts != 2).float().mean().item()
    assert 0.08 < changed < 0.16  # p = 0.15, of which 1/4 redraws the same action
    with pytest.raises(ValueError, match="unknown operator"):
        Operator("sleepy")


def test_teacher_equals_expert_inject_iff_fires():
    tables = restriction_oracle_tables(7)
    teacher, expert = tables[TABLES.index("teacher")], tables[TABLES.index("expert")]
    assert torch.equal(teacher, expert) and teacher[3].tolist() == [[True, False], [False, True]]


@pytest.mark.parametrize("heuristic", [g.name for g in builtin_gates()])
def test_smoke_run_per_heuristic(heuristic):
    runs = [run(1, heuristic, beta=0.9, at_test=True)]
    gate = gate_for(heuristic)
    trainer = LunarTrainer(LunarScenario(episode_steps=25, test_episodes=2), runs, Schedule(epochs=2))
    trainer.train()
    (result,) = trainer.test()
    assert len(result.train_queries_per_epoch) == 2
    assert sum(result.test_outcomes.values()) == 2
    if gate.asks_always:
        assert result.test_failure_pct == 0.0 and result.test_queries_per_200_steps == 200.0
    if gate.baseline:  # No Oracle and Random never ask
        assert result.train_queries_per_epoch == [0.0, 0.0]


def test_lunar_run_in_a_batch_equals_run_alone():
    """Episodes end at different steps; a run's draws must not depend on its neighbours'."""
    scenario = LunarScenario(episode_steps=200, test_episodes=2)  # long enough for episodes of different lengths
    runs = [run(s, h, beta=0.9) for s, h in ((0, "util"), (1, "none"), (0, "rl"), (2, "random"))]

    def numbers(batch):
        trainer = LunarTrainer(scenario, batch, Schedule(epochs=2))
        trainer.train()
        return [(r.train_failure_pct_per_epoch, r.train_steps_per_epoch, r.train_queries_per_epoch,
                 r.test_failure_pct, r.test_total_reward) for r in trainer.test()]

    batch = numbers(runs)
    assert len({tuple(r[1]) for r in batch}) > 1, "the episodes should end at different steps"
    for i, one in enumerate(runs):
        assert numbers([one])[0] == batch[i], one


def test_outcomes_count_landings():
    """The operator alone (always queried) lands when given long enough episodes."""
    trainer = LunarTrainer(LunarScenario(episode_steps=400, test_episodes=5),
                           [RunSpec(seed=1, heuristic="always", at_test=True)], Schedule(epochs=1))
    trainer.train()
    (result,) = trainer.test()
    assert result.test_outcomes["landed"] >= 3 and sum(result.test_outcomes.values()) == 5
