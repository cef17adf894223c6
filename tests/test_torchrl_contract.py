"""tsc's envs inside a TorchRL user's code: the env contract on every domain.

A partial reset restarts only the copies it names, every reset starts a fresh
episode (copies differ, a seed reproduces), TorchRL's transforms compose, and a
``Collector``, ``SerialEnv``/``ParallelEnv`` and a replay buffer gather episodes
that are never mixed. The highway part runs where the extra is installed.
"""

import importlib.util
from functools import partial

import pytest
import torch
from torchrl._utils import seed_generator
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler
from torchrl.envs import Compose, InitTracker, ParallelEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import RandomPolicy, check_env_specs

from tests.conftest import load_scenario
from tsc.envs.automata import SharedAutomataEnv
from tsc.envs.lunar import DiscretizeTransform, LunarSharedEnv

HIGHWAY = importlib.util.find_spec("highway_env") is not None
needs_highway = pytest.mark.skipif(not HIGHWAY, reason="needs the highway extra: pip install -e '.[highway]'")


def lunar(n: int = 4, max_steps: int = 200) -> TransformedEnv:
    return TransformedEnv(LunarSharedEnv(n, max_steps=max_steps), DiscretizeTransform())


def highway(n: int = 3, max_steps: int = 6) -> TransformedEnv:
    from tsc.envs.highway import GapTransform, HighwaySharedEnv

    return TransformedEnv(HighwaySharedEnv(n, max_steps=max_steps), GapTransform())


def automata(n: int = 3) -> SharedAutomataEnv:
    return SharedAutomataEnv(load_scenario("cases"), batch_size=n)


DOMAINS = {"automata": automata, "lunar": lunar, "highway": pytest.param(highway, marks=needs_highway)}
GYMNASIUM = {"lunar": lunar, "highway": pytest.param(highway, marks=needs_highway)}


def position(td) -> torch.Tensor:
    """What a copy's episode moves continuously, ``[..., 2]``: the lander's x, y or
    the ego's x (along the road, absolute) and y."""
    observation = td["observation"]
    return observation[..., :2] if observation.dim() == td.batch_dims + 1 else observation[..., 0, 1:3]


def max_move(td) -> float:
    """The largest move between consecutive steps of an episode, as TorchRL hands them out."""
    return float((position(td["next"]) - position(td)).abs().max())


# the largest move in one step: a lander's x, y (about 0.03 here; a respawn jumps to y 1.4),
# an ego's x at up to 30 m/s for one second (a respawn goes back hundreds of metres)
MOVES = {"lunar": 0.1, "highway": 45.0}


@pytest.mark.parametrize("make", DOMAINS.values(), ids=DOMAINS.keys())
def test_specs_hold_with_torchrl_transforms(make):
    env = make()
    check_env_specs(env)
    check_env_specs(env.append_transform(Compose(StepCounter(5), RewardSum(), InitTracker())))


def test_step_counter_composes():
    """The issue's repro: the env's own step count clashed with StepCounter's."""
    env = TransformedEnv(LunarSharedEnv(2), Compose(DiscretizeTransform(), StepCounter()))
    rollout = env.rollout(3)
    assert rollout["next", "step_count"].squeeze(-1).tolist() == [[1, 2, 3], [1, 2, 3]]


def test_each_copy_counts_its_own_steps_to_max_steps():
    env = TransformedEnv(lunar(2, max_steps=5), StepCounter())
    td = env.reset()
    for _ in range(3):
        td = env.step(env.rand_action(td))["next"]
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    for _ in range(2):
        td = env.step(env.rand_action(td))["next"]
    assert td["step_count"].squeeze(-1).tolist() == [2, 5]
    assert td["truncated"].squeeze(-1).tolist() == [False, True]


@pytest.mark.parametrize("make", DOMAINS.values(), ids=DOMAINS.keys())
def test_a_partial_reset_restarts_only_the_copies_it_names(make):
    """Copy 0 is reset mid-episode; copy 1 goes on exactly as in the same env left alone."""
    alone, reset = make(), make()
    for env in (alone, reset):
        env.set_seed(7)
    actions = torch.randint(0, alone.action_spec.n, (8, alone.batch_size[0]), generator=torch.Generator().manual_seed(0))
    tds = [alone.reset(), reset.reset()]
    seen = {0: [], 1: []}
    for t, action in enumerate(actions):
        if t == 3:
            tds[1]["_reset"] = torch.tensor([[True]] + [[False]] * (reset.batch_size[0] - 1))
            tds[1] = reset.reset(tds[1])
        for k, env in enumerate((alone, reset)):
            tds[k]["action"] = action
            tds[k] = env.step(tds[k])
            seen[k].append(tds[k]["next"].exclude("action_mask").clone())
            tds[k] = tds[k]["next"]
    others = [torch.stack(seen[k])[:, 1:] for k in (0, 1)]
    key = "control_state" if "observation" not in others[0].keys() else "observation"
    assert torch.equal(others[0][key], others[1][key])
    assert not torch.equal(torch.stack(seen[0])[3:, 0][key], torch.stack(seen[1])[3:, 0][key])


@pytest.mark.parametrize("make", GYMNASIUM.values(), ids=GYMNASIUM.keys())
def test_every_reset_starts_a_fresh_episode_and_a_seed_reproduces_them(make):
    def starts(env, seed=None, resets=3):
        if seed is not None:
            env.set_seed(seed)
        return torch.stack([env.reset()["observation"] for _ in range(resets)])  # [reset, copy, ...]

    env = make()
    unseeded = starts(env, resets=2)
    assert not torch.equal(unseeded[0], unseeded[1])  # two resets in a row
    assert not torch.equal(unseeded[0, 0], unseeded[0, 1])  # copies, without set_seed
    seeded = starts(env, seed=123)
    assert all(not torch.equal(seeded[i, 0], seeded[j, 0]) for i, j in ((0, 1), (0, 2), (1, 2)))
    assert torch.equal(seeded, starts(make(), seed=123))
    assert not torch.equal(seeded, starts(make(), seed=124))


def test_set_seed_returns_the_next_seed_and_seeds_sub_envs_apart():
    env = lunar(2)
    assert env.set_seed(5) == seed_generator(5)
    serial = SerialEnv(2, partial(lunar, 2))
    serial.set_seed(5)
    first = serial.reset()["observation"]  # [sub-env, copy, 8]
    assert not torch.equal(first[0], first[1])
    serial.close()


def collect(make, seed: int, frames: int, per_batch: int):
    """What a TorchRL user's ``Collector`` gathers from ``make()`` with a random policy."""
    env = TransformedEnv(make(), Compose(InitTracker(), RewardSum()))
    env.set_seed(seed)
    torch.manual_seed(seed)
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=per_batch, total_frames=frames)
    data = torch.cat(list(collector), dim=1)
    collector.shutdown()
    return data


def episodes(data) -> list:
    ids = data["collector", "traj_ids"]
    return [data[ids == k] for k in ids.unique()]


def check_episodes(data, moves: float) -> None:
    """Each episode starts at a reset (and only there), from its own start, and moves
    continuously: no step of it comes from another episode."""
    found = episodes(data)
    assert len(found) > data.batch_size[0]  # copies ran past their first episode: partial resets happened
    for episode in found:
        assert episode["is_init"][0] and not episode["is_init"][1:].any()
        assert not episode["done"][:-1].any()
        assert max_move(episode) < moves
    starts = torch.stack([e["observation"][0].flatten() for e in found])
    assert len(starts.unique(dim=0)) == len(found)


def test_a_collector_over_4_lunar_copies_gathers_whole_episodes_and_a_seed_gives_the_same_frames():
    """The issue's done-when: 2,000 frames over 4 copies."""
    data = collect(lunar, seed=3, frames=2000, per_batch=400)
    assert data.numel() == 2000
    check_episodes(data, MOVES["lunar"])
    assert (data == collect(lunar, seed=3, frames=2000, per_batch=400)).all()


@needs_highway
def test_a_collector_over_highway_copies_gathers_whole_episodes():
    check_episodes(collect(highway, seed=1, frames=45, per_batch=15), MOVES["highway"])


def test_a_collector_over_automata_copies_with_a_step_counter():
    """The automata never end: StepCounter truncates, and every execution restarts
    from the initial joint state, its copies on streams of their own."""
    env = TransformedEnv(automata(4), Compose(StepCounter(6), InitTracker()))
    env.set_seed(2)
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=48, total_frames=96)
    data = torch.cat(list(collector), dim=1)
    collector.shutdown()
    initial = automata(1).reset()
    for episode in episodes(data):
        assert episode.shape[0] == 6 and episode["step_count"].squeeze(-1).tolist() == list(range(6))
        assert episode["control_state"][0] == initial["control_state"][0]
    paths = data["next", "control_state"].view(4, -1)
    assert len(paths.unique(dim=0)) > 1


def test_serial_and_parallel_envs_give_the_same_episodes():
    """Landers crash at different steps: TorchRL resets them one by one, past their ends."""
    rollouts = []
    for batched in (SerialEnv, partial(ParallelEnv, mp_start_method="fork")):
        env = batched(2, partial(lunar, 2))
        env.set_seed(11)
        torch.manual_seed(0)
        rollouts.append(env.rollout(120, break_when_any_done=False))
        env.close()
    serial, parallel = rollouts
    ended = serial["next", "done"].squeeze(-1).nonzero()  # [sub-env, lander, step] of each end
    assert len(ended[:, 2].unique()) >= 2  # landers ended at different steps: partial resets
    assert torch.equal(serial["observation"], parallel["observation"])
    assert max_move(serial) < MOVES["lunar"]


def test_a_replay_buffer_samples_slices_of_one_episode():
    data = collect(lunar, seed=5, frames=800, per_batch=400)
    buffer = ReplayBuffer(storage=LazyTensorStorage(800), batch_size=64,
                          sampler=SliceSampler(slice_len=8, traj_key=("collector", "traj_ids")))
    buffer.extend(data.reshape(-1))
    for _ in range(3):
        sample = buffer.sample().view(-1, 8)
        assert (sample["collector", "traj_ids"] == sample["collector", "traj_ids"][:, :1]).all()
        assert max_move(sample) < MOVES["lunar"]
