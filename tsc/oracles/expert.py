"""``oracle=expert``: knows only the black box; answers the actions it accepts now
(myopic: it may name an action the control cannot execute)."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.oracles import TableOracle, TrustConfig


@dataclass
class ExpertConfig(TrustConfig):
    """The expert: the actions the black box accepts in its current state."""

    name: str = "expert"


class Expert(TableOracle):
    name = "expert"
    schema = ExpertConfig
    table = "expert"


ORACLE = Expert()
