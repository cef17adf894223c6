"""One experiment, from a composed config to ``metrics.json``; no Hydra needed.

``run_experiment(cfg, output_dir)`` validates the config, trains ``num_seeds``
independent learners side by side, tests them, logs through a TorchRL logger and
writes the results atomically. The Hydra entry point (:mod:`tsc.train`) only
composes the config and passes the run folder down.
"""

from __future__ import annotations

import dataclasses
import difflib
import fcntl
import functools
import importlib.util
import itertools
import json
import logging
import math
import os
import pickle
import sys
import time
import typing
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from tsc.config import DEFAULTS, TrainConfig
from tsc.core import ConfigError, RunResult
from tsc.domains import domain_for
from tsc.engines import LOOPS
from tsc.files import check_folder, open_lock, read_text, write_gif, write_json_atomic
from tsc.gates import builtin_gates, gate_for
from tsc.learners import config_of, learner_for
from tsc.oracles import builtin_oracles, oracle_for
from tsc.plugins import typed_config
from tsc.runs import RunSpec
from tsc.stats import scalars, seed_mean, seed_std, seed_summary

log = logging.getLogger("tsc")

LOGGERS = ("none", "csv", "tensorboard", "wandb", "mlflow")  # TorchRL's loggers (conf/logger/ has one option each)
LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}  # what each needs installed
PROGRESS_EVERY = 5.0  # seconds between progress lines


def say(line: str) -> None:
    """A progress or summary line: through logging when logging is set up (under
    Hydra: the console and the run folder's log file), else printed; around a
    progress bar either way. (Asked before ``logging_redirect_tqdm``, which adds a
    handler of its own.)"""
    if logging.getLogger().hasHandlers():
        with logging_redirect_tqdm():
            log.info(line)
    else:
        tqdm.write(line)
        sys.stdout.flush()
ROLLOUT_MODES = ("none", "test", "all")


class DivergedError(ConfigError):
    """Training made a learner's parameters NaN or infinite (a learning rate too large)."""


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


INT64 = (-2**63, 2**63 - 1)  # seeds, budgets and counts are int64 tensors
INT32_MAX = 2**31 - 1  # the native loop counts steps and stores input rows in 32 bits


def _numbers(value: Any, path: str = ""):
    """Every number of a config (dataclasses, dicts, lists inside) with its dotted path."""
    if dataclasses.is_dataclass(value):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        for key, v in value.items():
            yield from _numbers(v, f"{path}.{key}" if path else str(key))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield path, value


def check_numbers(cfg: TrainConfig) -> None:
    """Every float finite and every integer within what the engines hold, whatever the
    field (a new one included)."""
    for path, value in _numbers(cfg):
        if isinstance(value, float):
            _check(math.isfinite(value), f"{path}={value} must be a finite number")
        else:
            _check(INT64[0] <= value <= INT64[1], f"{path}={value} is outside the 64-bit integers [-2^63, 2^63-1]")
    _check(cfg.seed + cfg.num_seeds - 1 <= INT64[1],
           f"seed={cfg.seed} with num_seeds={cfg.num_seeds}: the last run's seed, seed + num_seeds - 1, exceeds 2^63-1")
    for name in ("max_length", "test_steps"):
        value = getattr(cfg.schedule, name)
        _check(value <= INT32_MAX, f"schedule.{name}={value} must be <= 2^31-1 (the native loop counts steps in 32 bits)")


def gate_of(cfg: TrainConfig) -> Any:
    """A train config's gate config (the ``heuristic`` group's) as its plug-in's schema."""
    return typed_config(cfg.heuristic, lambda name: gate_for(name).schema, DEFAULTS["heuristic"])


def oracle_of(cfg: TrainConfig) -> Any:
    """A train config's oracle config as its plug-in's schema."""
    return typed_config(cfg.oracle, lambda name: oracle_for(name).schema, DEFAULTS["oracle"])


def validate(cfg: TrainConfig) -> None:
    """Range and name checks that a schema's types cannot express: each plug-in
    checks its own fields (their declared ranges and choices), and this function what
    the gate and the oracle mean together."""
    cfg = to_config(cfg)
    check_numbers(cfg)
    h, o, s = cfg.heuristic, cfg.oracle, cfg.schedule
    gate, oracle = gate_for(h.name), oracle_for(o.name)
    gate.check(h)
    oracle.check(o)
    if oracle.person:
        _check(not gate.asks_always or h.budget >= 0,
               f"oracle={o.name} with heuristic={h.name} would ask a person at every step (30,400 times in training); "
               f"choose a heuristic that asks less ({', '.join(g.name for g in builtin_gates() if g.adaptive)}) "
               "or set heuristic.budget")
    _check(cfg.num_seeds >= 1, f"num_seeds={cfg.num_seeds} must be >= 1")
    _check(cfg.num_threads >= 1, f"num_threads={cfg.num_threads} must be >= 1 (torch threads per process)")
    _check(cfg.env_workers >= 1, f"env_workers={cfg.env_workers} must be >= 1 (processes stepping the copies of a "
                                 "gymnasium domain; 1: the training process)")
    _check(s.epochs >= 0, f"schedule.epochs={s.epochs} must be >= 0 (0: test the untrained learner)")
    for name in ("max_length", "repeats", "test_executions", "test_steps"):
        value = getattr(s, name)
        _check(value >= 1, f"schedule.{name}={value} must be >= 1")
    _check(cfg.loop in LOOPS, f"loop='{cfg.loop}' is unknown; choose one of {list(LOOPS)}")
    learner = config_of(cfg)
    plugin = learner_for(getattr(learner, "name", None))
    plugin.check(learner)
    _check(not plugin.discrete or domain_of(cfg).discrete,
           "this scenario's domain gives the control no discrete state: choose a learner that reads its "
           "observation (learner=mlp or gru)")
    _check(cfg.rollouts in ROLLOUT_MODES, f"rollouts='{cfg.rollouts}' is unknown; choose one of {list(ROLLOUT_MODES)}")
    check_logger(cfg)
    check_objective(cfg)
    check_memory(cfg)


def check_logger(cfg: TrainConfig) -> None:
    """A backend that exists and is installed: refused before training, not when it first logs."""
    backend = cfg.logger.backend
    _check(backend in LOGGERS, f"logger.backend='{backend}' is unknown; choose one of {list(LOGGERS)} (logger=<backend>)")
    package = LOGGER_PACKAGES.get(backend)
    _check(package is None or importlib.util.find_spec(package) is not None,
           f"logger={backend} needs the {package} package: pip install {package} "
           f"(or tsc's extra: pip install 'tsc-shared-control[{backend}]')")


TIMING = ("time/train_seconds", "time/total_seconds", "time/batched_runs")


def objectives(objective: str | Sequence[str]) -> list[str]:
    """The metric names an ``objective`` gives (a name, or a list of them)."""
    names = [objective] if isinstance(objective, str) else objective
    _check(isinstance(names, Sequence) and len(names) >= 1 and all(isinstance(n, str) for n in names),
           f"objective={objective!r} must be a metric's name or a list of them "
           "(objective=test/failure_pct, objective=[test/failure_pct,train/queries_per_200_steps])")
    return list(names)


def reported_metrics(cfg: TrainConfig, domain_too: bool) -> list[str]:
    """The single-number metrics a job of ``cfg`` reports, as :func:`run_batch` makes
    them (computed on a placeholder result: only their names are used); the
    domain's own (``domain_too``) need the scenario."""
    result = RunResult(train_failure_pct_per_epoch=[0.0], train_queries_per_epoch=[0.0], train_steps_per_epoch=[1.0],
                       test_outcomes=defaultdict(int))
    metrics = {**summarise([result], cfg), **dict.fromkeys(TIMING, 0.0)}
    if domain_too:
        metrics.update(domain_of(cfg).metrics([result], scenario_of(cfg)))
    return sorted(scalars(metrics))


def check_objective(cfg: TrainConfig) -> None:
    """Every objective a metric the job reports, refused before training otherwise."""
    names = objectives(cfg.objective)
    known = reported_metrics(cfg, domain_too=False)
    if not set(names) <= set(known):
        known = reported_metrics(cfg, domain_too=True)
    for name in names:
        close = difflib.get_close_matches(name, known, n=1)
        _check(name in known, f"objective: '{name}' is not a metric this job reports"
               + (f": did you mean {close[0]}?" if close else "") + f" (choose from {known})")


def objective_of(objective: str | Sequence[str], metrics: dict[str, Any]) -> float | list[float]:
    """What the Hydra task function returns: the ``objective`` metric of a job's
    metrics, or the list of them."""
    values = scalars(metrics)
    chosen = [values[name] for name in objectives(objective)]
    return chosen[0] if isinstance(objective, str) else chosen


MEMORY_SHARE = 0.5  # of the machine's memory, at most, for one job


def memory_estimate(cfg: TrainConfig) -> tuple[int, str]:
    """Bytes a job's tensors take, roughly, and how they were counted: every seed's
    learner (its plug-in's estimate: :meth:`tsc.learners.LearnerPlugin.memory`), RL
    gate Q-table, training records and test copies, all float32."""
    size = domain_of(cfg).control_size(scenario_of(cfg))
    if size is None:
        return 0, "the domain gives no size"
    states, actions = size
    learner = config_of(cfg)
    plugin = learner_for(learner.name)
    gates = 4 * getattr(learner, "hidden_size", 16)
    runs, rows = cfg.num_seeds, states * actions if plugin.discrete else 1
    _check(rows <= INT32_MAX, f"the learner would have {rows} input rows ({states} control states x {actions} "
                              "actions): the native loop stores rows in 32 bits (at most 2^31-1)")
    per_run = plugin.memory(learner, rows if plugin.discrete else states, actions)
    per_run += 4 * (2 * states + (cfg.schedule.max_length + cfg.schedule.test_executions) * 2 * gates)
    how = f"{runs} runs of a {learner.name} learner, {states} control states x {actions} actions"
    return runs * per_run, how


def check_memory(cfg: TrainConfig) -> None:
    """Refuse a job that would not fit in memory, before anything is allocated."""
    need, how = memory_estimate(cfg)
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    _check(need <= MEMORY_SHARE * have,
           f"this job needs about {need / 2**30:.1f} GiB ({how}), more than half of this machine's "
           f"{have / 2**30:.1f} GiB: use fewer seeds (num_seeds), fewer control states or a smaller learner "
           "(learner.hidden_size, learner.hidden_sizes)")


def _schema_of(schema: type, name: str, value: Any) -> type | None:
    """The dataclass that types field ``name`` of ``schema`` (None: an open field);
    the scenario's is its domain's schema."""
    if schema is TrainConfig and name == "scenario":
        return domain_for(value.get("kind") if isinstance(value, dict) else None).schema
    if schema is TrainConfig and name in DEFAULTS:  # a plug-in's: typed by its name
        find = {"learner": learner_for, "heuristic": gate_for, "oracle": oracle_for}[name]
        return find((value.get("name") if isinstance(value, dict) else None) or DEFAULTS[name]).schema
    hint = typing.get_type_hints(schema)[name]
    hint = next((a for a in typing.get_args(hint) if dataclasses.is_dataclass(a)), hint)  # Optional[...]
    return hint if dataclasses.is_dataclass(hint) else None


def check_fields(node: Any, schema: type = TrainConfig, path: str = "") -> None:
    """Refuse keys a schema does not have, naming the closest field: Hydra lets ``+``
    add any key to a typed node, and the dataclass would keep it, unread."""
    if not isinstance(node, dict):
        return
    known = [f.name for f in dataclasses.fields(schema)]
    for key, value in node.items():
        where = f"{path}{key}"
        if key not in known:
            raise ConfigError(unknown_field(where, schema, node.get("name")))
        sub = _schema_of(schema, key, value)
        if sub is not None:
            check_fields(value, sub, f"{where}.")


def unknown_field(where: str, schema: type, name: Any = None) -> str:
    """Why the dotted key ``where`` is not a field of ``schema`` (the config of the
    plug-in ``name`` for a key under ``heuristic`` or ``oracle``): the other plug-ins
    of its group that have it, or the closest field there is."""
    group, _, key = where.rpartition(".")
    known = [f.name for f in dataclasses.fields(schema)]
    plugins = {"heuristic": builtin_gates, "oracle": builtin_oracles}.get(group, list)()
    if name is None:
        name = next((p.name for p in plugins if p.schema is schema), None)
    others = [p.name for p in plugins if key in {f.name for f in dataclasses.fields(p.schema)}]
    if others:  # a field of another plug-in of the group
        return (f"{where} is not a field of {group}={name}; it is one of "
                f"{', '.join(f'{group}={o}' for o in others)}")
    close = difflib.get_close_matches(key, known, n=1)
    if close:
        return f"{where} is not a known field: did you mean {group + '.' if group else ''}{close[0]}?"
    fields = sorted({f.name for p in plugins for f in dataclasses.fields(p.schema)})
    close = difflib.get_close_matches(key, fields, n=1)
    if close:  # a misspelt field of another plug-in of the group
        others = [p.name for p in plugins if close[0] in {f.name for f in dataclasses.fields(p.schema)}]
        return (f"{where} is not a known field: did you mean {group}.{close[0]}? (a field of "
                f"{', '.join(f'{group}={o}' for o in others)})")
    return f"{where} is not a known field; the fields there are {known}"


def to_config(cfg: DictConfig | TrainConfig, scenario_file: str | None = None) -> TrainConfig:
    """Turn a composed DictConfig into typed dataclasses (runs their own checks).
    ``scenario_file``: the scenario option composed, when Hydra's runtime does not say."""
    if isinstance(cfg, TrainConfig):  # made in Python: a copy, its plug-ins typed as a composed config's are
        obj = dataclasses.replace(cfg)
    else:
        check_fields(OmegaConf.to_container(cfg, resolve=False))
        try:
            obj = OmegaConf.to_object(cfg)
        except ValueError as err:  # a dataclass __post_init__ refused a value
            raise ConfigError(str(err)) from err
        if not isinstance(obj, TrainConfig):
            raise ConfigError("the config does not follow the train schema")
    # a plug-in's config as its schema: None is the default plug-in's, a mapping is typed by its name
    obj.learner, obj.heuristic, obj.oracle = config_of(obj), gate_of(obj), oracle_of(obj)
    choice = scenario_file or _scenario_file()
    if choice and not raw_scenario(obj).get("name"):  # named now: a worker parses it where Hydra says nothing
        if isinstance(obj.scenario, dict):
            obj.scenario["name"] = choice
        else:
            obj.scenario.name = choice
    return obj


def run_specs(cfg: TrainConfig) -> list[RunSpec]:
    """The ``num_seeds`` runs of this configuration: seeds ``seed .. seed+num_seeds-1``."""
    return [RunSpec(cfg.seed + k, cfg.heuristic, cfg.oracle) for k in range(cfg.num_seeds)]


def _mean_lists(lists: list[list[float]]) -> list[float]:
    return [sum(col) / len(col) for col in zip(*lists)]


def summarise(results, cfg: TrainConfig) -> dict[str, Any]:
    """Flat metrics over seeds (mean, std, per seed)."""
    fail = [r.test_failure_pct for r in results]
    queries = [r.test_queries_per_execution for r in results]
    train_q = [r.train_queries_per_epoch for r in results]
    # oracle use per 200 steps (the paper's measure for Table II): what the trade-off figure's axes read
    train_per_200 = [200.0 * sum(r.train_queries_per_epoch) / max(sum(r.train_steps_per_epoch), 1.0) for r in results]
    return {
        "test/failure_pct": seed_mean(fail),
        "test/failure_pct_std": seed_std(fail),
        "test/failure_pct_per_seed": fail,
        "test/queries_per_execution": seed_mean(queries),
        "test/queries_per_execution_per_seed": queries,
        "test/queries_total": sum(queries) * cfg.schedule.test_executions / len(queries),
        "train/queries_per_epoch": _mean_lists(train_q) if train_q and train_q[0] else [],
        "train/queries_per_epoch_per_seed": train_q,
        "train/queries_total": sum(map(sum, train_q)) / len(train_q),
        **seed_summary("train/queries_per_200_steps", train_per_200),
        **seed_summary("test/queries_per_200_steps", [r.test_queries_per_200_steps for r in results]),
        "train/failure_pct_per_epoch": _mean_lists([r.train_failure_pct_per_epoch for r in results])
        if results[0].train_failure_pct_per_epoch else [],
        **({"train/trust_per_epoch_per_seed": [r.train_trust_per_epoch for r in results],
            "test/trust_per_seed": [r.train_trust_per_epoch[-1] for r in results]}
           if results[0].train_trust_per_epoch else {}),
    }


def describe(cfg: TrainConfig, scenario_name: str) -> dict[str, Any]:
    """A job's settings as ``metrics.json`` and the report read them: the scenario,
    the oracle (as the report's rows name it) and the gate, each with its per-run fields."""
    h, o = cfg.heuristic, cfg.oracle
    gate, oracle = gate_for(h.name), oracle_for(o.name)
    learner = getattr(config_of(cfg), "name", "iosti")
    return {
        **({"learner": learner} if learner != "iosti" else {}),  # the default learner's runs say nothing
        "scenario": scenario_name,
        **oracle.describe(o),
        "oracle": oracle.label(o),
        **gate.describe(h),
        "heuristic": h.name,
        "seed": cfg.seed,
        "num_seeds": cfg.num_seeds,
        "schedule": OmegaConf.to_container(OmegaConf.structured(cfg.schedule)),
    }


def _scenario_file() -> str | None:
    """The scenario file Hydra composed (its name in the ``scenario`` group), if any."""
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        return HydraConfig.get().runtime.choices.get("scenario")
    return None


def raw_scenario(cfg: TrainConfig) -> dict[str, Any]:
    """A config's scenario as a plain mapping (its YAML's fields)."""
    return dataclasses.asdict(cfg.scenario) if dataclasses.is_dataclass(cfg.scenario) else dict(cfg.scenario)


def domain_of(cfg: TrainConfig):
    """The domain of a config's scenario (its ``kind``)."""
    return domain_for(raw_scenario(cfg).get("kind"))


def scenario_of(cfg: TrainConfig):
    """The validated scenario of a config, parsed by its domain (the ``kind``)."""
    raw = raw_scenario(cfg)
    choice = _scenario_file()
    name = raw.get("name") or choice or "scenario"
    where = f"scenario file '{choice}.yaml'" if choice else f"scenario '{name}'"
    return domain_for(raw.get("kind")).parse(raw, name=name, where=where)


# What one step of the learner's backward sweep costs, in steps of an automaton's
# execution (the policy, the env, the learner's forward pass): Table I's batches with the
# native engine, 81 ns against 0.45 us, on 2 cores.
SWEEP_STEP_COST = 0.2


def work_of(cfg: TrainConfig) -> float:
    """A job's cost in steps, all seeds together: what the batched launcher balances
    its batches by. An episodic domain's (``episode_steps``, ``test_episodes``) epoch is
    one episode. An automaton's is the schedule's executions and the test's; a run that
    learns also sweeps back through the execution so far at each step (``grad_mode``
    history; one step when truncated), each sweep step :data:`SWEEP_STEP_COST` of a
    step, and a run whose gate does not learn (the Random baseline) costs its steps
    only: about half as much in Table I."""
    raw, s = raw_scenario(cfg), cfg.schedule
    if "episode_steps" in raw and "test_episodes" in raw:
        steps = int(raw["episode_steps"]) * (s.epochs + int(raw["test_episodes"]))
    else:
        steps = s.epochs * sum(s.lengths()) + s.test_executions * s.test_steps
        if gate_for(gate_of(cfg).name).learns:
            history = getattr(config_of(cfg), "grad_mode", "history") == "history"
            sweeps = sum(n * (n + 1) // 2 if history else n for n in s.lengths())
            steps += SWEEP_STEP_COST * s.epochs * sweeps
    return cfg.num_seeds * steps


def batch_key(cfg: TrainConfig) -> str:
    """Configs with the same key can train side by side in one batch: everything but
    the per-run settings (seeds, the gate and the oracle with their per-run fields) and
    what the domain lets differ (automata: the use case)."""
    raw = raw_scenario(cfg)
    h, o = cfg.heuristic, cfg.oracle
    shared = {
        "scenario": domain_for(raw.get("kind")).batch_key(raw),
        "learner": dataclasses.asdict(config_of(cfg)),
        "loop": cfg.loop,
        "schedule": dataclasses.asdict(cfg.schedule),
        "teacher_gamma": o.gamma,  # every batch computes the teacher's tables once
        # a gate's or an oracle's batch-level settings, where they are not their defaults
        "gate": {h.name: gate_for(h.name).batch_key(h)}, "oracle": {o.name: oracle_for(o.name).batch_key(o)},
    }
    for group in ("gate", "oracle"):
        shared[group] = {name: key for name, key in shared[group].items() if key}
    return json.dumps(shared, sort_keys=True, default=str)


def run_batch(cfgs: list[TrainConfig], progress: bool | str = True, output_dir: Path | None = None) -> list[dict[str, Any]]:
    """Train and test several configs sharing a :func:`batch_key` as one batch.

    ``progress``: a progress bar, ``"lines"`` (a line every few epochs, for batches
    running in parallel processes) or False; ``output_dir``: a single job's folder
    (a person's answers are kept there). Returns one metrics dict per config, the
    same as each gives alone."""
    cfgs = [to_config(c) for c in cfgs]
    for cfg in cfgs:
        validate(cfg)
    if len({batch_key(c) for c in cfgs}) != 1:
        raise ConfigError("run_batch needs configs that differ only in use case, seeds, oracle and heuristic settings")
    first = cfgs[0]
    torch.set_num_threads(first.num_threads)
    domain = domain_of(first)
    scenarios = [scenario_of(c) for c in cfgs]
    specs = [run_specs(c) for c in cfgs]
    runs = [s for group in specs for s in group]
    person = None
    people = [c.oracle.name for c in cfgs if oracle_for(c.oracle.name).person]
    if people:
        from tsc.people import LOG, PersonSettings

        _check(len(cfgs) == 1 and output_dir is not None,
               f"oracle={people[0]} runs one job at a time, in its own folder (a person answers it, and answers.jsonl "
               "keeps the answers): not in a batch (hydra/launcher=tsc_batched)")
        # what decides which questions come, so that the answers are replayed only into the same run
        run = {**describe(first, scenarios[0].name), "learner": dataclasses.asdict(config_of(first)),
               "gate": dataclasses.asdict(first.heuristic)}
        person = PersonSettings(first.oracle.answers, output_dir / LOG if output_dir else None, first.oracle.sees, run)
    trainer = domain.make_trainer([s for s, group in zip(scenarios, specs) for _ in group], runs, first,
                                  person=person, loop=first.loop)
    label = ("+".join(sorted({s.name for s in scenarios})) if len(cfgs) > 1
             else f"{scenarios[0].name}/{first.oracle.name}/{first.heuristic.name}")
    jobs = job_slices(specs)
    logs = job_logs(cfgs, output_dir)  # before the bar: a logger takes a while to start
    epochs = first.schedule.epochs
    person = bool(people)  # a bar would be redrawn through the person's questions
    bar = tqdm(total=epochs, desc=f"{label} ({len(runs)} runs)", disable=progress is not True or person)
    said = [0.0]

    def on_epoch(epoch: int) -> None:
        for log, mine in zip(logs, jobs):  # each job's curve, live
            if log is not None:
                log.epoch(epoch, trainer.train_results[mine])
        bar.update(1)
        now = time.perf_counter() - start
        if progress and (epoch + 1 == epochs or now - said[0] >= PROGRESS_EVERY):
            said[0] = now
            say(f"[tsc] {label} ({len(runs)} runs): epoch {epoch + 1}/{epochs}, {now:.1f} s")

    modes = {c.rollouts for c in cfgs}
    if modes != {"none"}:
        from tsc.rollouts import RolloutRecorder
    train_rec = RolloutRecorder() if "all" in modes else None
    test_rec = RolloutRecorder() if modes & {"test", "all"} else None
    start = time.perf_counter()
    try:
        trainer.train(progress=on_epoch, on_step=train_rec)
        check_finite(trainer)
        train_seconds = time.perf_counter() - start
        bar.close()
        if progress and train_seconds >= PROGRESS_EVERY:  # a long training has a long test too
            say(f"[tsc] {label} ({len(runs)} runs): testing")
        results = trainer.test(on_step=test_rec)
    except BaseException:
        for log in filter(None, logs):
            log.close()
        raise
    rollouts = {phase: rec.stacked(len(runs)) for phase, rec in (("train", train_rec), ("test", test_rec)) if rec}
    timing = {"time/train_seconds": train_seconds, "time/total_seconds": time.perf_counter() - start,
              "time/batched_runs": len(runs)}
    out = []
    for cfg, scenario, mine, log in zip(cfgs, scenarios, jobs, logs):
        metrics = {**summarise(results[mine], cfg), **domain.metrics(results[mine], scenario), **timing,
                   "config": {**describe(cfg, scenario.name), "kind": raw_scenario(cfg).get("kind") or "automata",
                              **domain.describe(scenario)}}
        if log is not None:
            log.test(metrics, step=cfg.schedule.epochs)
            log.close()
        if cfg.rollouts != "none":
            phases = ("train", "test") if cfg.rollouts == "all" else ("test",)
            metrics["_rollouts"] = ({p: rollouts[p][mine] for p in phases}, domain.names(trainer))
        gifs = domain.gifs(trainer, scenario, first=mine.start == 0)
        if gifs:
            metrics["_gifs"] = gifs
        if cfg.checkpoint:
            from tsc import checkpoint

            metrics["_checkpoint"] = (checkpoint.state_of(trainer, mine), scenario.name)
        out.append(metrics)
    return out


def job_slices(specs: list[list[RunSpec]]) -> list[slice]:
    """Each job's runs among a batch's (its seeds, in the order of ``specs``)."""
    ends = list(itertools.accumulate(len(group) for group in specs))
    return [slice(end - len(group), end) for end, group in zip(ends, specs)]


def job_logs(cfgs: list[TrainConfig], output_dir: Path | None) -> list:
    """Each job's logged run (:class:`tsc.loggers.JobLog`; None for ``logger=none``),
    in its run folder: ``output_dir`` for a single job, else the job's ``output_dir``
    (the batched launcher sets it)."""
    if all(c.logger.backend == "none" for c in cfgs):
        return [None] * len(cfgs)
    from tsc.loggers import JobLog  # TorchRL's loggers take a second to import: only when a job logs

    logs = []
    for cfg in cfgs:
        folder = output_dir if len(cfgs) == 1 and output_dir is not None else cfg.output_dir
        _check(cfg.logger.backend == "none" or folder is not None,
               f"logger={cfg.logger.backend} logs each job into its run folder: set the job's output_dir")
        logs.append(JobLog(cfg, Path(folder)) if cfg.logger.backend != "none" else None)
    return logs


def check_finite(trainer) -> None:
    """Refuse to report numbers of learners whose parameters diverged in training."""
    tensors = trainer.learned_tensors()
    bad = torch.zeros(len(trainer.runs), dtype=torch.bool)
    for tensor in tensors:
        bad |= ~torch.isfinite(tensor.reshape(len(trainer.runs), -1)).all(-1)
    if bad.any():
        seeds = [run.seed for run, b in zip(trainer.runs, bad.tolist()) if b]
        settings = ", ".join(f"learner.{k}={getattr(trainer.learner_cfg, k)}" for k in ("lr", "clip_norm")
                             if hasattr(trainer.learner_cfg, k))
        raise DivergedError(f"training diverged: the learner of seed(s) {seeds} has NaN or infinite parameters "
                            f"({settings} too large?); no metrics written")


def completed_metrics(output_dir: Path) -> dict[str, Any] | None:
    """The metrics of a finished job in ``output_dir``, or None (absent, unreadable)."""
    path = Path(output_dir) / "metrics.json"
    if not os.path.lexists(path):
        return None
    try:
        metrics = json.loads(read_text(path))  # a FIFO, a folder there: refused
    except ValueError:
        return None
    return metrics if isinstance(metrics, dict) and "test/failure_pct" in metrics else None


# Settings that change how a job runs or what else it writes, not its numbers (the
# engines compute the same): a folder's job is the same job whatever these are.
RUN_ONLY = ("progress", "logger", "objective", "force", "output_dir", "num_threads", "env_workers", "checkpoint",
            "rollouts")
LOCK = ".tsc.lock"
_locks: dict[Path, Any] = {}  # the run folders this process writes, each with its locked file


PLUG_INS = ("scenario", "oracle", "heuristic", "learner")  # TrainConfig's fields typed by their plug-in (Any)


@dataclasses.dataclass
class _Field:
    value: Any = None  # typed as TrainConfig's plug-in fields are: OmegaConf converts it as it converts them


def config_container(cfg: TrainConfig) -> dict[str, Any]:
    """``OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)``, made of
    parts each converted once per process (a whole config takes ~20 ms): each plug-in's
    config (a sweep's jobs share them), and the rest but ``output_dir`` (a sweep's
    jobs differ there only). A config holding an interpolation is converted whole
    (it may read any key), as is one whose parts pickle refuses."""
    parts = [dataclasses.replace(cfg, output_dir=None, **dict.fromkeys(PLUG_INS)),
             *(_Field(getattr(cfg, key)) for key in PLUG_INS)]
    try:
        keys = [pickle.dumps(part) for part in parts]  # each part as it is now: its types and every field
    except Exception:  # noqa: BLE001 - a value pickle refuses
        keys = []
    plain_dir = cfg.output_dir is None or isinstance(cfg.output_dir, str) and "${" not in cfg.output_dir
    if not keys or any(b"${" in key for key in keys) or not plain_dir:
        return _converted(cfg)
    rest, *plug_ins = (pickle.loads(_converted_once(key)) for key in keys)  # copies: the caller may change them
    values = {key: part["value"] for key, part in zip(PLUG_INS, plug_ins)} | {"output_dir": cfg.output_dir}
    return {key: values.get(key, value) for key, value in rest.items()}


@functools.lru_cache(maxsize=64)
def _converted_once(key: bytes) -> bytes:
    return pickle.dumps(_converted(pickle.loads(key)))


def _converted(obj: Any) -> dict[str, Any]:
    return OmegaConf.to_container(OmegaConf.structured(obj), resolve=True)


def job_of(cfg: TrainConfig | dict[str, Any]) -> dict[str, Any]:
    """What decides a job's numbers, as JSON keeps it (``metrics.json``'s ``job``)."""
    config = cfg if isinstance(cfg, dict) else config_container(cfg)
    job = {k: v for k, v in config.items() if k not in RUN_ONLY}
    job["learner"] = {k: v for k, v in (job.get("learner") or {}).items() if k != "engine"}
    return json.loads(json.dumps(job, default=str))


def finished_job(cfg: TrainConfig, output_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The metrics of this same job, complete in ``output_dir`` (to skip it), or None;
    another job's results there are refused (unless ``force``)."""
    done = None if cfg.force else completed_metrics(Path(output_dir))
    if done is not None and done.get("job") != job_of(cfg):
        why = "made by another config" if "job" in done else "from an older tsc, records no job"
        raise ConfigError(f"{output_dir} holds another job's results (its metrics.json: {why}): "
                          "use another folder (hydra.run.dir=...), or force=true to overwrite them")
    return done


def lock_folder(output_dir: str | os.PathLike) -> None:
    """Make the run folder and keep other processes from writing into it while this
    one lives (a lock the system drops when the process ends)."""
    folder = Path(output_dir).resolve()
    if folder in _locks:
        return
    check_folder(folder)  # no link or special file in it: no write lands outside it
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot write the run folder {folder}: {err.strerror}") from None
    handle = open_lock(folder / LOCK)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise ConfigError(f"another tsc run is writing into {folder}: wait for it, or use another folder") from None
    _locks[folder] = handle


def claim_folder(cfg: TrainConfig, output_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The same job's complete metrics (skip it), else None with the folder locked."""
    done = finished_job(cfg, output_dir)
    if done is None:
        lock_folder(output_dir)
        done = finished_job(cfg, output_dir)  # another writer may have finished it meanwhile
    return done


def finish(cfg: TrainConfig, metrics: dict[str, Any], output_dir: str | os.PathLike) -> dict[str, Any]:
    """Write what a job leaves (``metrics.json`` atomically, its checkpoint, rollouts
    and GIFs), print its line; its logger logged it as it ran (:func:`run_batch`)."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    gifs = metrics.pop("_gifs", {})
    rollouts = metrics.pop("_rollouts", None)
    learned = metrics.pop("_checkpoint", None)
    config = config_container(cfg)
    if learned is not None:
        save_checkpoint(cfg, *learned, output_dir, config=config)
    if rollouts is not None:
        from tsc.rollouts import save_rollouts

        save_rollouts(output_dir / "rollouts", *rollouts)
    for name, frames in gifs.items():
        if frames:
            write_gif(output_dir / name, frames)
    write_json_atomic(output_dir / "metrics.json", {**metrics, "job": job_of(config)})
    c = metrics["config"]
    say(
        f"[tsc] {c['scenario']} oracle={c['oracle']} heuristic={c['heuristic']} at_test={c['at_test']}: "
        f"test failure {metrics['test/failure_pct']:.2f} ± {metrics['test/failure_pct_std']:.2f} % "
        f"over {cfg.num_seeds} seeds, {metrics['test/queries_per_execution']:.1f} queries/execution, "
        f"{metrics['train/queries_total']:.0f} training queries"
        + (f", reward {metrics['test/total_reward']:.1f}" if "test/total_reward" in metrics else "")
        + f" ({metrics['time/total_seconds']:.1f} s) -> {output_dir}"
    )
    return metrics


def save_checkpoint(cfg: TrainConfig, state: dict[str, Any], scenario_name: str, output_dir: Path,
                    config: dict[str, Any] | None = None) -> None:
    """``checkpoint.pt``, with how Hydra composed this job's config when it did
    (``config``: the config's :func:`config_container`, if made already)."""
    from hydra.core.hydra_config import HydraConfig

    from tsc import checkpoint

    overrides, config_dirs = None, []
    if HydraConfig.initialized():
        hydra = HydraConfig.get()
        overrides = list(hydra.overrides.task)
        config_dirs = [s.path for s in hydra.runtime.config_sources if s.provider == "command-line"]
    config = config_container(cfg) if config is None else config
    checkpoint.save(output_dir / checkpoint.NAME, state, config, scenario_name, overrides, config_dirs)


def run_experiment(cfg: DictConfig | TrainConfig, output_dir: str | os.PathLike) -> dict[str, Any]:
    """Train and test one configuration's seeds; write ``metrics.json``; return it.

    A folder that already holds this job's complete metrics is skipped (a resumed
    sweep), one holding another job's is refused, unless ``force`` is set."""
    cfg = to_config(cfg)
    validate(cfg)
    done = claim_folder(cfg, output_dir)
    if done is not None:
        say(f"[tsc] skipping {output_dir}: metrics.json is complete (force=true re-runs it)")
        return done
    metrics = run_batch([cfg], progress=cfg.progress, output_dir=Path(output_dir))[0]
    return finish(cfg, metrics, output_dir)
