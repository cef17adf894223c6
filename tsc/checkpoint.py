"""Checkpoints: a run's trained control, kept to be re-tested (``tsc.evaluate``),
flown with (``tsc.play``) or handed to a person.

``<run folder>/checkpoint.pt`` holds plain containers and tensors only (read with
``torch.load(..., weights_only=True)``):

- ``format`` ("tsc-checkpoint") and ``version`` (this module's :data:`VERSION`);
- ``config``: the run's composed config (plain values, every interpolation resolved);
  ``scenario_name``; ``overrides`` and ``config_dirs``: how Hydra composed it (``None``
  for a run made without Hydra), kept for the record and never acted on;
- ``learner``: every seed's parameters (its own input rows); ``gates``: what each
  gate learned, by gate (the RL gate's ``q_table`` over the run's control states, or
  its DQN's Q-network ``dqn``). Version 1 kept the RL gate's at the top level
  (``q_table``, ``dqn``); it is read as the same.

A checkpoint can come from someone else: :func:`load` checks it against this layout
(types, a row per seed, finite numbers, no ``${...}`` that a config reader would
resolve) and :func:`restore` against the tensors the run's learner and gates hold,
so what does not fit is refused in one line before it is used.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import Any

import torch

from tsc.core import ConfigError
from tsc.files import FileError, read_bytes, write_atomic

FORMAT = "tsc-checkpoint"
VERSION = 2
NAME = "checkpoint.pt"
KEYS = ("format", "version", "tsc", "config", "scenario_name", "overrides", "config_dirs", "learner", "gates")
CONFIG_KEYS = {"scenario": dict, "learner": dict, "oracle": dict, "heuristic": dict, "schedule": dict, "seed": int,
               "num_seeds": int}


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with what to do about it."""


def state_of(trainer, mine: slice) -> dict[str, Any]:
    """What the runs ``mine`` of a batch learned, in the layout of the job alone."""
    layout = trainer.learner.layout
    gates = {}
    if layout.num_states is not None:
        offset, states = layout.offsets[mine.start], layout.num_states[mine.start]
        for name, state in trainer.gate_state.items():
            gates[name] = trainer.table.gates[name].save_state(state, mine, slice(offset, offset + states))
    return {"learner": trainer.learner.run_state(mine), "gates": gates}


def save(path: Path, state: dict[str, Any], config: dict[str, Any], scenario_name: str,
         overrides: list[str] | None, config_dirs: list[str]) -> None:
    """Write atomically (a temporary file renamed into place)."""
    from tsc import __version__

    data = {"format": FORMAT, "version": VERSION, "tsc": __version__, "config": config,
            "scenario_name": scenario_name, "overrides": overrides, "config_dirs": config_dirs, **state}
    buffer = io.BytesIO()
    torch.save(data, buffer)
    write_atomic(path, buffer.getvalue())


def load(run_folder: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint of a run folder, checked; every failure says what is wrong."""
    folder = Path(run_folder)
    path = folder / NAME if folder.is_dir() else folder
    if not folder.exists():
        raise CheckpointError(f"{folder} does not exist: pass a run folder (it holds metrics.json and {NAME})")
    if not path.exists():
        raise CheckpointError(f"no {NAME} in {folder}: the run was made with checkpoint=false (or before checkpoints "
                              "existed); re-run it with checkpoint=true")
    try:
        content = read_bytes(path)
    except FileError as err:
        raise CheckpointError(str(err)) from None
    try:
        data = torch.load(io.BytesIO(content), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - torch raises several kinds for a damaged file
        # torch's own text advises loading with weights_only=False, which would run any code the file holds
        what = "truncated or corrupt, or holds objects other than tensors and plain containers" if content else "empty"
        raise CheckpointError(f"{path} is not a checkpoint tsc can read safely: it is {what}; re-run the training "
                              "to write it again") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a tsc checkpoint (no '{FORMAT}' format mark)")
    version = data.get("version")
    if not _is_int(version) or version < 1:
        raise CheckpointError(f"{path}: its format version {version!r:.40} is not a whole number >= 1; it is damaged")
    if version > VERSION:
        raise CheckpointError(f"{path} has format version {version}, newer than this tsc reads ({VERSION}); "
                              "upgrade tsc")
    if version < 2:  # the RL gate's state at the top level
        rl = {k: v for k, v in ((k, data.pop(k, None)) for k in ("q_table", "dqn")) if v is not None}
        data["gates"] = {"rl": rl} if rl else {}
    problem = _layout_problem(data)
    if problem:
        raise CheckpointError(f"{path}: {problem}; it is damaged or was edited: re-run the training to write it again")
    return data


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _layout_problem(data: dict[str, Any]) -> str | None:
    """What in ``data`` does not follow the checkpoint's layout, or None."""
    unknown = sorted(str(k) for k in data if k not in KEYS)
    if unknown:
        return (f"'{unknown[0]:.40}' is not part of a version {VERSION} checkpoint (what the gates learned is under "
                "'gates')")
    config = data.get("config")
    if not isinstance(config, dict):
        return f"'config' is {type(config).__name__}, not a mapping" if "config" in data else "it lacks 'config'"
    for key, kind in CONFIG_KEYS.items():
        value = config.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            return f"'config.{key}' is {value!r:.40}, not a {'mapping' if kind is dict else 'whole number'}"
    if config["num_seeds"] < 1:
        return f"'config.num_seeds' is {config['num_seeds']}, not >= 1"
    if not isinstance(config["learner"].get("name"), str):
        return "'config.learner.name' is not a name"
    if not isinstance(config["scenario"].get("kind", ""), str):
        return "'config.scenario.kind' is not a name"
    problem = _plain_problem(config, "config")
    if problem:
        return problem
    if not isinstance(data.get("scenario_name"), str):
        return "'scenario_name' is not a name"
    learner = data.get("learner")
    if not isinstance(learner, dict):
        return f"'learner' is a {type(learner).__name__}, not a mapping of the learner's tensors"
    if not learner:
        return "'learner' holds no parameters"
    gates = data.get("gates")
    if not isinstance(gates, dict) or not all(isinstance(k, str) and isinstance(v, dict) for k, v in gates.items()):
        return "'gates' is not a mapping of each gate's learned tensors"
    learned = [("learner", learner)] + [(f"gates.{g}.{k}", v) for g, saved in gates.items() for k, v in saved.items()]
    for name, tensors in learned:
        problem = _tensors_problem(tensors, name, config["num_seeds"])
        if problem:
            return problem
    return None


def _plain_problem(value, where: str) -> str | None:
    """A stored config holds plain values only, and no ``${...}``: a config reader would
    resolve it (reading the environment, say) where tsc composes the run's config again."""
    if isinstance(value, dict):
        for key, item in value.items():
            problem = (f"'{where}' has the key {key!r:.40}, not a name" if not isinstance(key, str)
                       else _plain_problem(item, f"{where}.{key}"))
            if problem:
                return problem
    elif isinstance(value, list):
        for i, item in enumerate(value):
            problem = _plain_problem(item, f"{where}[{i}]")
            if problem:
                return problem
    elif isinstance(value, str):
        if "${" in value:
            return f"'{where}' holds an interpolation ({value!r:.40}), which tsc never resolves from a stored file"
    elif isinstance(value, float):
        if not math.isfinite(value):
            return f"'{where}' is {value}, not a finite number"
    elif value is not None and not isinstance(value, (bool, int)):
        return f"'{where}' is a {type(value).__name__}, not a plain value"
    return None


def _tensors_problem(tensors, name: str, seeds: int) -> str | None:
    """A tensor, or a mapping of names to tensors (None: not stored), each with a row
    per seed and finite numbers."""
    items = tensors.items() if isinstance(tensors, dict) else [("", tensors)]
    for key, tensor in items:
        where = f"{name}.{key}" if key else name
        if not isinstance(tensor, torch.Tensor):
            return f"'{where}' is a {type(tensor).__name__}, not a tensor"
        if tensor.dim() == 0 or tensor.shape[0] != seeds:
            return f"'{where}' has shape {tuple(tensor.shape)}, not a row per seed ({seeds})"
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            return f"'{where}' holds NaN or infinite numbers"
    return None


def restore(trainer, data: dict[str, Any]) -> None:
    """Load a checkpoint's learned state into a fresh trainer of the same job: every
    tensor the job's learner and gates hold, of the same shape, and nothing else."""
    expected = state_of(trainer, slice(0, len(trainer.runs)))
    check_fits(data["learner"], expected["learner"], "learner")
    for gate, tensors in expected["gates"].items():
        saved = (data.get("gates") or {}).get(gate) or {}
        for key, tensor in tensors.items():
            if key in saved:
                check_fits(saved[key], tensor, f"gates.{gate}.{key}")
    try:
        trainer.learner.load_run_state(data["learner"])
    except ValueError as err:  # a learner of one's own may check more
        raise CheckpointError(f"{err}: keep the run's learner settings, scenario and num_seeds") from None
    for name, state in trainer.gate_state.items():
        try:
            trainer.table.gates[name].load_state(state, (data.get("gates") or {}).get(name) or {})
        except ConfigError as err:
            raise CheckpointError(str(err)) from None


def check_fits(stored, expected, name: str) -> None:
    """``stored`` (a tensor or a mapping of tensors) has the names, shapes and dtypes of ``expected``."""
    stored_items = stored if isinstance(stored, dict) else {"": stored}
    expected_items = expected if isinstance(expected, dict) else {"": expected}
    if set(stored_items) != set(expected_items):
        raise CheckpointError(f"the checkpoint's {name} holds {sorted(stored_items)}, this run's "
                              f"{sorted(expected_items)}: keep the run's learner settings, scenario and num_seeds")
    for key, tensor in expected_items.items():
        theirs = stored_items[key]
        if theirs.shape != tensor.shape or theirs.dtype != tensor.dtype:
            where = f"{name}.{key}" if key else name
            raise CheckpointError(f"the checkpoint's {where} is {theirs.dtype} {tuple(theirs.shape)}, this run's "
                                  f"{tensor.dtype} {tuple(tensor.shape)}: keep the run's learner settings, scenario "
                                  "and num_seeds")
