"""A gate of one's own, outside tsc (the docs' "Adding a gate" example): ask the
oracle after a failed step, with probability ``p``. Named on the command line by its
module path, with no tsc file edited:

    python -m tsc.train heuristic=tests.toy_gate heuristic.p=0.5
"""

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tsc.gates import Gate, GateConfig, GateContext
from tsc.plugins import per_run
from tsc.rng import CounterRNG


@dataclass
class AfterFailureConfig(GateConfig):
    """After failure: ask when the last step failed, with probability ``p``."""

    name: str = "tests.toy_gate"
    p: float = per_run(1.0, "probability of asking after a failed step", low=0.0, high=1.0,
                       probe={"values": (1.0, 0.3)})


class AfterFailure(TensorDictModuleBase):
    """Wants to ask where the step before failed, with each run's probability ``p``."""

    in_keys = ["failure"]
    out_keys = [("gate", "wants")]

    def __init__(self, p: torch.Tensor, seeds: torch.Tensor):
        super().__init__()
        self.p = p
        self.streams = {"after_failure": CounterRNG(seeds)}  # reseeded by the loop, per run and execution
        self.begin(1, testing=False)

    def begin(self, copies: int, testing: bool) -> None:
        self.p_copy = self.p.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        draw = self.streams["after_failure"].uniform()  # every step, for every copy: the draws do not depend on the gate
        td.set(("gate", "wants"), td["failure"] & (draw < self.p_copy))
        return td


class AfterFailureGate(Gate):
    name = "tests.toy_gate"
    schema = AfterFailureConfig
    label = "After failure"
    knob = "p"

    def module(self, ctx: GateContext) -> AfterFailure:
        return AfterFailure(ctx.values("p"), ctx.table.seed)


GATE = AfterFailureGate()
