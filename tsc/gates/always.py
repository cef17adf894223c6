"""``heuristic=always``: ask at every step (the paper's "Always Train" and, with
``at_test``, "Always Train+Test"); ``budget`` caps the queries per execution."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import torch
from torch import nn

from tsc.gates import Gate, GateConfig, GateContext

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class AlwaysConfig(GateConfig):
    """Always: the control asks at every step (up to its budget)."""

    name: str = "always"


class AlwaysQuery(nn.Module):
    """Asks at every step."""

    in_keys = [("learner", "action")]
    out_keys = [("gate", "wants")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("gate", "wants"), torch.ones(td.batch_size, dtype=torch.bool))
        return td


class AlwaysGate(Gate):
    name = "always"
    schema = AlwaysConfig
    label = "Always"
    asks_always = True
    native = True

    def module(self, ctx: GateContext) -> AlwaysQuery:
        return AlwaysQuery()


GATE = AlwaysGate()
