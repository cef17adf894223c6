"""Runs and the run table: what each run of a batch is trained with.

A *run* is one seed of one configuration: its gate's config and its oracle's config
(each its plug-in's schema). A batch's :class:`RunTable` holds, for every per-run
field any of its gates or oracles declares, a tensor of the runs' values, read by
every loop and encoded for the native engine; no field is named here.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch

from tsc.core import ConfigError
from tsc.gates import Gate, gate_for
from tsc.oracles import Oracle, oracle_for
from tsc.plugins import Field, Plugin

DTYPES = {"float32": torch.float32, "int64": torch.int64, "bool": torch.bool}


def _schema_fields(schema: type) -> set[str]:
    return {f.name for f in dataclasses.fields(schema)}


def _config(plugin: Plugin, value: Any, fields: dict[str, Any], taken: set[str]) -> Any:
    """``value`` if it is a config already, else the plug-in's schema with the
    ``fields`` it has (whose names go to ``taken``)."""
    if not isinstance(value, str):
        return value
    mine = {k: v for k, v in fields.items() if k in _schema_fields(plugin.schema) and k != "name"}
    taken.update(mine)
    return plugin.schema(name=plugin.name, **mine)


class RunSpec:
    """One run: its ``seed``, its gate's config (``gate``, the ``heuristic`` group's)
    and its oracle's config (``oracle``). Built from configs, or from names and fields
    (``RunSpec(3, heuristic="util", beta=0.9, oracle="expert")``: each field goes to
    the schema that has it)."""

    def __init__(self, seed: int, heuristic: Any = "none", oracle: Any = "teacher", **fields: Any):
        self.seed = int(seed)
        self.gate_plugin: Gate = gate_for(heuristic if isinstance(heuristic, str) else heuristic.name)
        self.oracle_plugin: Oracle = oracle_for(oracle if isinstance(oracle, str) else oracle.name)
        both = _schema_fields(self.gate_plugin.schema) & _schema_fields(self.oracle_plugin.schema) & set(fields)
        if both - {"name"}:
            raise ConfigError(f"{sorted(both)}: fields of both the gate and the oracle; pass their configs instead")
        taken: set[str] = set()
        self.gate = _config(self.gate_plugin, heuristic, fields, taken)
        self.oracle = _config(self.oracle_plugin, oracle, fields, taken)
        unknown = set(fields) - taken
        if unknown:
            raise ConfigError(f"{sorted(unknown)}: not fields of heuristic={self.heuristic} or oracle={self.oracle_name}")

    @property
    def heuristic(self) -> str:
        """The gate's name."""
        return self.gate_plugin.name

    @property
    def oracle_name(self) -> str:
        return self.oracle_plugin.name

    def config(self, group: str) -> Any:
        return self.gate if group == "heuristic" else self.oracle

    def plugin(self, group: str) -> Plugin:
        return self.gate_plugin if group == "heuristic" else self.oracle_plugin

    def __repr__(self) -> str:
        return f"RunSpec(seed={self.seed}, heuristic={self.gate!r}, oracle={self.oracle!r})"


class RunTable:
    """The per-run settings of a batch as tensors, built once and read by every loop.

    ``gates`` / ``oracles``: the plug-ins present, by name, in order of first use;
    ``gate_index`` / ``oracle_index`` (``[R]``): each run's, in that order."""

    def __init__(self, runs: list[RunSpec]):
        self.runs = runs
        self.seed = torch.tensor([r.seed for r in runs], dtype=torch.int64)
        self.gates: dict[str, Gate] = {}
        self.oracles: dict[str, Oracle] = {}
        for r in runs:
            self.gates.setdefault(r.heuristic, r.gate_plugin)
            self.oracles.setdefault(r.oracle_name, r.oracle_plugin)
        self.gate_index = torch.tensor([list(self.gates).index(r.heuristic) for r in runs], dtype=torch.long)
        self.oracle_index = torch.tensor([list(self.oracles).index(r.oracle_name) for r in runs], dtype=torch.long)
        self.learns = torch.tensor([r.gate_plugin.learns for r in runs])  # the Random baseline's runs do not
        self.uniform = torch.tensor([r.gate_plugin.uniform for r in runs])  # ... and act uniformly at random

    def plugins(self, group: str) -> dict[str, Plugin]:
        return self.gates if group == "heuristic" else self.oracles

    def uses(self, group: str, name: str) -> torch.Tensor:
        """The runs whose gate (``group`` ``heuristic``) or oracle is ``name``, ``[R]`` bool."""
        return torch.tensor([r.plugin(group).name == name for r in self.runs])

    def field(self, group: str, name: str) -> Field | None:
        """The declaration of a per-run field of the group's plug-ins present (None: none declares it)."""
        found = [f for p in self.plugins(group).values() for f in p.run_fields if f.name == name]
        kinds = {f.kind for f in found}
        if len(kinds) > 1:
            raise ConfigError(f"{group}.{name} is declared as {sorted(kinds)} by different plug-ins of one batch")
        return found[0] if found else None

    def values(self, group: str, name: str, dtype: str | None = None) -> torch.Tensor:
        """Each run's value of the per-run field ``group.name`` (a choice: its index),
        ``[R]``; 0 for the runs whose plug-in does not declare it. ``dtype``: for a
        field no plug-in present declares (all 0)."""
        declared = self.field(group, name)
        if declared is None and dtype is None:
            raise KeyError(f"no {group} of this batch declares the per-run field '{name}'")
        values = []
        for r in self.runs:
            own = next((f for f in r.plugin(group).run_fields if f.name == name), None)
            values.append(own.encode(getattr(r.config(group), name)) if own is not None else 0)
        return torch.tensor(values, dtype=DTYPES[dtype or declared.dtype])

    @property
    def at_test(self) -> torch.Tensor:
        return self.values("heuristic", "at_test")

    @property
    def budget(self) -> torch.Tensor:
        return self.values("heuristic", "budget")

    def per_copy(self, values: torch.Tensor, copies: int) -> torch.Tensor:
        """Per-run values repeated for each of the ``copies`` copies of every run."""
        return values.repeat_interleave(copies)
