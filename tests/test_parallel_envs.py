"""The gymnasium domains' copies stepped in worker processes (``env_workers``): the same
numbers as in one process, in every loop; finished copies left alone with the same
numbers; a worker's failure raised here, and no worker left behind, even when the
main process is killed."""

import importlib.util
import multiprocessing
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT
from tsc.configstore import register_configs
from tsc.envs.copies import CopyWorkerError, CopyWorkers
from tsc.experiment import run_experiment
from tsc.trainer import Trainer

register_configs()
HIGHWAY = importlib.util.find_spec("highway_env") is not None
needs_highway = pytest.mark.skipif(not HIGHWAY, reason="highway-env is not installed (pip install -e '.[highway]')")
SCENARIOS = {
    # careless drivers crash at different steps: some copies finish while others run
    "highway": ["scenario=highway", "scenario.episode_steps=8", "scenario.test_episodes=2",
                "scenario.driver=careless", "scenario.driver_p=0.5"],
    "lunar": ["scenario=lunar", "scenario.episode_steps=100", "scenario.test_episodes=3"],
}


def _metrics(tmp_path, name: str, overrides: list[str]) -> dict:
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "schedule.epochs=2", "num_seeds=2", "progress=false", "checkpoint=false", *overrides])
    metrics = run_experiment(cfg, tmp_path / name)
    return {k: v for k, v in metrics.items() if not k.startswith("time/") and k != "job"}


def _workers_alive() -> list:
    return [p for p in multiprocessing.active_children() if p.name.startswith("tsc-copies")]


@pytest.mark.parametrize("scenario", [pytest.param("highway", marks=needs_highway), "lunar"])
@pytest.mark.parametrize("loop", ["auto", "general"])
def test_two_workers_give_the_numbers_of_one(tmp_path, scenario, loop):
    overrides = [*SCENARIOS[scenario], "heuristic=util", f"loop={loop}"]
    one = _metrics(tmp_path, "one", overrides)
    two = _metrics(tmp_path, "two", [*overrides, "env_workers=2"])
    assert two == one
    steps = one["test/outcomes"]["steps"] if scenario == "highway" else None
    assert steps is None or steps < 2 * 2 * 8, "some test episodes should end early"
    assert not _workers_alive()


def test_env_workers_do_not_make_another_job(tmp_path):
    overrides = [*SCENARIOS["lunar"], "scenario.episode_steps=20", "schedule.epochs=1"]
    first = _metrics(tmp_path, "run", overrides)
    assert _metrics(tmp_path, "run", [*overrides, "env_workers=2"]) == first  # the folder's job: skipped


@pytest.mark.parametrize("scenario", [pytest.param("highway", marks=needs_highway), "lunar"])
def test_leaving_finished_copies_be_changes_no_number(tmp_path, scenario, monkeypatch):
    """Stepping only the running copies gives what stepping every copy (the finished ones
    autoreset, their steps ignored) gives."""
    overrides = [*SCENARIOS[scenario], "heuristic=entropy", "num_seeds=3"]
    skipping = _metrics(tmp_path, "skipping", overrides)
    monkeypatch.setattr(Trainer, "reads_finished_copies", lambda self, on_step: True)
    assert _metrics(tmp_path, "stepping", overrides) == skipping


@needs_highway
def test_kinematics_are_highway_envs_own():
    from highway_env.envs.common.observation import KinematicObservation

    from tsc.envs.highway import road_config
    from tsc.envs.kinematics import Kinematics

    env = gym.make("highway-fast-v0", config=road_config(3, 8, 1.5, 30)).unwrapped
    env.reset(seed=3)
    ours, theirs = Kinematics(env, **env.config["observation"]), KinematicObservation(env, **env.config["observation"])
    for step in range(12):
        assert np.array_equal(ours.observe(), theirs.observe()) and ours.observe().dtype == np.float32
        env.step([0, 2, 3, 4][step % 4])
    with pytest.raises(ValueError, match="covers unnormalised"):
        Kinematics(env, **{**env.config["observation"], "normalize": True})


def test_a_failing_worker_is_raised_here_and_every_worker_ends():
    workers = CopyWorkers([partial(gym.make, "CartPole-v1")] * 3, workers=2)
    processes = list(workers.processes)
    workers.reset([0, 1, 2])
    out = workers.step(np.array([0, 1, 1]), active=np.array([True, False, True]))
    assert out["observation"].shape == (3, 4) and out["reward"].tolist() == [1.0, 0.0, 1.0]
    with pytest.raises(CopyWorkerError, match=r"copy worker 1 \(copies 2\.\.2\) failed in step: (.|\n)*AssertionError"):
        workers.step(np.array([0, 1, 7]))  # CartPole has actions 0 and 1
    assert not any(p.is_alive() for p in processes)
    with pytest.raises(CopyWorkerError, match="failed starting: (.|\n)*NoSuchEnv"):
        CopyWorkers([partial(gym.make, "NoSuchEnv-v0")] * 2, workers=2)
    assert not _workers_alive()


def test_copies_in_workers_step_and_reset_only_the_ones_asked():
    from tsc.envs.lunar import LunarSharedEnv

    envs = [LunarSharedEnv(3, workers=w) for w in (1, 2)]
    try:
        outs = []
        for env in envs:
            env.set_episode_seeds([5, 6, 7])
            seen = env.start()
            steps = torch.ones(3, dtype=torch.long)
            first = env.advance(torch.ones(3, dtype=torch.long), seen, steps, torch.tensor([True, False, True]))
            again = env.start(torch.tensor([False, False, True]))  # copy 2 starts another episode
            outs.append((seen, first, again))
        (seen, first, again), (seen2, first2, again2) = outs
        for key in first:
            assert torch.equal(first[key], first2[key]), key
        assert torch.equal(again["observation"], again2["observation"])
        assert torch.equal(first["observation"][1], seen["observation"][1])  # not stepped: as it was
        assert not torch.equal(first["observation"][0], seen["observation"][0])
        assert torch.equal(again["observation"][:2], first["observation"][:2])  # not reset: as they were
        assert not torch.equal(again["observation"][2], first["observation"][2])
    finally:
        for env in envs:
            env.close()
    assert not _workers_alive()


STEPPING = """
import torch
from tsc.envs.lunar import LunarSharedEnv
env = LunarSharedEnv(4, workers=2)
print(*[p.pid for p in env.copies.processes], flush=True)
td = env.reset()
while True:
    td["action"] = torch.ones(4, dtype=torch.long)
    td = env.step(td)["next"]
"""


def _running(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"


def test_killing_the_main_process_ends_its_workers_quietly():
    main = subprocess.Popen([sys.executable, "-c", STEPPING], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    workers = [int(pid) for pid in main.stdout.readline().split()]
    assert len(workers) == 2
    time.sleep(1)  # the copies step
    main.send_signal(signal.SIGTERM)  # the main process dies at once, as with SIGKILL: no clean-up
    _, said = main.communicate(timeout=60)  # the pipes close when the workers, which share them, have ended too
    assert "Traceback" not in said and "Error" not in said, said[-2000:]
    assert not any(_running(pid) for pid in workers)


def _first_observations() -> list:
    from tsc.envs.lunar import LunarSharedEnv

    env = LunarSharedEnv(2, workers=2)
    try:
        return env.reset()["observation"].tolist()
    finally:
        env.close()


def test_copy_workers_start_inside_a_joblib_worker():
    """The batched launcher runs jobs in loky workers, whose start method the copies' workers take on."""
    from joblib import Parallel, delayed

    from tsc.envs.lunar import LunarSharedEnv

    alone = LunarSharedEnv(2)
    assert Parallel(n_jobs=2, backend="loky")([delayed(_first_observations)()]) == [alone.reset()["observation"].tolist()]
