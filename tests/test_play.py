"""Flying the lander with a learned control, headless: SDL's dummy video driver and
scripted keys."""

import json
import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT, TINY_OVERRIDES
from tsc.configstore import register_configs
from tsc.experiment import run_experiment

register_configs()
HEADLESS = {**os.environ, "SDL_VIDEODRIVER": "dummy"}


def _lunar_run(folder, *extra):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scenario=lunar", "heuristic=util", "num_seeds=2",
                                                       "scenario.episode_steps=30", "scenario.test_episodes=1",
                                                       "schedule.epochs=2", *extra])
    return run_experiment(cfg, folder)


def _play(*args):
    return subprocess.run([sys.executable, "-m", "tsc.play", *map(str, args)], cwd=ROOT, env=HEADLESS,
                          capture_output=True, text=True, timeout=300)


def test_a_scripted_pilot_flies_a_full_episode_with_the_learned_control(tmp_path):
    _lunar_run(tmp_path / "run")
    script = ["up", "up", "up left", "", "right", "", "up"] * 5
    (tmp_path / "keys.txt").write_text("\n".join(script) + "\n")
    proc = _play(tmp_path / "run", "--keys", tmp_path / "keys.txt", "--max-steps", 25, "--seed-index", 1)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (saved,) = (tmp_path / "run" / "play").glob("*.json")
    episode = json.loads(saved.read_text())["episodes"][0]
    assert episode["outcome"] in ("landed", "crashed", "timed out") and episode["steps"] == len(episode["rollout"]["pilot"])
    assert "[tsc] play episode 1: reward" in proc.stdout
    steps = episode["steps"]
    # the pilot is the keys held: main first, then the side engines
    assert episode["rollout"]["pilot"] == [{"up": 2, "up left": 2, "": 0, "right": 3}[k] for k in script[:steps]]
    withheld = [p != 0 and c == 0 for p, c in zip(episode["rollout"]["pilot"], episode["rollout"]["control"])]
    assert episode["fuel_withheld"] == sum(withheld)
    assert all(e == (p if c == 1 else 0) for p, c, e in zip(*(episode["rollout"][k] for k in ("pilot", "control", "executed"))))


def test_a_simulated_pilot_alone_and_bad_runs(tmp_path):
    _lunar_run(tmp_path / "run")
    proc = _play(tmp_path / "run", "--pilot", "noisy", "--control", "none", "--max-steps", 20, "--episodes", 2)
    assert proc.returncode == 0, proc.stderr[-2000:]
    episodes = json.loads(next((tmp_path / "run" / "play").glob("*.json")).read_text())["episodes"]
    assert len(episodes) == 2 and all(set(e["rollout"]["control"]) == {1} for e in episodes)  # the pilot alone
    assert all(e["fuel_withheld"] == 0 for e in episodes)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["scenario=cases", "num_seeds=1", *TINY_OVERRIDES])
    run_experiment(cfg, tmp_path / "automata")
    proc = _play(tmp_path / "automata", "--pilot", "heuristic")
    assert proc.returncode == 2 and "tsc.play flies Lunar Lander runs" in proc.stderr
    proc = _play(tmp_path / "nowhere")
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_the_test_episode_gif_shows_what_pilot_and_control_did(tmp_path):
    _lunar_run(tmp_path / "run", "scenario.render=true", "num_seeds=1")
    frames = imageio.mimread(tmp_path / "run" / "test_episode.gif")
    assert len(frames) > 3
    top = np.asarray(frames[3])[:20, :, :3]
    assert (top.min(-1) > 200).any()  # the caption's white text over the black band (the sky has none)
