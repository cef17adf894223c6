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
import importlib.util
import json
import logging
import math
import os
import sys
import time
import typing
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from tsc.config import TrainConfig
from tsc.core import (CHOOSERS, COMPOSITE, HEURISTICS, MAX_HORIZON, MAX_MEMBERS, ORACLES, PEOPLE, TABLES, ConfigError,
                      PanelSpec, RunSpec)
from tsc.domains import domain_for
from tsc.engines import LOOPS
from tsc.files import check_folder, not_a_file, open_lock, read_text, write_gif, write_json_atomic
from tsc.learners import config_of, learner_for
from tsc.stats import seed_mean, seed_std, seed_summary

log = logging.getLogger("tsc")

LOGGERS = ("csv", "tensorboard", "wandb", "none")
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


def validate(cfg: TrainConfig) -> None:
    """Range and name checks that a schema's types cannot express."""
    check_numbers(cfg)
    h, o, s = cfg.heuristic, cfg.oracle, cfg.schedule
    _check(h.name in HEURISTICS, f"heuristic.name='{h.name}' is unknown; choose one of {list(HEURISTICS)}")
    _check(o.name in ORACLES + COMPOSITE, f"oracle.name='{o.name}' is unknown; choose one of {list(ORACLES + COMPOSITE)}")
    if o.name in COMPOSITE or o.decline:
        _check(o.name not in PEOPLE, "oracle.decline: a person's answers are always followed")
        members = list(o.members) if o.name == "panel" else []
        _check(1 <= len(members) <= MAX_MEMBERS or o.name != "panel",
               f"oracle.members={members}: a panel has 1 to {MAX_MEMBERS} members")
        for member in members:
            _check(member in TABLES + ("drifting",),
                   f"oracle.members: '{member}' is not an oracle a panel can ask; choose from {list(TABLES) + ['drifting']}")
        _check(o.chooser in CHOOSERS, f"oracle.chooser='{o.chooser}' must be one of {list(CHOOSERS)}")
        _check(1 <= o.horizon <= MAX_HORIZON, f"oracle.horizon={o.horizon} must be in [1, {MAX_HORIZON}] steps")
        _check(0.0 < o.memory <= 1.0, f"oracle.memory={o.memory} must be in (0, 1]")
        _check(o.explore >= 0.0, f"oracle.explore={o.explore} must be >= 0")
        for field_name in ("first", "then"):
            _check(getattr(o, field_name) in TABLES,
                   f"oracle.{field_name}='{getattr(o, field_name)}' must be one of {list(TABLES)}")
        _check(o.after >= 0, f"oracle.after={o.after} must be >= 0 (queries before the drift)")
    _check(0.0 <= h.beta <= 1.0, f"heuristic.beta={h.beta} is outside [0, 1]")
    _check(h.budget >= -1, f"heuristic.budget={h.budget} must be >= 0 (or -1 for unlimited)")
    _check(h.query_cost >= 0, f"heuristic.query_cost={h.query_cost} must be >= 0")
    _check(not h.weighted or h.name == "util",
           f"heuristic.weighted=true weighs util's decision; heuristic={h.name} has no use for it (drop it, or use heuristic=util)")
    _check(0.0 <= h.epsilon <= 1.0, f"heuristic.epsilon={h.epsilon} is outside [0, 1]")
    _check(0.0 < h.alpha <= 1.0, f"heuristic.alpha={h.alpha} must be in (0, 1]")
    _check(0.0 <= h.gamma < 1.0, f"heuristic.gamma={h.gamma} must be in [0, 1)")
    _check(h.variant in ("tabular", "dqn"), f"heuristic.variant='{h.variant}' must be tabular or dqn")
    _check(h.streak_length >= 1, f"heuristic.streak_length={h.streak_length} must be >= 1")
    _check(0.0 <= o.error_rate <= 1.0, f"oracle.error_rate={o.error_rate} is outside [0, 1]")
    _check(0.0 < o.gamma < 1.0, f"oracle.gamma={o.gamma} must be in (0, 1)")
    _check(o.sees in ("all", "control"), f"oracle.sees='{o.sees}' must be all or control")
    if o.name == "human":
        _check(h.name != "always" or h.budget >= 0,
               "oracle=human with heuristic=always would ask a person at every step (30,400 times in training); "
               "choose a heuristic that asks less (heuristic=util, entropy or rl) or set heuristic.budget")
        problem = o.answers and not_a_file(o.answers)
        _check(not problem, f"oracle.answers={o.answers}: {problem}; name a file of answers, one per line")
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
    _check(not (plugin.discrete or (h.name == "rl" and h.variant == "tabular")) or domain_of(cfg).discrete,
           "this scenario's domain gives the control no discrete state: choose a learner and gate that read its "
           "observation (learner=mlp or gru, heuristic.variant=dqn)")
    _check(cfg.rollouts in ROLLOUT_MODES, f"rollouts='{cfg.rollouts}' is unknown; choose one of {list(ROLLOUT_MODES)}")
    _check(cfg.logger in LOGGERS, f"logger='{cfg.logger}' is unknown; choose one of {list(LOGGERS)}")
    if cfg.logger in ("tensorboard", "wandb"):  # fail before training, not when logging after it
        _check(importlib.util.find_spec(cfg.logger) is not None,
               f"logger={cfg.logger} needs the {cfg.logger} package: pip install {cfg.logger}")
    check_memory(cfg)


MEMORY_SHARE = 0.5  # of the machine's memory, at most, for one job


def memory_estimate(cfg: TrainConfig) -> tuple[int, str]:
    """Bytes a job's tensors take, roughly, and how they were counted: every seed's
    learner input weights (with their gradient), RL gate Q-table, training records
    and test copies, all float32."""
    size = domain_of(cfg).control_size(scenario_of(cfg))
    if size is None:
        return 0, "the domain gives no size"
    states, actions = size
    learner = config_of(cfg)
    # the Iosti learner's input weights are a row of 4 x hidden per (state, action); a network's are a few layers
    gates = 4 * getattr(learner, "hidden_size", 16)
    runs, rows = cfg.num_seeds, states * actions if learner_for(learner.name).discrete else 1
    _check(rows <= INT32_MAX, f"the learner would have {rows} input rows ({states} control states x {actions} "
                              "actions): the native loop stores rows in 32 bits (at most 2^31-1)")
    per_run = 2 * rows * gates + 2 * states + (cfg.schedule.max_length + cfg.schedule.test_executions) * 2 * gates
    how = f"{runs} runs of {rows} learner input rows: {states} control states x {actions} actions"
    return 4 * runs * per_run, how


def check_memory(cfg: TrainConfig) -> None:
    """Refuse a job that would not fit in memory, before anything is allocated."""
    need, how = memory_estimate(cfg)
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    _check(need <= MEMORY_SHARE * have,
           f"this job needs about {need / 2**30:.1f} GiB ({how}), more than half of this machine's "
           f"{have / 2**30:.1f} GiB: use fewer seeds (num_seeds), fewer control states or a smaller learner")


def _schema_of(schema: type, name: str, value: Any) -> type | None:
    """The dataclass that types field ``name`` of ``schema`` (None: an open field);
    the scenario's is its domain's schema."""
    if schema is TrainConfig and name == "scenario":
        return domain_for(value.get("kind") if isinstance(value, dict) else None).schema
    if schema is TrainConfig and name == "learner":
        return learner_for(value.get("name") if isinstance(value, dict) else None).schema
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
            close = difflib.get_close_matches(str(key), known, n=1)
            raise ConfigError(f"{where} is not a known field: did you mean {path}{close[0]}?" if close
                              else f"{where} is not a known field; the fields there are {known}")
        sub = _schema_of(schema, key, value)
        if sub is not None:
            check_fields(value, sub, f"{where}.")


def to_config(cfg: DictConfig | TrainConfig, scenario_file: str | None = None) -> TrainConfig:
    """Turn a composed DictConfig into typed dataclasses (runs their own checks).
    ``scenario_file``: the scenario option composed, when Hydra's runtime does not say."""
    if isinstance(cfg, TrainConfig):
        return cfg
    check_fields(OmegaConf.to_container(cfg, resolve=False))
    try:
        obj = OmegaConf.to_object(cfg)
    except ValueError as err:  # a dataclass __post_init__ refused a value
        raise ConfigError(str(err)) from err
    if not isinstance(obj, TrainConfig):
        raise ConfigError("the config does not follow the train schema")
    obj.learner = config_of(obj)
    choice = scenario_file or _scenario_file()
    if choice and not raw_scenario(obj).get("name"):  # named now: a worker parses it where Hydra says nothing
        if isinstance(obj.scenario, dict):
            obj.scenario["name"] = choice
        else:
            obj.scenario.name = choice
    return obj


def panel_of(o) -> PanelSpec | None:
    """The oracle config's panel: a panel, a drifting oracle, or an oracle with decline."""
    if o.name not in COMPOSITE and not o.decline:
        return None
    members = {"panel": tuple(o.members), "drifting": ("drifting",)}.get(o.name, (o.name,))
    return PanelSpec(members, chooser=o.chooser, horizon=o.horizon, decline=o.decline, memory=o.memory,
                     explore=o.explore, drift=(o.first, o.then, o.after))


def oracle_label(o) -> str:
    """The oracle, as the report's rows name it: ``panel[teacher+expert] trust``, ``adversary declined``."""
    panel = panel_of(o)
    if panel is None:
        return o.name
    members = "+".join(f"drifting({o.first}->{o.then}@{o.after})" if m == "drifting" else m for m in panel.members)
    label = f"panel[{members}] {panel.chooser}" if o.name == "panel" else members
    return label + (" declining" if panel.decline else "")


def run_specs(cfg: TrainConfig) -> list[RunSpec]:
    """The ``num_seeds`` runs of this configuration: seeds ``seed .. seed+num_seeds-1``."""
    h = cfg.heuristic
    panel = panel_of(cfg.oracle)
    return [
        RunSpec(seed=cfg.seed + k, oracle=cfg.oracle.name, heuristic=h.name, beta=h.beta, at_test=h.at_test,
                budget=h.budget, query_cost=h.query_cost, error_rate=cfg.oracle.error_rate, epsilon=h.epsilon,
                weighted=h.weighted, panel=panel)
        for k in range(cfg.num_seeds)
    ]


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


def make_logger(kind: str, output_dir: Path):
    if kind == "none":
        return None
    from torchrl.record.loggers import get_logger

    return get_logger(kind, logger_name=str(output_dir), experiment_name="tsc")


def describe(cfg: TrainConfig, scenario_name: str) -> dict[str, Any]:
    h = cfg.heuristic
    panel = panel_of(cfg.oracle)
    learner = getattr(config_of(cfg), "name", "iosti")
    return {
        **({"learner": learner} if learner != "iosti" else {}),  # the default learner's runs say nothing
        "scenario": scenario_name,
        "oracle": oracle_label(cfg.oracle),
        **({"members": list(panel.members)} if panel is not None else {}),
        "heuristic": h.name,
        "at_test": h.at_test,
        "beta": h.beta,
        "budget": h.budget,
        # only when set: a person's earlier runs (answers.jsonl records this) stay the same runs
        **({"query_cost": h.query_cost} if h.query_cost else {}),
        **({"weighted": True} if h.weighted else {}),
        "error_rate": cfg.oracle.error_rate,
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


def work_of(cfg: TrainConfig) -> int:
    """A job's training and test steps, all seeds together: what the batched launcher
    balances its batches by. An episodic domain's (``episode_steps``, ``test_episodes``)
    epoch is one episode; an automaton's is the schedule's executions."""
    raw, s = raw_scenario(cfg), cfg.schedule
    if "episode_steps" in raw and "test_episodes" in raw:
        steps = int(raw["episode_steps"]) * (s.epochs + int(raw["test_episodes"]))
    else:
        steps = s.epochs * sum(s.lengths()) + s.test_executions * s.test_steps
    return cfg.num_seeds * steps


def batch_key(cfg: TrainConfig) -> str:
    """Configs with the same key can train side by side in one batch: everything but
    the per-run settings (seeds, oracle, error rate, heuristic and its thresholds)
    and what the domain lets differ (automata: the use case)."""
    raw = raw_scenario(cfg)
    shared = {
        "scenario": domain_for(raw.get("kind")).batch_key(raw),
        "learner": dataclasses.asdict(config_of(cfg)),
        "loop": cfg.loop,
        "schedule": dataclasses.asdict(cfg.schedule),
        "teacher_gamma": cfg.oracle.gamma,
        "rl": dataclasses.asdict(dataclasses.replace(cfg.heuristic.rl_config(), epsilon=0.0)),
    }
    return json.dumps(shared, sort_keys=True, default=str)


def run_batch(cfgs: list[TrainConfig], progress: bool | str = True, output_dir: Path | None = None) -> list[dict[str, Any]]:
    """Train and test several configs sharing a :func:`batch_key` as one batch.

    ``progress``: a progress bar, ``"lines"`` (a line every few epochs, for batches
    running in parallel processes) or False; ``output_dir``: a single job's folder
    (a person's answers are kept there). Returns one metrics dict per config, the
    same as each gives alone."""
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
    if any(c.oracle.name == "human" for c in cfgs):
        from tsc.people import LOG, PersonSettings

        _check(len(cfgs) == 1 and output_dir is not None,
               "oracle=human runs one job at a time, in its own folder (a person answers it, and answers.jsonl keeps "
               "the answers): not in a batch (hydra/launcher=tsc_batched)")
        # what decides which questions come, so that the answers are replayed only into the same run
        run = {**describe(first, scenarios[0].name), "learner": dataclasses.asdict(config_of(first)),
               "gate": dataclasses.asdict(first.heuristic)}
        person = PersonSettings(first.oracle.answers, output_dir / LOG if output_dir else None, first.oracle.sees, run)
    trainer = domain.make_trainer([s for s, group in zip(scenarios, specs) for _ in group], runs, first,
                                  person=person, loop=first.loop)
    label = ("+".join(sorted({s.name for s in scenarios})) if len(cfgs) > 1
             else f"{scenarios[0].name}/{first.oracle.name}/{first.heuristic.name}")
    epochs = first.schedule.epochs
    person = any(c.oracle.name in PEOPLE for c in cfgs)  # a bar would be redrawn through the person's questions
    bar = tqdm(total=epochs, desc=f"{label} ({len(runs)} runs)", disable=progress is not True or person)
    said = [0.0]

    def on_epoch(epoch: int) -> None:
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
    trainer.train(progress=on_epoch, on_step=train_rec)
    check_finite(trainer)
    train_seconds = time.perf_counter() - start
    bar.close()
    if progress and train_seconds >= PROGRESS_EVERY:  # a long training has a long test too
        say(f"[tsc] {label} ({len(runs)} runs): testing")
    results = trainer.test(on_step=test_rec)
    rollouts = {phase: rec.stacked(len(runs)) for phase, rec in (("train", train_rec), ("test", test_rec)) if rec}
    timing = {"time/train_seconds": train_seconds, "time/total_seconds": time.perf_counter() - start,
              "time/batched_runs": len(runs)}
    out, offset = [], 0
    for cfg, scenario, group in zip(cfgs, scenarios, specs):
        mine = slice(offset, offset + len(group))
        offset += len(group)
        metrics = {**summarise(results[mine], cfg), **domain.metrics(results[mine], scenario), **timing,
                   "config": {**describe(cfg, scenario.name), "kind": raw_scenario(cfg).get("kind") or "automata",
                              **domain.describe(scenario)}}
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


def check_finite(trainer) -> None:
    """Refuse to report numbers of learners whose parameters diverged in training."""
    tensors = [*trainer.learner.learned_tensors(), *([trainer.q_table] if trainer.q_table is not None else [])]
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
RUN_ONLY = ("progress", "logger", "force", "output_dir", "num_threads", "env_workers", "checkpoint", "rollouts")
LOCK = ".tsc.lock"
_locks: dict[Path, Any] = {}  # the run folders this process writes, each with its locked file


def job_of(cfg: TrainConfig | dict[str, Any]) -> dict[str, Any]:
    """What decides a job's numbers, as JSON keeps it (``metrics.json``'s ``job``)."""
    config = cfg if isinstance(cfg, dict) else OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    job = {k: v for k, v in config.items() if k not in RUN_ONLY}
    job["learner"] = {k: v for k, v in job["learner"].items() if k != "engine"}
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
    """Log through the TorchRL logger, write ``metrics.json`` atomically, print a line."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    gifs = metrics.pop("_gifs", {})
    rollouts = metrics.pop("_rollouts", None)
    learned = metrics.pop("_checkpoint", None)
    if learned is not None:
        save_checkpoint(cfg, *learned, output_dir)
    if rollouts is not None:
        from tsc.rollouts import save_rollouts

        save_rollouts(output_dir / "rollouts", *rollouts)
    for name, frames in gifs.items():
        if frames:
            write_gif(output_dir / name, frames)
    logger = make_logger(cfg.logger, output_dir)
    if logger is not None:
        for epoch, (f, q) in enumerate(zip(metrics["train/failure_pct_per_epoch"], metrics["train/queries_per_epoch"])):
            logger.log_scalar("train/failure_pct", f, step=epoch)
            logger.log_scalar("train/queries", q, step=epoch)
        for key in ("test/failure_pct", "test/failure_pct_std", "test/queries_per_execution", "test/total_reward",
                    "test/queries_per_200_steps"):
            if key in metrics:
                logger.log_scalar(key, metrics[key], step=cfg.schedule.epochs)
        logger.log_scalar("time/total_seconds", metrics["time/total_seconds"], step=cfg.schedule.epochs)
    write_json_atomic(output_dir / "metrics.json", {**metrics, "job": job_of(cfg)})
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


def save_checkpoint(cfg: TrainConfig, state: dict[str, Any], scenario_name: str, output_dir: Path) -> None:
    """``checkpoint.pt``, with how Hydra composed this job's config when it did."""
    from hydra.core.hydra_config import HydraConfig

    from tsc import checkpoint

    overrides, config_dirs = None, []
    if HydraConfig.initialized():
        hydra = HydraConfig.get()
        overrides = list(hydra.overrides.task)
        config_dirs = [s.path for s in hydra.runtime.config_sources if s.provider == "command-line"]
    config = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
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
