"""Oracles (config group ``oracle``): who answers when the control asks.

An oracle is one module that defines ``ORACLE``, an instance of :class:`Oracle`,
found by name like a gate: ``oracle=<name>`` for a built-in one (:data:`BUILTIN`),
``oracle=my_package.my_oracle`` for one of yours (imported only when you name it). Its
declaration holds its ``schema`` (fields declared once with
:func:`tsc.plugins.per_run` / :func:`tsc.plugins.setting`), the domain's answer table
it answers from (``table``: one of :data:`tsc.core.TABLES`, what a kind of knowledge
answers; :mod:`tsc.oracles.tables`), whether a panel's trust machinery serves it
(:meth:`Oracle.panel`), its reference module for the general loop when it does more
than answer from its table (:meth:`Oracle.module`: a person, a silent oracle), its
label for the report, and ``native``: whether tsc's native engine implements it.

Every oracle's answer is drawn where its copy's observation is made
(:class:`tsc.envs.oracle.OracleTransform`, the answer of the run's table, erring with
``error_rate``), whether or not the control asks: the gate decides whether the answer
is *used*, so a run's draws do not depend on its gate. An oracle's module, between the
gate and the action selector, may replace the answer, say that none came
(``("oracle", "answered")``) or that the control declines it (``("oracle", "followed")``).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import torch
from omegaconf import MISSING
from torch import nn

from tsc.core import MAX_HORIZON, TABLES
from tsc.plugins import Plugin, find_plugin, per_run, setting

BUILTIN = {
    "teacher": "tsc.oracles.teacher",
    "expert": "tsc.oracles.expert",
    "adversary": "tsc.oracles.adversary",
    "noisy": "tsc.oracles.noisy",
    "lazy": "tsc.oracles.lazy",
    "drifting": "tsc.oracles.drifting",
    "panel": "tsc.oracles.panel",
    "human": "tsc.oracles.human",
}


@dataclass
class OracleConfig:
    """What every oracle's config holds, beside its own fields."""

    name: str = MISSING
    gamma: float = setting(0.9, "discount of the teacher's value iteration on the joint MDP (the teacher's and the "
                           "adversary's answers on automata)", low=0.0, high=1.0, low_open=True, high_open=True)


@dataclass
class TrustConfig(OracleConfig):
    """An oracle that answers from a table, may err, and whose answers the control may
    learn to decline (its trust learned as a panel of one member learns it)."""

    error_rate: float = per_run(0.0, "probability of a wrong answer (a uniformly drawn action outside the answer set)",
                                low=0.0, high=1.0, probe={"values": (0.0, 0.5)})
    decline: bool = per_run(False, "learn trust in the oracle from what follows its answers, and do not follow it "
                            "while trusted below one half (the query still counts)",
                            probe={"values": (False, True), "with": {"error_rate": 0.5}})
    horizon: int = per_run(5, "the steps after a followed answer that judge it: their successes and failures are "
                           "its trust's evidence", low=1, high=MAX_HORIZON,
                           probe={"values": (1, 20), "with": {"decline": True}})
    memory: float = per_run(1.0, "weight of the older evidence at each new judgement (1: nothing forgotten)",
                            low=0.0, high=1.0, low_open=True,
                            probe={"values": (1.0, 0.3), "with": {"decline": True}})


@dataclass(frozen=True)
class PanelSpec:
    """Several oracles and how the control deals with them (one member: a single
    oracle whose trust is learned, e.g. to decline it).

    ``members``: table oracles or ``drifting`` (``drift``: answer as ``first`` for the
    first ``after`` queries to it, then as ``then``). When the gate queries, the
    ``chooser`` picks whom to ask: ``trust`` — the member with the highest trust, plus
    an exploration bonus in training (UCB, weight ``explore``) — or ``uniform``.
    Trust is learned from what happens after following a member: the steps
    succeeded and failed among the ``horizon`` steps from its answer on, added to a
    Beta(1, 1) prior, older evidence weighed by ``memory`` per new judgement; frozen at
    test. With ``decline``, the control does not follow a member whose trust is below
    one half (it acts on its own, and the query still counts)."""

    members: tuple[str, ...]
    chooser: str = "trust"
    horizon: int = 5
    decline: bool = False
    memory: float = 1.0
    explore: float = 1.0
    drift: tuple[str, str, int] = ("teacher", "adversary", 300)

    def tables(self) -> list[tuple[int, int, int]]:
        """Per member: (its first table, its table after the drift, queries before it; -1: never)."""
        first, then, after = self.drift
        return [(TABLES.index(first), TABLES.index(then), after) if m == "drifting" else (TABLES.index(m), TABLES.index(m), -1)
                for m in self.members]


@dataclass(frozen=True)
class OracleContext:
    """What a batch gives its oracles' modules: the run table, the names of actions
    and states (a person's screen), and a person's settings
    (:class:`tsc.people.PersonSettings`, None where no person answers)."""

    table: Any  # tsc.runs.RunTable
    names: dict[str, list[str]]
    person: Any = None

    def values(self, name: str) -> torch.Tensor:
        """Each run's value of this oracle's per-run field ``name``, ``[R]``."""
        return self.table.values("oracle", name)


class Oracle(Plugin):
    """An oracle's declaration (see the module's docstring). ``table``: the answer
    table of :data:`tsc.core.TABLES` it answers from; ``person``: a person answers (a
    run of its own, never in a batch, never native)."""

    group = "oracle"
    table: str = "teacher"
    person: bool = False

    def answer_table(self, cfg: Any) -> int:
        """The index in :data:`tsc.core.TABLES` of the table a run's answers come from
        (a panel's: its first member's, never read: the panel answers)."""
        panel = self.panel(cfg)
        return panel.tables()[0][0] if panel is not None else TABLES.index(self.table)

    def panel(self, cfg: Any):
        """The panel whose trust machinery serves this run (:class:`PanelSpec`),
        or None: a table oracle that declines gets one of one member."""
        if not getattr(cfg, "decline", False):
            return None
        return PanelSpec((self.table,), horizon=cfg.horizon, decline=True, memory=cfg.memory)

    def module(self, ctx: OracleContext) -> nn.Module | None:
        """The oracle's module between the gate and the action selector for every run
        of a batch (None: its table's answer is all it gives). It may have
        ``begin(copies, phase, execution)`` and ``streams`` (name -> CounterRNG)."""
        return None

    def label(self, cfg: Any) -> str:
        """The oracle as the report's rows name it (``adversary declining``)."""
        return self.name + (" declining" if getattr(cfg, "decline", False) else "")

    def reads_finished_copies(self) -> bool:
        """Whether the oracle reads a copy's steps after its episode ended (a person is asked about it)."""
        return False


class TableOracle(Oracle):
    """An oracle that answers from one of the domain's tables (teacher, expert,
    adversary, noisy): everything it does is declared by its schema and ``table``."""

    native = True
    version = 2  # 2: a copy whose episode ended counts no query towards its trust


def oracle_for(name: str, trusted: Collection[str] | None = None) -> Oracle:
    """The oracle named ``name``: a built-in name or a module path defining ``ORACLE``
    (``trusted``: for a name read from a stored config, the module paths the user named)."""
    return find_plugin("oracle", name, BUILTIN, "ORACLE", Oracle, trusted)


def builtin_oracles() -> list[Oracle]:
    return [oracle_for(name) for name in BUILTIN]
