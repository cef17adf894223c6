"""``heuristic=none``, the paper's "No Oracle": the control never asks."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import torch
from torch import nn

from tsc.gates import Gate, GateConfig, GateContext

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class NoneConfig(GateConfig):
    """No Oracle: the control acts on its own."""

    name: str = "none"


class NeverQuery(nn.Module):
    """Never asks."""

    in_keys = [("learner", "action")]
    out_keys = [("gate", "wants")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("gate", "wants"), torch.zeros(td.batch_size, dtype=torch.bool))
        return td


class NoneGate(Gate):
    name = "none"
    schema = NoneConfig
    label = "No Oracle"
    baseline = True
    native = True
    inert = ("at_test", "budget")  # it never asks

    def module(self, ctx: GateContext) -> NeverQuery:
        return NeverQuery()


GATE = NoneGate()
