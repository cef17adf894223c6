"""``heuristic=random``, the paper's "Random" baseline: a uniformly drawn enabled
action at every step, no learning, no queries."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.gates import GateConfig
from tsc.gates.none import NoneGate


@dataclass
class RandomConfig(GateConfig):
    """Random: the control acts uniformly at random and learns nothing."""

    name: str = "random"


class RandomGate(NoneGate):
    """No Oracle's gate (it never asks), on runs that act at random and learn nothing."""

    name = "random"
    schema = RandomConfig
    label = "Random"
    learns = False
    uniform = True


GATE = RandomGate()
