"""``python -m tsc.evaluate <run folder> [overrides]``: re-test a run's trained control
(``tsc-evaluate``).

Loads ``<run folder>/checkpoint.pt`` and composes the run's config again from the
values the checkpoint stores, with the overrides given here on top, and tests the
learned control: with no overrides, the same seeds give the run's own test numbers
back. Overrides change the test — ``schedule.test_executions=1000``,
``heuristic.at_test=true``, ``heuristic.budget=3``, ``oracle.error_rate=0.2``,
``oracle=expert`` — and the results go to ``evaluation.json`` beside the checkpoint
(never over ``metrics.json``); a ``--name`` gives ``evaluation_<name>.json``. Options
and overrides may come in any order. What was learned (the scenario, the learner, the
seeds) must stay as trained, and a checkpoint beside another run's ``metrics.json`` is
refused.

A checkpoint is data, never code: its stored values are checked against tsc's
schemas and never interpolated (a ``${...}`` in them is refused), the overrides and
config folders it records are never used, and a scenario ``kind`` or a learner that
is not built in, and a learner, gate or oracle module, is evaluated only when you name
that module (``--domain my_package.my_domain``, or ``--config-dir`` with your
scenario file naming it; ``learner=my_package.my_learner``,
``heuristic=my_package.my_gate``); tsc never imports it otherwise.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from tsc import __version__, checkpoint
from tsc.boundary import Parser, run
from tsc.checkpoint import CheckpointError

# What the checkpoint's learned state depends on: an evaluation may not change these.
LEARNED = ("scenario", "learner", "seed", "num_seeds")
GROUPS = ("scenario", "oracle", "heuristic", "learner")  # config groups whose stored values are an option
STORED = "stored"  # that option's name, and the group of the run's other stored values


def check_belongs(folder: Path, data: dict[str, Any]) -> None:
    """The checkpoint is the run of the folder's ``metrics.json``, when there is one
    (a checkpoint copied beside another run's metrics would be evaluated as that run)."""
    from tsc.experiment import completed_metrics, job_of

    metrics = completed_metrics(folder)
    if metrics is None:
        return
    recorded = metrics.get("config") if isinstance(metrics.get("config"), dict) else {}
    if "job" in metrics:
        same = metrics["job"] == job_of(data["config"])
    else:  # a run made before metrics.json recorded its job
        same = [recorded.get(k) for k in ("scenario", "seed", "num_seeds")] == [
            data["scenario_name"], data["config"].get("seed"), data["config"].get("num_seeds")]
    if not same:
        raise CheckpointError(f"{folder / checkpoint.NAME} is not the checkpoint of the run in {folder / 'metrics.json'}: "
                              f"it was trained with another config (scenario '{data['scenario_name']}' beside metrics "
                              f"of '{recorded.get('scenario')}'); evaluate the folder it came from")


def stored_config(data: dict[str, Any], trusted: set[str] = frozenset(),
                  modules: dict[str, list[str]] | None = None) -> DictConfig:
    """The run's config as the checkpoint stores it, checked against the train schema,
    its scenario against its domain's, and its learner, gate and oracle against their
    plug-ins'. A kind that is not built in must be named by the user (``trusted``), and
    so must a learner, gate or oracle module (``modules``: by group)."""
    from tsc.config import DEFAULTS, TrainConfig
    from tsc.configstore import PLUGINS
    from tsc.domains import domain_for

    config = {k: v for k, v in data["config"].items() if k != "logger"}  # how the run logged: not the test's
    base = OmegaConf.structured(TrainConfig)
    base.scenario = OmegaConf.structured(domain_for(config["scenario"].get("kind"), trusted).schema)
    for group, find in PLUGINS.items():
        name = config[group].get("name") or DEFAULTS[group]
        if not isinstance(name, str):
            raise CheckpointError(f"the checkpoint's '{group}.name' is not a name; it is damaged or was edited")
        base[group] = OmegaConf.structured(find(name, (modules or {}).get(group, ())).schema)
    try:
        stored = OmegaConf.merge(base, config)
    except OmegaConfBaseException as err:
        why = str(err.msg).splitlines()[0]
        raise CheckpointError(f"the checkpoint's config does not follow tsc's schema: '{err.full_key}': {why}; it is "
                              "damaged or was edited: re-run the training") from None
    if "name" in stored.scenario and not stored.scenario.name:  # a run made without Hydra: named as it ran
        stored.scenario.name = data["scenario_name"]
    return stored


def compose(stored: DictConfig, overrides: list[str], config_dirs: list[str] = (), trusted: set[str] = frozenset()):
    """The run's config again (a TrainConfig): its ``stored`` values (:func:`stored_config`)
    as Hydra options (``scenario=stored``, ..., and ``+stored=run`` for the other
    fields), with ``overrides`` on top, composed with tsc's configs and the user's
    ``config_dirs``; a kind the overrides name must be built in or ``trusted``."""
    from hydra.core.config_store import ConfigStore
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from tsc.configstore import compose_train, register_configs, register_named
    from tsc.domains import domain_for
    from tsc.experiment import to_config

    register_configs()
    cs = ConfigStore.instance()
    for group in GROUPS:
        cs.store(group=group, name=STORED, node=stored[group])
    cs.store(group=STORED, name="run", package="_global_", node={k: v for k, v in stored.items() if k not in GROUPS})
    folders = [str(Path(d).resolve()) for d in config_dirs]
    register_named(overrides, folders)
    own = {f"{group}={stored[group].name}" for group in ("learner", "heuristic", "oracle")}
    overrides = [o for o in overrides if o not in own]  # naming the run's own plug-in trusts it and changes nothing
    chosen = {o.key_or_group for o in OverridesParser.create().parse_overrides(overrides)}
    runs = [f"{group}={STORED}" for group in GROUPS if group not in chosen]
    cfg, _ = compose_train([*runs, f"+{STORED}=run", *overrides], folders)
    domain_for(OmegaConf.select(cfg, "scenario.kind"), trusted)  # an override may name another kind
    return to_config(cfg)


def check_learned_unchanged(stored: DictConfig, cfg) -> None:
    """What the checkpoint learned (:data:`LEARNED`) is as it was trained."""
    now = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    trained = OmegaConf.to_container(stored)
    for key in LEARNED:
        mine, theirs = now[key], trained[key]
        if key == "learner":  # the engine may change: they compute the same
            mine, theirs = ({k: v for k, v in d.items() if k != "engine"} for d in (mine, theirs))
        if mine != theirs:
            what = (f"the scenario differs from the trained run's ('{stored.scenario.name}')" if key == "scenario"
                    else f"'{key}' differs from the trained run's ({trained[key]} -> {now[key]})")
            raise CheckpointError(f"{what}: an evaluation changes the test, not what was learned "
                                  f"({', '.join(LEARNED)})")


def trained_config(folder: Path, overrides: list[str], config_dirs: list[str] = (),
                   domains: list[str] = ()) -> tuple[dict[str, Any], Any]:
    """The checkpoint of the run in ``folder`` and its config composed again with
    ``overrides`` (a TrainConfig), checked: the checkpoint belongs to the folder's run,
    and what it learned is as trained. ``domains``, ``config_dirs``: what the user
    trusts, as ``--domain``, ``--config-dir``."""
    from tsc.configstore import PLUGINS, named_modules, vouched_kinds

    data = checkpoint.load(folder)
    check_belongs(folder, data)
    trusted = set(domains) | vouched_kinds(list(config_dirs), [data["scenario_name"]])
    modules = {group: named_modules(list(overrides), group, list(config_dirs)) for group in PLUGINS}
    stored = stored_config(data, trusted, modules)
    cfg = compose(stored, list(overrides), list(config_dirs), trusted)
    check_learned_unchanged(stored, cfg)
    return data, cfg


def evaluate(run_folder: str | Path, overrides: list[str] = (), name: str | None = None, domains: list[str] = (),
             config_dirs: list[str] = ()) -> dict[str, Any]:
    """Re-test the run's checkpoint; write and return ``evaluation.json``'s content.
    ``domains``, ``config_dirs``: what the user trusts, as ``--domain``, ``--config-dir``."""
    from tsc.experiment import ConfigError, domain_of, raw_scenario, run_specs, summarise, validate
    from tsc.files import write_json_atomic

    if name is not None and not name.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"--name '{name}' must be letters, digits, '-' or '_'")
    folder = Path(run_folder)
    data, cfg = trained_config(folder, list(overrides), list(config_dirs), list(domains))
    validate(cfg)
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
    parser = Parser(
        prog="tsc-evaluate", description="Re-test a run's trained control: its checkpoint.pt, its config composed again "
        "from the values it stores with the overrides given; the results go to evaluation.json beside it (also: python "
        "-m tsc.evaluate).")
    parser.add_argument("--version", action="version", version=f"tsc {__version__}")
    parser.add_argument("run", type=Path, help="a run folder (holds checkpoint.pt)")
    parser.add_argument("overrides", nargs="*", help="config overrides for the test, e.g. schedule.test_executions=1000")
    parser.add_argument("--name", default=None, help="write evaluation_<name>.json instead of evaluation.json")
    parser.add_argument("--domain", action="append", default=[], metavar="MODULE",
                        help="a domain module the checkpoint's scenario names, which you trust to import")
    parser.add_argument("--config-dir", "-cd", action="append", default=[], dest="config_dirs",
                        help="your config folder: its options for the overrides, and the scenario file that vouches "
                             "for the run's domain module")
    args = parser.parse_intermixed_args(argv)  # options before, between or after the folder and the overrides
    return run("tsc.evaluate:", lambda: said(args.run, evaluate(args.run, args.overrides, args.name, args.domain,
                                                                 args.config_dirs)))


def said(run: Path, out: dict[str, Any]) -> None:
    print(f"[tsc] {run}: test failure {out['test/failure_pct']:.2f} ± {out['test/failure_pct_std']:.2f} % per "
          f"seed {[round(f, 2) for f in out['test/failure_pct_per_seed']]}, "
          f"{out['test/queries_per_execution']:.1f} queries/execution"
          + (f", reward {out['test/total_reward']:.1f}" if "test/total_reward" in out else ""))


if __name__ == "__main__":
    sys.exit(main())
