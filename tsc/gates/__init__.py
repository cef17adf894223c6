"""Gates, the paper's query heuristics (config group ``heuristic``): when the control asks.

A gate is one module that defines ``GATE``, an instance of :class:`Gate`, found by
name like a learner: ``heuristic=<name>`` for a built-in one (:data:`BUILTIN`),
``heuristic=my_package.my_gate`` for one of yours (imported only when you name it).
The declaration holds everything about the gate:

- its ``schema``: the YAML's fields, each declared once with
  :func:`tsc.plugins.per_run` (may differ between the runs of a batch: a threshold)
  or :func:`tsc.plugins.setting` (shared by a batch), with its range and description;
  every schema extends :class:`GateConfig` (``at_test``, ``budget``);
- :meth:`Gate.module`: its reference semantics, a ``TensorDictModule`` over every run
  of a batch that writes the gate's wish to query, ``("gate", "wants")``, and what it
  decided on; the general loop runs it;
- its label and knob for the report and the trade-off curves, and flags (``learns``,
  ``uniform``, ``asks_always``, ``adaptive``, ``baseline``);
- ``native``: whether tsc's native engine implements it. The native module says
  itself which gates and fields it implements (:func:`tsc.native.claims`); a batch
  with a gate it does not claim runs on the general loop, with one line.

:class:`QueryGate` runs the modules of the gates present in a batch, picks each run's
wish by its gate, and applies ``at_test`` and the per-execution budget: the decision
goes to ``("gate", "query")``. :class:`ActionSelector` then writes the executed action.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from omegaconf import MISSING
from torch import nn

from tsc.plugins import Plugin, find_plugin, per_run

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase

BUILTIN = {
    "none": "tsc.gates.none",
    "random": "tsc.gates.random",
    "always": "tsc.gates.always",
    "entropy": "tsc.gates.entropy",
    "util": "tsc.gates.util",
    "rl": "tsc.gates.rl",
    "margin": "tsc.gates.margin",
}


@dataclass
class GateConfig:
    """What every gate's config holds, beside its own fields."""

    name: str = MISSING
    at_test: bool = per_run(False, "query during test too (the paper's Train+Test columns); false: in training only",
                            probe={"values": (False, True)})
    budget: int = per_run(-1, "the most queries per execution (-1: unlimited)", low=-1,
                          probe={"values": (-1, 1)})


@dataclass(frozen=True)
class GateContext:
    """What a batch gives its gates' modules: the run table (each run's fields, read
    where the run uses this gate), the control's discrete states and actions, the
    learner's ``action_weights`` (None: all 1) and the gate's learned state (from
    :meth:`Gate.make_state`, shared by every loop and kept in checkpoints)."""

    table: Any  # tsc.runs.RunTable
    num_states: int | None
    num_actions: int
    action_weights: torch.Tensor | None = None
    state: dict[str, Any] | None = None

    def values(self, name: str) -> torch.Tensor:
        """Each run's value of this gate's per-run field ``name``, ``[R]``."""
        return self.table.values("heuristic", name)


class Gate(Plugin):
    """A gate's declaration (see the module's docstring). Its flags:

    - ``learns``: its runs train the learner (the Random baseline's do not);
    - ``uniform``: its runs act uniformly at random (the Random baseline);
    - ``asks_always``: it asks at every step (a person as the oracle needs a budget);
    - ``adaptive``: whether it asks depends on what the learner knows (Figure 3 plots these);
    - ``baseline``: its report column has no Train / Train+Test (No Oracle, Random);
    - ``knob``: the field the trade-off curves sweep (None: none);
    - ``variants``: configs whose columns differ (weighted util is a column of its own);
    - ``inert``: fields that do not change this gate's numbers (a gate that never asks
      has no use for ``at_test``), skipped by the generated tests."""

    group = "heuristic"
    learns: bool = True
    uniform: bool = False
    asks_always: bool = False
    adaptive: bool = False
    baseline: bool = False
    knob: str | None = None
    variants: tuple[dict[str, Any], ...] = ({},)
    inert: tuple[str, ...] = ()

    def module(self, ctx: GateContext) -> nn.Module:
        """The gate's reference module for every run of a batch: it writes
        ``("gate", "wants")`` (``[R·C]`` bool) and whatever it decided on; it may have
        ``begin(copies, testing)``, ``learn(td, active)`` (after a training step;
        ``active`` marks the runs that use this gate and are still running) and
        ``streams`` (name -> :class:`~tsc.rng.CounterRNG`, reseeded by the loop)."""
        raise NotImplementedError

    def make_state(self, ctx: GateContext) -> dict[str, Any] | None:
        """What the gate learns, kept by the trainer for every loop (None: nothing)."""
        return None

    def learned_tensors(self, state: dict[str, Any]) -> list[torch.Tensor]:
        """The tensors of ``state`` with a leading run dimension (checked for NaN)."""
        return []

    def save_state(self, state: dict[str, Any], runs: slice, states: slice) -> dict[str, Any]:
        """What a checkpoint keeps of the runs ``runs`` (their control states ``states``)."""
        return {}

    def load_state(self, state: dict[str, Any], saved: dict[str, Any]) -> None:
        """Load :meth:`save_state`'s output into a fresh batch's state."""

    def reads_finished_copies(self, ctx: GateContext) -> bool:
        """Whether the gate reads a copy's steps after its episode ended."""
        return False

    def column(self, config: dict[str, Any]) -> str:
        """A job's column in the report (``config``: its ``metrics.json`` config):
        the label, and whether it queried in training only or in test too."""
        if self.baseline:
            return self.label
        return f"{self.label} Train+Test" if config.get("at_test") else f"{self.label} Train"


def gate_for(name: str, trusted: Collection[str] | None = None) -> Gate:
    """The gate named ``name``: a built-in name or a module path defining ``GATE``
    (``trusted``: for a name read from a stored config, the module paths the user named)."""
    return find_plugin("heuristic", name, BUILTIN, "GATE", Gate, trusted)


def builtin_gates() -> list[Gate]:
    return [gate_for(name) for name in BUILTIN]


class QueryGate(nn.Module):
    """The batch's gates: each present gate's module runs on every copy, and a run's
    wish is its own gate's; then ``at_test`` (runs that may query during test) and the
    budget (queries per execution, -1: unlimited) give ``("gate", "query")``."""

    in_keys = [("learner", "action")]
    out_keys = [("gate", "query")]

    def __init__(self, modules: dict[str, nn.Module], kind: torch.Tensor, at_test: torch.Tensor,
                 budget: torch.Tensor):
        """``modules``: by gate name, in the order ``kind`` (each run's) indexes."""
        super().__init__()
        self.names = list(modules)  # a name may be a module path: not an nn.ModuleDict key
        self.gates = torch.nn.ModuleList(modules.values())
        self.kind = kind.long()
        self.at_test = at_test.bool()
        self.budget = budget.long()
        self.begin(1, testing=False)

    def begin(self, copies: int, testing: bool) -> None:
        """A new execution of ``copies`` copies per run: budgets restart."""
        self.used = torch.zeros(len(self.kind) * copies, dtype=torch.long)
        self.kind_copy = self.kind.repeat_interleave(copies)
        self.allowed_copy = self.at_test.repeat_interleave(copies) | (not testing)
        self.budget_copy = self.budget.repeat_interleave(copies)
        for module in self.gates:
            if hasattr(module, "begin"):
                module.begin(copies, testing)

    def module(self, name: str) -> nn.Module:
        """The module of the gate ``name``."""
        return self.gates[self.names.index(name)]

    def uses(self, index: int) -> torch.Tensor:
        """The runs whose gate is the ``index``-th module, ``[R]``."""
        return self.kind == index

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        started = td.get("is_init", None)  # a copy reset alone (TorchRL's partial reset) starts a new budget
        if started is not None:
            self.used = self.used.masked_fill(started.reshape(self.used.shape), 0)
        wants = torch.zeros(td.batch_size, dtype=torch.bool)
        for index, module in enumerate(self.gates):
            module(td)
            wants = torch.where(self.kind_copy == index, td["gate", "wants"], wants)
        within = (self.budget_copy < 0) | (self.used < self.budget_copy)
        query = wants & self.allowed_copy & within
        self.used = self.used + query.long()
        td.set(("gate", "wants"), wants)
        td.set(("gate", "query"), query)
        return td


class PerRunModule(nn.Module):
    """A gate's module with per-run settings (``ctx.values(...)``: one value per run):
    each is kept as given and, as ``<name>_copy``, repeated over the run's copies at
    every :meth:`begin` (a new execution of ``copies`` copies per run)."""

    def __init__(self, **per_run: torch.Tensor):
        super().__init__()
        self.per_run = per_run
        for name, values in per_run.items():
            setattr(self, name, values)
        self.begin(1, False)

    def begin(self, copies: int, testing: bool) -> None:
        for name, values in self.per_run.items():
            setattr(self, f"{name}_copy", values.repeat_interleave(copies))


class ActionSelector(nn.Module):
    """The executed action: the oracle's answer on a query (unless the oracle gave
    none, ``("oracle", "answered")``, or the control declines it, ``("oracle",
    "followed")``), else the learned one; runs flagged ``uniform`` (the Random
    baseline) take a uniform enabled action."""

    in_keys = [("learner", "action"), ("oracle", "action"), ("gate", "query"), "action_mask"]
    out_keys = ["action"]

    def __init__(self, uniform: torch.Tensor, rng):
        super().__init__()
        self.uniform = uniform.bool()
        self.rng = rng
        self.set_copies(1)

    def set_copies(self, copies: int) -> None:
        self.uniform_copy = self.uniform.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        query = td["gate", "query"]
        for key in ("answered", "followed"):  # an oracle may stay silent; a panel's control may decline an answer
            value = td.get(("oracle", key), None)
            query = query if value is None else query & value
        action = torch.where(query, td["oracle", "action"], td["learner", "action"])
        uniform = self.rng.choice(td["action_mask"])
        action = torch.where(self.uniform_copy, uniform, action)
        td.set("action", action)
        return td
