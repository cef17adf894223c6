"""``oracle=noisy``: the teacher, wrong with probability ``error_rate`` (0.2 unless set)."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.oracles import TableOracle, TrustConfig
from tsc.plugins import per_run


@dataclass
class NoisyConfig(TrustConfig):
    """A noisy teacher: its answer is replaced by a wrong one with probability ``error_rate``."""

    name: str = "noisy"
    error_rate: float = per_run(0.2, "probability of a wrong answer (a uniformly drawn action outside the teacher's "
                                "answer set)", low=0.0, high=1.0, probe={"values": (0.2, 0.7)})


class Noisy(TableOracle):
    name = "noisy"
    schema = NoisyConfig
    table = "teacher"


ORACLE = Noisy()
