"""``heuristic=entropy`` (the paper's §IV-A): ask when the answer is worth more
information than ``beta``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import torch

from tsc.gates import Gate, GateConfig, GateContext, PerRunModule
from tsc.plugins import per_run

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class EntropyConfig(GateConfig):
    """Entropy: ask iff the information gain of the oracle's answer exceeds ``beta``."""

    name: str = "entropy"
    beta: float = per_run(0.25, "ask iff the information gain IG(s) = H(s) - H(s|q), in bits, exceeds beta",
                          low=0.0, high=1.0, probe={"values": (0.05, 0.9)})


def entropy_bits(p: torch.Tensor) -> torch.Tensor:
    return -(p * torch.log2(p.clamp_min(1e-30))).sum(-1)


class EntropyQuery(PerRunModule):
    """Query iff IG(s) = H(s) - H(s|q) > beta (log base 2).

    H(s) is the entropy of the learner's action distribution. H(s|q) = Σ_o p(s,o)
    H(a|o) over every answer o of the alphabet, with p(s,o) the network's softmax
    estimate: an answer the control can execute fixes its action (H = 0), one it
    cannot leaves it a uniform draw from its enabled set (H = log2 |en_C(s)|).
    """

    in_keys = [("learner", "probs"), ("learner", "output"), "action_mask"]
    out_keys = [("gate", "wants"), ("gate", "info_gain")]

    def __init__(self, beta: torch.Tensor):
        super().__init__(beta=beta.float())

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        mask = td["action_mask"]
        h_now = entropy_bits(td["learner", "probs"])
        h_unexecutable = torch.log2(mask.sum(-1).float())
        h_query = (td["learner", "output"] * (~mask)).sum(-1) * h_unexecutable
        gain = h_now - h_query
        td.set(("gate", "info_gain"), gain)
        td.set(("gate", "wants"), gain > self.beta_copy)
        return td


class EntropyGate(Gate):
    name = "entropy"
    schema = EntropyConfig
    label = "Entropy"
    adaptive = True
    probe_context = {"beta": 0.05}  # it asks often enough for at_test and budget to matter
    knob = "beta"
    native = True

    def module(self, ctx: GateContext) -> EntropyQuery:
        return EntropyQuery(ctx.values("beta"))


GATE = EntropyGate()
