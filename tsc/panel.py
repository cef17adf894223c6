"""A panel of oracles with trust learned online (the general loop's; the fused engine
computes the same in ``tsc/csrc/fused.cpp``).

The gate decides *whether* to ask; :class:`PanelOracle` decides *whom* and whether to
follow the answer (:class:`tsc.oracles.PanelSpec`). Trust in a member is learned from
what happens after the control follows it, over a horizon: myopic success is the trap
(on Strategy the expert's answers succeed at once and lead into the trap, the
teacher's fail once and then never), so a followed answer is judged by the steps
that succeeded and failed among the ``horizon`` steps from it on (the rest of the
execution if it ends sooner). The members' trust values and the member asked go into
the rollouts (``("oracle", "trust")``, ``("oracle", "member")``) and ``metrics.json``.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tsc.core import MAX_MEMBERS, PanelSpec, trust_means
from tsc.rng import CounterRNG


class PanelOracle(TensorDictModuleBase):
    """Between the gate and the action selector, for the runs whose oracle is a panel
    (``panels[r]`` is None for the others): at every step it picks a member and
    draws its answer (from its own stream, for every copy, so the draws do not depend
    on the gate); where the gate queried it writes the answer, the member and whether
    the control follows it. ``trust`` ``[runs, MAX_MEMBERS, 2]`` and ``asked``
    ``[runs, MAX_MEMBERS]`` are the trainer's, updated in place in training."""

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
        self.followed_member: list[int] = []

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
            if not self.testing:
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
