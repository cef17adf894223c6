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
since is refused, and so is one beside another run's ``metrics.json``.

A checkpoint is data, never code: one whose scenario ``kind`` is not a built-in domain
is evaluated only when you name that module (``--domain my_package.my_domain``, or
``--config-dir`` with your scenario file naming it); tsc never imports it otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from omegaconf import OmegaConf, open_dict, read_write

from tsc import __version__, checkpoint
from tsc.checkpoint import CheckpointError

# What the checkpoint's learned state depends on: an evaluation may not change these.
LEARNED = ("scenario", "learner", "seed", "num_seeds")
GROUPS = ("scenario", "oracle", "heuristic", "experiment")


def trusted_kinds(domains: list[str], config_dirs: list[str]) -> set[str]:
    """The domain modules the user named: with ``--domain``, or as the kind of a
    scenario file in their own ``--config-dir``."""
    from tsc.configstore import register_config_dir

    return set(domains).union(*(register_config_dir(folder) for folder in config_dirs))


def check_belongs(folder: Path, data: dict[str, Any]) -> None:
    """The checkpoint is the run of the folder's ``metrics.json``, when there is one
    (a checkpoint copied beside another run's metrics would be evaluated as that run)."""
    from tsc.experiment import completed_metrics, job_of

    metrics = completed_metrics(folder)
    if metrics is None:
        return
    recorded = metrics.get("config", {})
    if "job" in metrics:
        same = metrics["job"] == job_of(data["config"])
    else:  # a run made before metrics.json recorded its job
        same = [recorded.get(k) for k in ("scenario", "seed", "num_seeds")] == [
            data["scenario_name"], data["config"].get("seed"), data["config"].get("num_seeds")]
    if not same:
        raise CheckpointError(f"{folder / checkpoint.NAME} is not the checkpoint of the run in {folder / 'metrics.json'}: "
                              f"it was trained with another config (scenario '{data['scenario_name']}' beside metrics "
                              f"of '{recorded.get('scenario')}'); evaluate the folder it came from")


def compose(data: dict[str, Any], overrides: list[str], config_dirs: list[str] = (), trusted: set[str] = frozenset()):
    """The run's config again, with ``overrides`` on top (a TrainConfig); the config
    folders given replace the run's. A kind that is not built-in must be ``trusted``."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException

    from tsc.config import TrainConfig, config_dir
    from tsc.configstore import PLUGINS, named_modules, register_configs, register_plugin
    from tsc.domains import domain_for
    from tsc.experiment import to_config

    if data.get("overrides") is None:  # made without Hydra: the saved config, with field overrides only
        if any(o.split("=", 1)[0].lstrip("+~") in GROUPS for o in overrides):
            raise CheckpointError("this run was made without Hydra: only field overrides (a.b=value) apply, not "
                                  "config groups (oracle=expert); set oracle.name=expert instead")
        base = OmegaConf.merge(OmegaConf.structured(TrainConfig), data["config"])
        return to_config(OmegaConf.merge(base, OmegaConf.from_dotlist(overrides)))
    register_configs()
    for group, find in PLUGINS.items():
        for name in named_modules(data["overrides"], group):  # a module the run folder names is imported only if you name it
            if name not in named_modules(overrides, group):
                raise CheckpointError(f"this run's {group} '{name}' is a module outside tsc; tsc.evaluate imports it "
                                      f"only when you name it: add {group}={name} to the command")
        for name in named_modules(overrides, group):
            register_plugin(group, find(name))
    folders = [str(Path(d).resolve()) for d in config_dirs] or data["config_dirs"]
    dirs = [f"hydra.searchpath=[{','.join('file://' + d for d in folders)}]"] if folders else []
    try:
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            cfg = hydra_compose(config_name="config", overrides=[*data["overrides"], *dirs, *overrides],
                                return_hydra_config=True)
    except HydraException as err:
        raise CheckpointError(f"cannot compose the run's config with {overrides}: {err}") from None
    scenario_file = cfg.hydra.runtime.choices.get("scenario")  # a file without a name is named by it, as in training
    with read_write(cfg), open_dict(cfg):
        del cfg["hydra"]
    domain_for(OmegaConf.select(cfg, "scenario.kind"), trusted)  # the stored overrides may name another kind
    return to_config(cfg, scenario_file)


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


def evaluate(run_folder: str | Path, overrides: list[str] = (), name: str | None = None, domains: list[str] = (),
             config_dirs: list[str] = ()) -> dict[str, Any]:
    """Re-test the run's checkpoint; write and return ``evaluation.json``'s content.
    ``domains``, ``config_dirs``: what the user trusts, as ``--domain``, ``--config-dir``."""
    from tsc.configstore import PLUGINS, named_modules
    from tsc.domains import domain_for
    from tsc.config import DEFAULTS
    from tsc.experiment import ConfigError, domain_of, raw_scenario, run_specs, summarise, validate
    from tsc.files import write_json_atomic

    if name is not None and not name.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"--name '{name}' must be letters, digits, '-' or '_'")
    folder = Path(run_folder)
    data = checkpoint.load(folder)
    check_belongs(folder, data)
    trusted = trusted_kinds(list(domains), list(config_dirs))
    domain_for((data["config"].get("scenario") or {}).get("kind"), trusted)  # before anything imports it
    for group, find in PLUGINS.items():  # a stored name imports a module only if you name it
        stored = data["config"].get(group)
        find((stored.get("name") if isinstance(stored, dict) else None) or DEFAULTS[group],
             named_modules(list(overrides), group))
    cfg = compose(data, list(overrides), list(config_dirs), trusted)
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
    parser = argparse.ArgumentParser(
        prog="tsc-evaluate", description="Re-test a run's trained control: its checkpoint.pt, its config composed again "
        "with the overrides given; the results go to evaluation.json beside it (also: python -m tsc.evaluate).")
    parser.add_argument("--version", action="version", version=f"tsc {__version__}")
    parser.add_argument("run", type=Path, help="a run folder (holds checkpoint.pt)")
    parser.add_argument("overrides", nargs="*", help="config overrides for the test, e.g. schedule.test_executions=1000")
    parser.add_argument("--name", default=None, help="write evaluation_<name>.json instead of evaluation.json")
    parser.add_argument("--domain", action="append", default=[], metavar="MODULE",
                        help="a domain module the checkpoint's scenario names, which you trust to import")
    parser.add_argument("--config-dir", "-cd", action="append", default=[], dest="config_dirs",
                        help="your config folder (its scenario files), instead of the run's")
    args = parser.parse_args(argv)
    from tsc.experiment import ConfigError
    from tsc.scenarios import ScenarioError

    try:
        out = evaluate(args.run, args.overrides, args.name, args.domain, args.config_dirs)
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
