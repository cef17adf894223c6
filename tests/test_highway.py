"""The lane-change domain on highway-env (needs the extra: pip install -e '.[highway]')."""

import importlib.util
import math

import pytest
import torch

pytest.importorskip("highway_env")

from hydra import compose, initialize_config_dir  # noqa: E402
from torchrl.envs import TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from tests.conftest import ROOT  # noqa: E402
from tsc import engines, native  # noqa: E402
from tsc.configstore import register_configs  # noqa: E402
from tsc.domains.highway import DOMAIN, HighwayScenario, HighwayTrainer, restriction_oracle_tables  # noqa: E402
from tsc.envs.highway import (  # noqa: E402
    ALLOW, FASTER, IDLE, LANE_LEFT, LANE_RIGHT, RESTRICT, SIGNAL_LEFT, SIGNAL_RIGHT, Driver, GapTransform,
    HighwaySharedEnv, SafetyCriterion, target_lane,
)
from tsc.experiment import run_experiment  # noqa: E402
from tsc.learners.iosti import IostiConfig as LearnerConfig  # noqa: E402
from tsc.core import TABLES  # noqa: E402
from tsc.scenarios import ScenarioError  # noqa: E402
from tsc.config import Schedule  # noqa: E402
from tsc.runs import RunSpec  # noqa: E402
from tests.conftest import every_gate, run  # noqa: E402

register_configs()


def _free_side(ego) -> int:
    """A lane change into a lane that exists (3 lanes: left unless in the leftmost)."""
    return LANE_LEFT if ego.lane_index[2] > 0 else LANE_RIGHT


def _alone_on_the_road(env):
    """The first copy's highway with every other vehicle removed."""
    highway = env.highways[0]
    highway.road.vehicles = [highway.vehicle]
    return highway


def _put_beside(highway, action: int, ahead: float = 0.0, speed: float | None = None):
    """A vehicle in the lane ``action`` heads for, ``ahead`` metres ahead of the ego."""
    from highway_env.vehicle.behavior import IDMVehicle

    ego = highway.vehicle
    _from, _to, k = ego.lane_index
    lane = highway.road.network.get_lane((_from, _to, k - 1 if action == LANE_LEFT else k + 1))
    s = lane.local_coordinates(ego.position)[0] + ahead
    other = IDMVehicle(highway.road, lane.position(s, 0), lane.heading_at(s), ego.speed if speed is None else speed)
    highway.road.vehicles.append(other)
    return other


def test_specs():
    env = TransformedEnv(HighwaySharedEnv(2, max_steps=4), GapTransform())
    check_env_specs(env)
    spec = env.observation_spec["control_state"]
    assert spec.n == GapTransform().num_states == 25 and spec.shape == torch.Size([2])


@pytest.mark.parametrize("control", [RESTRICT, ALLOW])
def test_a_restricted_lane_change_keeps_the_lane(control):
    env = HighwaySharedEnv(1, max_steps=4)
    td = env.reset()
    highway = _alone_on_the_road(env)
    lane = highway.vehicle.lane_index
    change = _free_side(highway.vehicle)
    td["black_box", "action"] = torch.tensor([change])
    td["black_box", "state"] = torch.tensor([0])  # the change is safe: restricting it fails
    td["action"] = torch.tensor([control])
    nxt = env.step(td)["next"]
    assert nxt["executed_action"].item() == (IDLE if control == RESTRICT else change)
    assert (highway.vehicle.target_lane_index == lane) is (control == RESTRICT)
    assert nxt["failure"].item() is (control == RESTRICT)
    assert nxt["last_action"].item() == control


@pytest.mark.parametrize("control,failure", [(RESTRICT, True), (ALLOW, False)])
def test_speed_actions_always_pass(control, failure):
    env = HighwaySharedEnv(1, max_steps=4)
    td = env.reset()
    td["black_box", "action"] = torch.tensor([FASTER])
    td["black_box", "state"] = torch.tensor([0])
    td["action"] = torch.tensor([control])
    nxt = env.step(td)["next"]
    assert nxt["executed_action"].item() == FASTER
    assert nxt["failure"].item() is failure  # restricting when no change is wanted fails


def test_teacher_restricts_a_change_into_a_vehicle_beside_and_the_expert_allows_it():
    env = HighwaySharedEnv(1)
    env.start()
    highway = _alone_on_the_road(env)
    change = _free_side(highway.vehicle)
    teacher, expert, adversary = (restriction_oracle_tables(GapTransform().num_states)[TABLES.index(o)]
                                  for o in ("teacher", "expert", "adversary"))
    assert not env.criterion.forbids(highway, change)  # an empty target lane: both allow
    assert teacher[3, 0].tolist() == [False, True] and expert[3, 0].tolist() == [False, True]
    _put_beside(highway, change)
    assert env.criterion.forbids(highway, change) and not env.criterion.forbids(highway, FASTER)
    assert teacher[3, 1].tolist() == [True, False] and expert[3, 1].tolist() == [False, True]
    assert torch.equal(adversary, ~teacher)  # the adversary: the teacher's opposite


@pytest.mark.parametrize("ahead,speed,unsafe", [
    (30.0, None, False),   # 25 m of room at the same speed
    (8.0, None, True),     # a 3 m gap: below min_gap
    (30.0, 10.0, True),    # 25 m, but closing at 15+ m/s: less than 3 s to collision
    (-30.0, None, False),  # 25 m behind at the same speed
    (-30.0, 40.0, True),   # ... closing fast from behind
])
def test_safety_criterion_gaps_and_time_to_collision(ahead, speed, unsafe):
    env = HighwaySharedEnv(1)
    env.start()
    highway = _alone_on_the_road(env)
    change = _free_side(highway.vehicle)
    _put_beside(highway, change, ahead=ahead, speed=speed)
    assert env.criterion.forbids(highway, change) is unsafe
    looser = SafetyCriterion(min_gap=2.0, min_ttc=1.0)  # the scenario's thresholds: a 3 m gap, 1.7 s to collision pass
    assert looser.unsafe(highway.road, highway.vehicle, target_lane(highway.vehicle, change)) is False


def test_gap_transform_sees_the_signalled_lane():
    env = HighwaySharedEnv(1)
    env.start()
    highway = _alone_on_the_road(env)
    change = _free_side(highway.vehicle)
    _put_beside(highway, change, ahead=12.0, speed=highway.vehicle.speed - 5.0)
    obs = torch.as_tensor(highway.observation_type.observe()).unsqueeze(0)
    toward, away = (SIGNAL_LEFT, SIGNAL_RIGHT) if change == LANE_LEFT else (SIGNAL_RIGHT, SIGNAL_LEFT)
    t = GapTransform()
    front_gap, front_closing, rear_gap, rear_closing = t.gaps(obs, torch.tensor([toward]))[0].tolist()
    assert front_gap == pytest.approx(7.0, abs=0.5) and front_closing == pytest.approx(5.0, abs=0.5)
    assert rear_gap == math.inf and rear_closing == 0.0
    assert t.gaps(obs, torch.tensor([away]))[0, 0] == math.inf  # nothing in the other lane
    state = t.state_of(obs, torch.tensor([toward])).item()
    assert t.state_names()[state] == "front_gap in (0, 10], front_closing in (0, inf], rear_gap in (10, inf]"
    assert t.state_of(obs, torch.tensor([0])).item() == 0 and t.state_names()[0] == "no signal"
    with pytest.raises(ValueError, match="increasing"):
        GapTransform({"front_gap": [5.0, 1.0]})
    assert GapTransform({"front_closing": [], "rear_gap": []}).num_states == 5


def test_drivers():
    env = HighwaySharedEnv(8, driver=Driver("careless", p=1.0))
    wanted = env.start()["wanted"]
    braking = wanted == 4
    assert ((wanted == LANE_LEFT) | (wanted == LANE_RIGHT) | braking).all()  # p = 1: a change unless it must brake
    for kind in ("cautious", "impatient"):
        env = HighwaySharedEnv(2, driver=Driver(kind))
        assert env.start()["wanted"].shape == (2,)
    with pytest.raises(ValueError, match="unknown driver"):
        Driver("sleepy")
    with pytest.raises(ScenarioError, match=r"driver p=2.0 is outside \[0, 1\]"):
        DOMAIN.parse({"driver_p": 2.0}, name="highway", where="here")


def test_a_missing_highway_env_says_how_to_install_it(monkeypatch):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "highway_env" else find_spec(name, *a))
    with pytest.raises(ScenarioError, match=r"scenario=highway needs highway-env: pip install -e '.\[highway\]'"):
        DOMAIN.parse({}, name="highway", where="scenario file 'highway.yaml'")
    with pytest.raises(ImportError, match="needs highway-env"):
        HighwayTrainer(HighwayScenario(), [RunSpec(seed=0)], Schedule(epochs=1))


def _numbers(trainer):
    trainer.train()
    return [(r.train_failure_pct_per_epoch, r.train_steps_per_epoch, r.train_queries_per_epoch, r.test_failure_pct,
             r.test_total_reward, r.test_outcomes) for r in trainer.test()]


def test_a_run_in_a_batch_equals_the_run_alone_and_the_same_seed_the_same_numbers():
    scenario = HighwayScenario(episode_steps=8, test_episodes=2, driver="careless", driver_p=0.5)
    runs = [run(s, h, beta=0.9) for s, h in ((0, "util"), (1, "none"), (0, "always"))]
    batch = _numbers(HighwayTrainer(scenario, runs, Schedule(epochs=2)))
    assert len({r[5]["steps"] for r in batch}) > 1, "the test episodes should end at different steps"
    assert batch == _numbers(HighwayTrainer(scenario, runs, Schedule(epochs=2)))
    assert _numbers(HighwayTrainer(scenario, runs[1:2], Schedule(epochs=2)))[0] == batch[1]


def test_fused_step_loop_equals_autograd():
    runs = every_gate(native=True, beta=0.9)
    scenario = HighwayScenario(episode_steps=6, test_episodes=2, driver="careless", driver_p=0.5)

    def trainer(engine):
        return HighwayTrainer(scenario, runs, Schedule(epochs=2), LearnerConfig(engine=engine))

    reference = trainer("autograd")
    assert engines.choose(reference) is engines.GENERAL
    numbers = _numbers(reference)
    ours = trainer("fused")
    if native.module is not None:
        assert engines.choose(ours) is engines.FUSED_STEPS
    assert _numbers(ours) == numbers
    for k, v in reference.learner.params.items():
        assert torch.allclose(v, ours.learner.params[k], atol=1e-5), k


def test_tiny_run_through_the_config(tmp_path):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "scenario=highway", "heuristic=always_test", "num_seeds=2", "logger=none", "progress=false",
            "scenario.episode_steps=4", "scenario.test_episodes=2", "schedule.epochs=1", "scenario.render=true"])
    metrics = run_experiment(cfg, tmp_path)
    assert metrics["config"]["kind"] == "highway" and metrics["config"]["driver"] == "impatient"
    assert metrics["test/failure_pct"] == 0.0 and metrics["test/queries_per_200_steps"] == 200.0
    for key in ("test/crashes_per_100_episodes", "test/lane_changes_per_100_steps", "test/restricted_per_100_steps",
                "test/total_reward", "train/queries_per_200_steps"):
        assert len(metrics[f"{key}_per_seed"]) == 2 and f"{key}_std" in metrics, key
    assert sum(metrics["test/outcomes"][k] for k in ("crashed", "timed_out")) == 4
    assert (tmp_path / "test_episode.gif").stat().st_size > 1000


def test_preset_composes():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+experiment=highway"], return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    assert params.scenario == "highway" and set(str(params.oracle).split(",")) == {"teacher", "expert"}
    assert str(params.heuristic).split(",") == ["none", "random", "always", "always_test", "entropy", "util", "rl"]
    assert cfg.hydra.launcher._target_.endswith("BatchedLauncher")


def test_highway_learned_preset_composes_its_columns():
    """+experiment=highway_learned: each column's oracle, gate and schedule (the two
    that ask at every test step train one epoch), the weighted loss, highway-fast's physics."""
    expected = {"none": ("teacher", "none", False, 60), "always": ("teacher", "always", False, 60),
                "always_test": ("teacher", "always", True, 1), "util": ("teacher", "util", False, 60),
                "rl": ("teacher", "rl", False, 60), "unassisted": ("expert", "always", True, 1)}
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        sweep = compose(config_name="config", overrides=["+experiment=highway_learned"], return_hydra_config=True)
        assert str(sweep.hydra.sweeper.params["+highway_learned"]).split(",") == list(expected)
        for column, (oracle, heuristic, at_test, epochs) in expected.items():
            cfg = compose(config_name="config", overrides=[f"+highway_learned={column}", "+experiment=highway_learned"])
            assert (cfg.oracle.name, cfg.heuristic.name, cfg.heuristic.at_test, cfg.schedule.epochs) == \
                (oracle, heuristic, at_test, epochs), column
            assert cfg.scenario.kind == "highway" and cfg.scenario.simulation_frequency == 5
            assert dict(cfg.learner.action_weights) == {"restrict": 10} and cfg.num_seeds * cfg.scenario.test_episodes >= 150
        util = compose(config_name="config", overrides=["+highway_learned=util", "+experiment=highway_learned"])
    assert util.heuristic.weighted and util.heuristic.beta == 0.7  # it weighs its doubt by the action weights
    assert util.heuristic.budget == 9  # ... and asks at most 9 times an episode


@pytest.mark.parametrize("field,value,says", [
    ("vehicles", 100000, r"scenario.vehicles=100000 is outside \[1, 100\]"),
    ("vehicles", 0, r"scenario.vehicles=0 must be >= 1"),
    ("lanes", 1000, r"scenario.lanes=1000 is outside \[1, 10\]"),
    ("simulation_frequency", 10**6, r"scenario.simulation_frequency=1000000 is outside \[1, 30\]"),
    ("density", 1e9, r"scenario.density=1000000000.0 is outside \[0.0221, 4.08\] for 8 vehicles on 3 lanes"),
    ("density", 1e-4, r"scenario.density=0.0001 is outside \[0.0221, 4.08\]"),
    ("density", math.nan, r"scenario.density=nan is outside"),
    ("min_gap", -5, r"scenario.min_gap=-5 is outside \[0, 200\] m"),
    ("min_gap", math.inf, r"scenario.min_gap=inf is outside \[0, 200\] m"),
    ("min_ttc", math.inf, r"scenario.min_ttc=inf must be > 0 s and finite"),
])
def test_nonsense_traffic_is_refused_in_one_line(field, value, says):
    with pytest.raises(ScenarioError, match=says) as refused:
        DOMAIN.parse({field: value}, name="highway", where="here")
    assert "\n" not in str(refused.value)


def test_the_density_range_is_where_highway_env_starts_its_vehicles_apart_and_on_the_road():
    """At the top of the range no two vehicles start overlapping in a lane, above it they can;
    at the bottom the last vehicle starts on the road."""
    from highway_env.envs.highway_env import HighwayEnvFast  # noqa: F401 (registers highway-fast-v0)
    from tsc.envs.highway import ROAD_LENGTH, VEHICLE_LENGTH, density_range, road_config
    import gymnasium as gym

    def closest_and_farthest(lanes, vehicles, density):
        closest, farthest = math.inf, 0.0
        env = gym.make("highway-fast-v0", config=road_config(lanes, vehicles, density, 30))
        for seed in range(12):
            env.reset(seed=seed)
            road = env.unwrapped.road.vehicles
            farthest = max(farthest, max(v.position[0] for v in road))
            closest = min([closest] + [abs(a.position[0] - b.position[0]) for i, a in enumerate(road)
                                       for b in road[i + 1:] if a.lane_index == b.lane_index])
        return closest, farthest

    for lanes in (2, 4):
        low, high = density_range(lanes, 20)
        assert closest_and_farthest(lanes, 20, high)[0] >= VEHICLE_LENGTH
        assert closest_and_farthest(lanes, 20, 1.3 * high)[0] < VEHICLE_LENGTH
        assert closest_and_farthest(lanes, 20, low)[1] <= ROAD_LENGTH < closest_and_farthest(lanes, 20, 0.75 * low)[1]
    HighwayTrainer(HighwayScenario(), [RunSpec(seed=0)], Schedule(epochs=1))  # the defaults are in the range


def test_a_huge_traffic_is_refused_before_any_work(tmp_path):
    """It used to hang building the road: now one line and exit code 2, at once."""
    import subprocess
    import sys
    import time

    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "scenario=highway", "scenario.vehicles=100000",
                           f"hydra.run.dir={tmp_path}/run"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and time.perf_counter() - start < 100
    said = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    assert len(said) == 1 and "scenario.vehicles=100000 is outside [1, 100]" in said[0], said
    assert not (tmp_path / "run" / "metrics.json").exists()
