"""``oracle=lazy``: the teacher, silent with probability ``p_silent`` when asked (the
control then acts on its own, and the query still counts)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import torch
from torch import nn

from tsc.oracles import OracleContext, TableOracle, TrustConfig
from tsc.plugins import per_run
from tsc.rng import CounterRNG

if TYPE_CHECKING:  # tensordict is imported by the loops that step TorchRL, never by a declaration
    from tensordict import TensorDictBase


@dataclass
class LazyConfig(TrustConfig):
    """A lazy teacher: when asked, it gives no answer with probability ``p_silent``."""

    name: str = "lazy"
    p_silent: float = per_run(0.5, "probability that the oracle gives no answer when asked (the control acts on its "
                              "own; the query counts)", low=0.0, high=1.0, probe={"values": (0.0, 0.9)})


class Silence(nn.Module):
    """Draws, at every step and for every copy (from its own stream, so the draws do
    not depend on the gate), whether a lazy oracle stays silent: ``("oracle",
    "answered")`` is False where a lazy run's oracle says nothing."""

    in_keys = [("gate", "query")]
    out_keys = [("oracle", "answered")]

    def __init__(self, lazy: torch.Tensor, p_silent: torch.Tensor, seeds: torch.Tensor):
        super().__init__()
        self.lazy, self.p_silent = lazy.bool(), p_silent.float()
        self.streams = {"lazy": CounterRNG(seeds)}
        self.begin(1, "train", 0)

    def begin(self, copies: int, phase: str, execution: int) -> None:
        self.lazy_copy = self.lazy.repeat_interleave(copies)
        self.p_copy = self.p_silent.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        silent = (self.streams["lazy"].uniform() < self.p_copy) & self.lazy_copy
        td.set(("oracle", "answered"), ~silent)
        return td


class Lazy(TableOracle):
    name = "lazy"
    schema = LazyConfig
    table = "teacher"
    native = False  # not in tsc/csrc/fused.cpp: its batches run on the general loop

    def module(self, ctx: OracleContext) -> Silence:
        return Silence(ctx.table.uses("oracle", self.name), ctx.values("p_silent"), ctx.table.seed)


ORACLE = Lazy()
