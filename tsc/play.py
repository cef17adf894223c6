"""``python -m tsc.play <run folder of a Lunar run>``: fly the lander with the learned
control (``tsc-play``).

A pygame window (gymnasium's own ``render_mode="human"``): the person is the pilot —
the arrow keys (or W/A/D) fire the main (up) and the side engines, nothing pressed is
noop — and the run's learned control restricts fuel under the restriction protocol:
a firing goes through only if the control injects. The screen shows the pilot's
action, the control's choice, and "FUEL WITHHELD" when the control refused a firing
the pilot asked for. ``--pilot heuristic|laggy|noisy`` watches a simulated pilot with
the same control; ``--control none`` lets the pilot fly alone, for comparison.
Escape or closing the window ends the session. Every episode's reward, outcome and
steps are printed and saved, with the rollout, in ``<run>/play/<time>.json``.

``--keys FILE`` replays scripted key presses (a line per step: the keys held, e.g.
``up left``; blank: none), so a session runs headless (``SDL_VIDEODRIVER=dummy``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from tsc import __version__
from tsc.boundary import Parser, run
from tsc.checkpoint import check_fits
from tsc.core import ConfigError
from tsc.files import excerpt, make_folder, not_a_file, read_text, write_atomic

KEYS = {"up": 2, "w": 2, "left": 1, "a": 1, "right": 3, "d": 3}  # LunarLander-v3: 1 left engine, 2 main, 3 right


class Keyboard:
    """The person's pilot: the engine of the keys held (main first), else noop."""

    def __init__(self, script: Path | None = None):
        import pygame

        self.pygame = pygame
        self.held: set[str] = set()
        self.quit = False
        self.script = read_keys(script) if script else None

    def reset(self) -> None:
        self.held = set()

    def _post_script(self, step: int) -> None:
        """Scripted keys go through pygame's event queue, as a person's would."""
        pg = self.pygame
        wanted = set(self.script[step]) if step < len(self.script) else set()
        for name in self.held - wanted:
            pg.event.post(pg.event.Event(pg.KEYUP, key=pg.key.key_code(name)))
        for name in wanted - self.held:
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.key.key_code(name)))

    def __call__(self, env, obs: np.ndarray, step: int) -> int:
        pg = self.pygame
        if self.script is not None:
            self._post_script(step)
        for event in pg.event.get():
            if event.type == pg.QUIT or (event.type == pg.KEYDOWN and event.key == pg.K_ESCAPE):
                self.quit = True
            elif event.type in (pg.KEYDOWN, pg.KEYUP):
                name = pg.key.name(event.key)
                if name in KEYS:
                    (self.held.add if event.type == pg.KEYDOWN else self.held.discard)(name)
        actions = {KEYS[k] for k in self.held}
        return 2 if 2 in actions else min(actions, default=0)


def read_keys(path: Path) -> list[list[str]]:
    """A script of key presses, a line per step, each key one that tsc.play reads."""
    problem = not_a_file(path)
    if problem:
        raise ConfigError(f"--keys {path}: {problem}; name a file of key presses, a line per step")
    try:
        lines = read_text(path).splitlines()
    except UnicodeDecodeError:
        raise ConfigError(f"--keys {path}: not a text file (a line per step: the keys held, e.g. 'up left')") from None
    for n, line in enumerate(lines, 1):
        unknown = [key for key in line.split() if key not in KEYS]
        if unknown:
            raise ConfigError(f"--keys {path}, line {n}: {excerpt(unknown[0])} is not a key tsc.play reads; use "
                              f"{', '.join(KEYS)} (or none: a blank line)")
    return [line.split() for line in lines]


class Simulated:
    """A simulated pilot: gymnasium's heuristic lander controller, laggy or noisy."""

    def __init__(self, kind: str, p: float | None, seed: int):
        from tsc.envs.lunar import Operator
        from tsc.rng import CounterRNG, derive_keys, stream_id

        self.operator = Operator(kind, p, 1)
        self.rng = CounterRNG(derive_keys(seed, stream_id("play/pilot"), torch.arange(1)))
        self.quit = False

    def reset(self) -> None:
        self.operator.reset()

    def __call__(self, env, obs: np.ndarray, step: int) -> int:
        from gymnasium.envs.box2d.lunar_lander import heuristic

        return int(self.operator(torch.tensor([heuristic(env.unwrapped, obs)]), self.rng)[0])


def control_of(data: dict, index: int):
    """The learner of the checkpoint's seed ``index``, the discretisation it saw and
    the scenario, from the checkpoint's config checked against its schemas (a stored
    learner name imports no module of its own)."""
    from omegaconf import OmegaConf

    from tsc.domains import domain_for
    from tsc.envs.lunar import DiscretizeTransform, LunarSharedEnv, checked_edges
    from tsc.evaluate import stored_config
    from tsc.learners import LearnerLayout, learner_for

    cfg = stored_config(data)
    scenario = domain_for("lunar").parse(OmegaConf.to_container(cfg.scenario), name=data["scenario_name"],
                                         where=f"the checkpoint's scenario '{data['scenario_name']}'")
    discretize = DiscretizeTransform(checked_edges(scenario.edges))
    plugin = learner_for(cfg.learner.name, trusted=())
    seed = cfg.seed + index
    layout = LearnerLayout(seeds=[seed], num_actions=2, num_states=[discretize.num_states], offsets=[0],
                           observation_size=LunarSharedEnv.feature_size,
                           action_names=list(LunarSharedEnv.control_actions))
    learner = plugin.make(OmegaConf.to_object(cfg.learner), layout)
    mine = {name: value[index:index + 1] for name, value in data["learner"].items()}
    check_fits(mine, learner.run_state(slice(0, 1)), "learner")
    learner.load_run_state(mine)
    return learner, discretize, scenario, seed


def fly(run: Path, pilot_kind: str, control: str, episodes: int, seed_index: int, keys: Path | None,
        max_steps: int | None) -> dict:
    import gymnasium as gym
    import pygame

    from tsc import checkpoint
    from tsc.envs.lunar import INJECT, NOOP, LunarSharedEnv, annotate
    from tsc.rng import derive_keys, stream_id

    data = checkpoint.load(run)
    kind = data["config"]["scenario"].get("kind")
    if kind != "lunar":
        raise checkpoint.CheckpointError(f"{run} is a {excerpt(kind)} run: tsc.play flies Lunar Lander runs")
    if not 0 <= seed_index < data["config"]["num_seeds"]:
        raise checkpoint.CheckpointError(f"--seed-index {seed_index}: the run has {data['config']['num_seeds']} seeds")
    pilot = Keyboard(keys) if pilot_kind == "keyboard" else None  # a bad script fails before the window opens
    learner, discretize, scenario, seed = control_of(data, seed_index)
    folder = make_folder(Path(run) / "play")  # and a folder that cannot take the session
    steps_limit = max_steps or scenario.episode_steps
    pilot = pilot or Simulated(pilot_kind, scenario.operator_p, seed)
    env = gym.make("LunarLander-v3", render_mode="human")
    played = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=int(derive_keys(seed, stream_id("play/episode"), episode)) & 0x7FFFFFFF)
        pilot.reset()
        learner.begin(1, train=False)
        learner.rng.reseed(derive_keys(seed, stream_id(f"play/{episode}/learner"), torch.arange(1)))
        last, failed, rollout = 0, False, {k: [] for k in ("pilot", "control", "executed", "reward", "failure")}
        outcome = "timed out"
        for step in range(steps_limit):
            wanted = pilot(env, obs, step)
            if pilot.quit:
                outcome = "stopped"
                break
            choice = INJECT
            if control == "learned":
                seen = torch.as_tensor(obs, dtype=torch.float32)
                seen = discretize.state_of(seen).view(1) if learner.observation_key == "control_state" else LunarSharedEnv.features(seen[None])
                with torch.no_grad():
                    _, _, action = learner(seen, torch.tensor([last]), torch.tensor([failed]),
                                           torch.ones(1, 2, dtype=torch.bool), torch.tensor([step == 0]))
                choice = int(action[0])
            executed = wanted if choice == INJECT else NOOP
            failed = (choice == INJECT) != (wanted != NOOP)
            obs, reward, terminated, truncated, _ = env.step(executed)
            screen = env.unwrapped.screen
            frame = annotate(pygame.surfarray.array3d(screen).transpose(1, 0, 2), wanted, choice, None, failed)
            pygame.surfarray.blit_array(screen, np.ascontiguousarray(frame.transpose(1, 0, 2)))
            pygame.display.flip()
            for key, value in zip(rollout, (wanted, choice, executed, float(reward), failed)):
                rollout[key].append(value)
            last = choice
            if terminated or truncated:
                outcome = "landed" if terminated and not env.unwrapped.lander.awake else "crashed"
                break
        result = {"episode": episode, "reward": sum(rollout["reward"]), "outcome": outcome,
                  "steps": len(rollout["reward"]), "failures": sum(rollout["failure"]),
                  "fuel_withheld": sum(p != NOOP and c != INJECT for p, c in zip(rollout["pilot"], rollout["control"])),
                  "rollout": rollout}
        played.append(result)
        print(f"[tsc] play episode {episode + 1}: reward {result['reward']:.1f}, {outcome} after {result['steps']} "
              f"steps, fuel withheld {result['fuel_withheld']} times, {result['failures']} failed steps", flush=True)
        if pilot.quit:
            break
    env.close()
    out = {"run": str(run), "pilot": pilot_kind, "control": control, "seed": seed, "episodes": played}
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
    path = folder / f"{stamp}.json"
    for n in range(1, 1000):  # two sessions in one second keep their own files
        if not os.path.lexists(path):
            break
        path = folder / f"{stamp}_{n}.json"
    write_atomic(path, json.dumps(out, indent=1))
    print(f"[tsc] saved {path}")
    return out


def at_least_one(text: str) -> int:
    """A count of episodes or steps (argparse type): zero or fewer would fly nothing and still save a session."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got '{text}'")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="tsc-play", description="Fly Lunar Lander with a Lunar run's learned control: you are the "
                    "pilot (the arrow keys, or W/A/D), the control decides when fuel flows; every episode is saved in "
                    "<run>/play/ (also: python -m tsc.play).")
    parser.add_argument("--version", action="version", version=f"tsc {__version__}")
    parser.add_argument("run", type=Path, help="the run folder of a Lunar Lander run (holds checkpoint.pt)")
    parser.add_argument("--pilot", choices=["keyboard", "heuristic", "laggy", "noisy"], default="keyboard")
    parser.add_argument("--control", choices=["learned", "none"], default="learned",
                        help="none: every firing goes through (the pilot alone)")
    parser.add_argument("--episodes", type=at_least_one, default=1)
    parser.add_argument("--seed-index", type=int, default=0, help="which of the run's seeds' control to fly with")
    parser.add_argument("--keys", type=Path, default=None, help="scripted keys, a line per step (headless sessions)")
    parser.add_argument("--max-steps", type=at_least_one, default=None, help="steps per episode (default: the scenario's)")
    args = parser.parse_args(argv)
    if args.keys is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

    def play() -> None:
        fly(args.run, args.pilot, args.control, args.episodes, args.seed_index, args.keys, args.max_steps)

    return run("tsc.play:", play)


if __name__ == "__main__":
    sys.exit(main())
