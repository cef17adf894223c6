"""``python -m tsc.evaluate <run folder> [overrides]``: re-test a run's trained control
(``tsc-evaluate``).

Loads ``<run folder>/checkpoint.pt``, composes the run's config again (with the same
Hydra overrides) plus the overrides given here, and tests the learned control:
with no overrides, the same seeds give the run's own test numbers back. Overrides
change the test — ``schedule.test_executions=1000``, ``heuristic.at_test=true``,
``heuristic.budget=3``, ``oracle.error_rate=0.2``, ``oracle=expert`` — and the results
go to ``evaluation.json`` beside the checkpoint (never over ``metrics.json``); a
``--name`` gives ``evaluation_<name>.json``. What was learned (the scenario, the
learner, the seeds) must stay as trained: a checkpoint whose scenario file changed
since is refused.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from tsc import checkpoint
from tsc.checkpoint import CheckpointError

# What the checkpoint's learned state depends on: an evaluation may not change these.
LEARNED = ("scenario", "learner", "seed", "num_seeds")
GROUPS = ("scenario", "oracle", "heuristic", "experiment")


def compose(data: dict[str, Any], overrides: list[str]):
    """The run's config again, with ``overrides`` on top (a TrainConfig)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException

    from tsc.config import TrainConfig, config_dir
    from tsc.configstore import named_learners, register_configs, register_learner
    from tsc.experiment import to_config
    from tsc.learners import learner_for

    if data.get("overrides") is None:  # made without Hydra: the saved config, with field overrides only
        if any(o.split("=", 1)[0].lstrip("+~") in GROUPS for o in overrides):
            raise CheckpointError("this run was made without Hydra: only field overrides (a.b=value) apply, not "
                                  "config groups (oracle=expert); set oracle.name=expert instead")
        base = OmegaConf.merge(OmegaConf.structured(TrainConfig), data["config"])
        return to_config(OmegaConf.merge(base, OmegaConf.from_dotlist(overrides)))
    register_configs()
    for name in named_learners(data["overrides"]):  # a module the run folder names is imported only if you name it
        if name not in named_learners(overrides):
            raise CheckpointError(f"this run's learner '{name}' is a module outside tsc; tsc.evaluate imports it only "
                                  f"when you name it: add learner={name} to the command")
    for name in named_learners(overrides):
        register_learner(learner_for(name))
    dirs = [f"hydra.searchpath=[{','.join('file://' + d for d in data['config_dirs'])}]"] if data["config_dirs"] else []
    try:
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            cfg = hydra_compose(config_name="config", overrides=[*data["overrides"], *dirs, *overrides])
    except HydraException as err:
        raise CheckpointError(f"cannot compose the run's config with {overrides}: {err}") from None
    return to_config(cfg)


def check_learned_unchanged(data: dict[str, Any], cfg) -> None:
    now = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    for key in LEARNED:
        mine, theirs = now[key], data["config"][key]
        if key == "learner":  # the engine may change: they compute the same
            mine, theirs = ({k: v for k, v in d.items() if k != "engine"} for d in (mine, theirs))
        if mine != theirs:
            if key == "scenario":
                raise CheckpointError(f"the scenario '{data['scenario_name']}' is not what this checkpoint was trained "
                                      "on: its file changed since (or an override changes it); restore the file, or "
                                      "re-train")
            raise CheckpointError(f"'{key}' differs from the trained run's ({data['config'][key]} -> {now[key]}): "
                                  f"an evaluation changes the test, not what was learned ({', '.join(LEARNED)})")


def evaluate(run_folder: str | Path, overrides: list[str] = (), name: str | None = None) -> dict[str, Any]:
    """Re-test the run's checkpoint; write and return ``evaluation.json``'s content."""
    from tsc.experiment import ConfigError, domain_of, raw_scenario, run_specs, summarise, validate
    from tsc.files import write_json_atomic

    if name is not None and not name.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"--name '{name}' must be letters, digits, '-' or '_'")
    folder = Path(run_folder)
    data = checkpoint.load(folder)
    cfg = compose(data, list(overrides))
    validate(cfg)
    check_learned_unchanged(data, cfg)
    domain = domain_of(cfg)
    scenario = domain.parse(raw_scenario(cfg), name=data["scenario_name"], where=f"scenario '{data['scenario_name']}'")
    runs = run_specs(cfg)
    trainer = domain.make_trainer([scenario] * len(runs), runs, cfg, loop=cfg.loop)
    checkpoint.restore(trainer, data)
    start = time.perf_counter()
    results = trainer.test()
    metrics = {k: v for k, v in {**summarise(results, cfg), **domain.metrics(results, scenario)}.items()
               if k.startswith("test/")}
    out = {**metrics, "time/test_seconds": time.perf_counter() - start, "checkpoint": str(folder / checkpoint.NAME),
           "overrides": list(overrides),
           "config": OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)}
    write_json_atomic(folder / (f"evaluation_{name}.json" if name else "evaluation.json"), out)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tsc.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run folder (holds checkpoint.pt)")
    parser.add_argument("overrides", nargs="*", help="config overrides for the test, e.g. schedule.test_executions=1000")
    parser.add_argument("--name", default=None, help="write evaluation_<name>.json instead of evaluation.json")
    args = parser.parse_args(argv)
    from tsc.experiment import ConfigError
    from tsc.scenarios import ScenarioError

    try:
        out = evaluate(args.run, args.overrides, args.name)
    except (CheckpointError, ConfigError, ScenarioError) as err:
        print(f"tsc.evaluate: {err}", file=sys.stderr)
        return 2
    print(f"[tsc] {args.run}: test failure {out['test/failure_pct']:.2f} ± {out['test/failure_pct_std']:.2f} % per "
          f"seed {[round(f, 2) for f in out['test/failure_pct_per_seed']]}, "
          f"{out['test/queries_per_execution']:.1f} queries/execution"
          + (f", reward {out['test/total_reward']:.1f}" if "test/total_reward" in out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
