"""``heuristic=margin``: ask when the learner hesitates between its two likeliest
actions (a gate beyond the paper's)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import torch

from tsc.gates import Gate, GateConfig, GateContext, PerRunModule
from tsc.plugins import per_run

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class MarginConfig(GateConfig):
    """Margin: ask when the two likeliest enabled actions' probabilities differ by less than ``delta``."""

    name: str = "margin"
    delta: float = per_run(0.2, "ask iff the two likeliest enabled actions' probabilities differ by less than delta",
                           low=0.0, high=1.0, probe={"values": (0.05, 0.9)})


class MarginQuery(PerRunModule):
    """Query iff p(first) - p(second) < delta, over the learner's probabilities
    renormalised on the enabled actions (a state with one enabled action has a margin
    of 1: the control never asks there)."""

    in_keys = [("learner", "probs")]
    out_keys = [("gate", "wants"), ("gate", "margin")]

    def __init__(self, delta: torch.Tensor):
        super().__init__(delta=delta.float())

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        probs = td["learner", "probs"]
        if probs.shape[-1] < 2:  # one action: nothing to hesitate between
            margin = torch.ones(probs.shape[:-1])
        else:
            top = probs.topk(2, dim=-1).values
            margin = top[..., 0] - top[..., 1]
        td.set(("gate", "margin"), margin)
        td.set(("gate", "wants"), margin < self.delta_copy)
        return td


class MarginGate(Gate):
    name = "margin"
    schema = MarginConfig
    label = "Margin"
    adaptive = True
    native = True  # tsc/csrc/fused.cpp: GATES and decide()'s GATE_MARGIN
    probe_context = {"delta": 0.9}  # it asks often enough for at_test and budget to matter
    knob = "delta"

    def module(self, ctx: GateContext) -> MarginQuery:
        return MarginQuery(ctx.values("delta"))


GATE = MarginGate()
