"""``oracle=panel``: several oracles, with trust learned online (the general loop's
:class:`PanelOracle`; the fused engine computes the same in ``tsc/csrc/fused.cpp``).

The gate decides *whether* to ask; :class:`PanelOracle` decides *whom* and whether to
follow the answer (:class:`PanelSpec`). The same machinery serves a drifting oracle
(:mod:`tsc.oracles.drifting`) and any table oracle whose answers the control may
decline (``oracle.decline``): a panel of one member. Trust in a member is learned from
what happens after the control follows it, over a horizon: myopic success is the trap
(on Strategy the expert's answers succeed at once and lead into the trap, the
teacher's fail once and then never), so a followed answer is judged by the steps
that succeeded and failed among the ``horizon`` steps from it on (the rest of the
execution if it ends sooner). The members' trust values and the member asked go into
the rollouts (``("oracle", "trust")``, ``("oracle", "member")``) and ``metrics.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, List

import torch
from torch import nn

from tsc.core import MAX_MEMBERS, TABLES, ConfigError, trust_means
from tsc.oracles import Oracle, PanelSpec, TrustConfig
from tsc.plugins import per_run
from tsc.rng import CounterRNG

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase

CHOOSERS = ("trust", "uniform")
MEMBERS = TABLES + ("drifting",)  # what a panel can ask: the domain's table oracles, or a drifting one


@dataclass
class DriftConfig(TrustConfig):
    """A drifting oracle's fields (a drifting oracle alone, or a panel's drifting member)."""

    first: str = per_run("teacher", "a drifting oracle answers as this table oracle for its first `after` queries",
                         choices=TABLES, probe={"values": ("teacher", "expert"), "with": {"members": ["drifting"]}})
    then: str = per_run("adversary", "... and as this one after them", choices=TABLES,
                        probe={"values": ("adversary", "teacher"), "with": {"members": ["drifting"], "after": 3}})
    after: int = per_run(300, "the queries a drifting oracle answers before it drifts", low=0,
                         probe={"values": (300, 3), "with": {"members": ["drifting"]}})


@dataclass
class PanelConfig(DriftConfig):
    """A panel: when the gate queries, the chooser picks whom to ask, by learned trust or uniformly."""

    name: str = "panel"
    members: List[str] = per_run(["teacher", "expert"], "the oracles of the panel: table oracles or drifting "
                                 f"(at most {MAX_MEMBERS})", choices=MEMBERS,
                                 probe={"values": (["teacher", "expert"], ["teacher"])})
    chooser: str = per_run("trust", "trust: ask the member of highest learned trust (+ an exploration bonus in "
                           "training); uniform: any member", choices=CHOOSERS, probe={"values": ("trust", "uniform")})
    explore: float = per_run(1.0, "weight of the exploration bonus (UCB) of the trust chooser in training", low=0.0,
                             probe={"values": (1.0, 0.0)})


def members_label(members, cfg) -> str:
    return "+".join(f"drifting({cfg.first}->{cfg.then}@{cfg.after})" if m == "drifting" else m for m in members)


class Panel(Oracle):
    name = "panel"
    schema = PanelConfig
    native = True
    version = 2  # 2: a copy whose episode ended counts no query towards its trust

    def check(self, cfg: PanelConfig) -> None:
        super().check(cfg)
        if not 1 <= len(cfg.members) <= MAX_MEMBERS:
            raise ConfigError(f"oracle.members={list(cfg.members)}: a panel has 1 to {MAX_MEMBERS} members")

    def panel(self, cfg: PanelConfig) -> PanelSpec:
        return PanelSpec(tuple(cfg.members), chooser=cfg.chooser, horizon=cfg.horizon, decline=cfg.decline,
                         memory=cfg.memory, explore=cfg.explore, drift=(cfg.first, cfg.then, cfg.after))

    def label(self, cfg: PanelConfig) -> str:
        return f"panel[{members_label(cfg.members, cfg)}] {cfg.chooser}" + (" declining" if cfg.decline else "")


ORACLE = Panel()


def native_inputs(panels: list[PanelSpec | None]) -> dict[str, torch.Tensor]:
    """The runs' panels as ``tsc/csrc/fused.cpp`` reads them (``panel[r] = 0``: run
    ``r`` has none); the trust and query counts themselves are the trainer's."""
    runs = len(panels)
    out = {"panel": torch.zeros(runs, dtype=torch.uint8), "uniform_chooser": torch.zeros(runs, dtype=torch.uint8),
           "decline": torch.zeros(runs, dtype=torch.uint8), "members": torch.ones(runs, dtype=torch.long),
           "horizon": torch.ones(runs, dtype=torch.long), "memory": torch.ones(runs),
           "explore": torch.zeros(runs)}
    out.update({k: torch.zeros(runs, MAX_MEMBERS, dtype=torch.long) for k in ("member_first", "member_then")})
    out["member_after"] = torch.full((runs, MAX_MEMBERS), -1, dtype=torch.long)
    for r, spec in enumerate(panels):
        if spec is None:
            continue
        out["panel"][r], out["uniform_chooser"][r] = 1, CHOOSERS.index(spec.chooser) == 1
        out["decline"][r], out["members"][r], out["horizon"][r] = spec.decline, len(spec.members), spec.horizon
        out["memory"][r], out["explore"][r] = spec.memory, spec.explore
        for i, (first, then, after) in enumerate(spec.tables()):
            out["member_first"][r, i], out["member_then"][r, i], out["member_after"][r, i] = first, then, after
    return out


class PanelOracle(nn.Module):
    """Between the gate and the action selector, for the runs whose oracle is a panel
    (``panels[r]`` is None for the others): at every step it picks a member and
    draws its answer (from its own stream, for every copy, so the draws do not depend
    on the gate); where the gate queried it writes the answer, the member and whether
    the control follows it. ``trust`` ``[runs, MAX_MEMBERS, 2]`` and ``asked``
    ``[runs, MAX_MEMBERS]`` are the trainer's, updated in place in training, from the
    copies still ``running`` only (the loop says which before each step): a copy whose
    episode ended counts nothing, so a run learns the same alone or in any batch."""

    in_keys = [("gate", "query"), "control_state", ("black_box", "state")]
    out_keys = [("oracle", "action"), ("oracle", "member"), ("oracle", "followed"), ("oracle", "trust")]

    def __init__(self, panels: list[PanelSpec | None], tables: torch.Tensor, error_rate: torch.Tensor,
                 trust: torch.Tensor, asked: torch.Tensor, seeds: torch.Tensor):
        super().__init__()
        self.panels = panels
        self.tables = tables.bool()
        self.error_rate = error_rate.float()
        self.trust, self.asked = trust, asked
        self.rng = CounterRNG(seeds)
        self.members = max(len(p.members) for p in panels if p is not None)
        self.begin(1, testing=False)

    def begin(self, copies: int, testing: bool) -> None:
        self.copies, self.testing = copies, testing
        self.windows: list[list[list[int]]] = [[] for _ in range(len(self.panels) * copies)]  # [member, steps, failures]
        self.running = torch.ones(len(self.panels) * copies, dtype=torch.bool)

    def _choose(self, run: int, drawn: int) -> int:
        """tsc/csrc/fused.cpp choose(): uniform, or the highest trust (+ a UCB bonus in training)."""
        spec = self.panels[run]
        if spec.chooser == "uniform":
            return drawn
        counts = self.trust[run, : len(spec.members)].double()
        judged = counts.sum(-1).tolist()
        total = sum(judged)
        best, best_score = 0, -math.inf
        for i, mean in enumerate(trust_means(self.trust[run, : len(spec.members)]).tolist()):
            score = mean
            if not self.testing:
                score += float(torch.tensor(spec.explore, dtype=torch.float32)) * math.sqrt(
                    2.0 * math.log(1.0 + total) / (1.0 + judged[i]))
            if score > best_score:
                best, best_score = i, score
        return best

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        n = td.batch_size[0]
        mask = torch.zeros(n, MAX_MEMBERS, dtype=torch.bool)
        for i in range(n):
            spec = self.panels[i // self.copies]
            if spec is not None:
                mask[i, : len(spec.members)] = True
        drawn = self.rng.choice(mask)
        table = torch.zeros(n, dtype=torch.long)
        member = torch.full((n,), -1)
        followed = torch.ones(n, dtype=torch.bool)
        for i in range(n):
            run = i // self.copies
            spec = self.panels[run]
            if spec is None:
                continue
            member[i] = self._choose(run, int(drawn[i]))
            first, then, after = spec.tables()[member[i]]
            table[i] = then if 0 <= after <= int(self.asked[run, member[i]]) else first
        available = self.tables[table, td["control_state"], td["black_box", "state"]]
        answer = self.rng.choice(available)  # OracleTransform's draws, from the panel's stream
        wrong = ~available
        errs = (self.rng.uniform() < self.error_rate.repeat_interleave(self.copies)) & wrong.any(-1)
        answer = torch.where(errs, self.rng.choice(wrong), answer)
        query = td["gate", "query"]
        panel_copy = member >= 0
        asked = query & panel_copy
        for i in asked.nonzero().flatten().tolist():
            run = i // self.copies
            spec = self.panels[run]
            followed[i] = not (spec.decline and float(trust_means(self.trust[run, member[i]])) < 0.5)
            if not self.testing and bool(self.running[i]):
                self.asked[run, member[i]] += 1
                if followed[i]:
                    self.windows[i].append([int(member[i]), 0, 0])
        td.set(("oracle", "action"), torch.where(panel_copy, answer, td["oracle", "action"]))
        td.set(("oracle", "member"), torch.where(asked, member, -1))
        td.set(("oracle", "followed"), followed)
        runs = torch.arange(n) // self.copies
        td.set(("oracle", "trust"), trust_means(self.trust[runs, : self.members]).float())
        return td

    def _judge(self, run: int, window: list[int]) -> None:
        member, steps, failures = window
        memory = torch.tensor(self.panels[run].memory, dtype=torch.float32)
        self.trust[run, member, 0] = memory * self.trust[run, member, 0] + float(steps - failures)
        self.trust[run, member, 1] = memory * self.trust[run, member, 1] + float(failures)

    def observe(self, failure: torch.Tensor, alive: torch.Tensor) -> None:
        """A training step's outcomes: every open window sees it; the full ones close."""
        for i, (failed, live) in enumerate(zip(failure.tolist(), alive.tolist())):
            run = i // self.copies
            if not live or self.panels[run] is None:
                continue
            for window in self.windows[i]:
                window[1] += 1
                window[2] += int(failed)
            while self.windows[i] and self.windows[i][0][1] >= self.panels[run].horizon:
                self._judge(run, self.windows[i].pop(0))

    def end(self) -> None:
        """An execution's end: the open windows are judged on the steps they saw."""
        for i, windows in enumerate(self.windows):
            for window in windows:
                self._judge(i // self.copies, window)
            windows.clear()
