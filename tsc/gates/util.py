"""``heuristic=util`` (the paper's §IV-B): keep the learned action when the learner
is sure enough of it, else ask."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from tsc.gates import Gate, GateConfig, GateContext, PerRunModule
from tsc.plugins import per_run

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class UtilConfig(GateConfig):
    """Util: keep the learned action iff its probability exceeds ``beta``, else ask."""

    name: str = "util"
    beta: float = per_run(0.95, "keep the learned action iff its probability exceeds beta, else ask",
                          low=0.0, high=1.0, probe={"values": (0.5, 0.99)})
    weighted: bool = per_run(False, "ask when the expected cost of the learned action being wrong (the other "
                             "actions' probabilities times their learner.action_weights) is at least 1 - beta; "
                             "with every weight 1 that is util's own rule", probe={"values": (False, True), "with": {"beta": 0.3}})


class UtilQuery(PerRunModule):
    """Keep the learned action iff its probability > beta, else query.

    A run flagged ``weighted`` asks instead when the expected cost of the learned
    action being wrong, ``Σ_{b≠a} p(b)·w(b)`` with ``w`` the learner's
    ``action_weights`` (``[A]``; None: all 1), is at least ``1 - beta``: an action
    whose miss costs 10 times as much makes the control ask at a tenth of the doubt.
    The sum runs over the actions in order, as the native loop's does.
    """

    in_keys = [("learner", "probs"), ("learner", "action")]
    out_keys = [("gate", "wants"), ("gate", "confidence")]

    def __init__(self, beta: torch.Tensor, weighted: torch.Tensor | None = None,
                 action_weights: torch.Tensor | None = None):
        super().__init__(beta=beta.float(),
                         weighted=torch.zeros(len(beta), dtype=torch.bool) if weighted is None else weighted.bool())
        self.action_weights = action_weights

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        probs, learned = td["learner", "probs"], td["learner", "action"]
        confidence = probs.gather(-1, learned.unsqueeze(-1)).squeeze(-1)
        wants = confidence <= self.beta_copy
        if bool(self.weighted_copy.any()):
            risk = torch.zeros_like(confidence)
            for a in range(probs.shape[-1]):
                cost = probs[..., a] if self.action_weights is None else probs[..., a] * self.action_weights[a]
                risk = risk + torch.where(learned == a, torch.zeros_like(cost), cost)
            wants = torch.where(self.weighted_copy, risk >= 1.0 - self.beta_copy, wants)
        td.set(("gate", "confidence"), confidence)
        td.set(("gate", "wants"), wants)
        return td


class UtilGate(Gate):
    name = "util"
    schema = UtilConfig
    label = "Util"
    adaptive = True
    probe_context = {"beta": 0.99}  # it asks often enough for at_test and budget to matter
    knob = "beta"
    native = True
    version = 2  # 2: weighted
    variants = ({}, {"weighted": True})

    def module(self, ctx: GateContext) -> UtilQuery:
        return UtilQuery(ctx.values("beta"), ctx.values("weighted"), ctx.action_weights)

    def column(self, config: dict[str, Any]) -> str:
        """Weighted util is its own column, ``Util-weighted``."""
        column = super().column(config)
        return column.replace("Util", "Util-weighted", 1) if config.get("weighted") else column


GATE = UtilGate()
