"""Checkpoints: a run's trained control, kept to be re-tested (``tsc.evaluate``),
flown with (``tsc.play``) or handed to a person.

``<run folder>/checkpoint.pt`` holds plain containers and tensors only (read with
``torch.load(..., weights_only=True)``):

- ``format`` ("tsc-checkpoint") and ``version`` (this module's :data:`VERSION`);
- ``config``: the run's composed config; ``overrides`` and ``config_dirs``: how Hydra
  composed it (``None`` for a run made without Hydra); ``scenario_name``;
- ``learner``: every seed's parameters (its own input rows); ``gates``: what each
  gate learned, by gate (the RL gate's ``q_table`` over the run's control states, or
  its DQN's Q-network ``dqn``). Version 1 kept the RL gate's at the top level
  (``q_table``, ``dqn``); it is read as the same.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from tsc.core import ConfigError
from tsc.files import write_atomic

FORMAT = "tsc-checkpoint"
VERSION = 2
NAME = "checkpoint.pt"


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
    write_atomic(path, lambda tmp: torch.save(data, tmp))


def load(run_folder: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint of a run folder, checked; every failure says what is wrong."""
    folder = Path(run_folder)
    path = folder / NAME if folder.is_dir() else folder
    if not folder.exists():
        raise CheckpointError(f"{folder} does not exist: pass a run folder (it holds metrics.json and {NAME})")
    if not path.is_file():
        raise CheckpointError(f"no {NAME} in {folder}: the run was made with checkpoint=false (or before checkpoints "
                              "existed); re-run it with checkpoint=true")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - torch raises several kinds for a damaged file
        # torch's own text advises loading with weights_only=False, which would run any code the file holds
        what = ("truncated or corrupt, or holds objects other than tensors and plain containers"
                if path.stat().st_size else "empty")
        raise CheckpointError(f"{path} is not a checkpoint tsc can read safely: it is {what}; re-run the training "
                              "to write it again") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a tsc checkpoint (no '{FORMAT}' format mark)")
    if data.get("version", 0) > VERSION:
        raise CheckpointError(f"{path} has format version {data['version']}, newer than this tsc reads ({VERSION}); "
                              "upgrade tsc")
    for key in ("config", "learner"):
        if key not in data:
            raise CheckpointError(f"{path} lacks '{key}': it is damaged; re-run the training")
    if data.get("version", 0) < 2:  # the RL gate's state at the top level
        rl = {k: data.pop(k) for k in ("q_table", "dqn") if data.get(k) is not None}
        data["gates"] = {"rl": rl} if rl else {}
    return data


def restore(trainer, data: dict[str, Any]) -> None:
    """Load a checkpoint's learned state into a fresh trainer of the same job."""
    try:
        trainer.learner.load_run_state(data["learner"])
    except (ValueError, KeyError, IndexError) as err:
        raise CheckpointError(f"{err}: keep the run's learner settings, scenario and num_seeds") from None
    for name, state in trainer.gate_state.items():
        try:
            trainer.table.gates[name].load_state(state, (data.get("gates") or {}).get(name) or {})
        except ConfigError as err:
            raise CheckpointError(str(err)) from None
