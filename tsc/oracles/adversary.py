"""``oracle=adversary``: misleads on purpose; answers the executable action of lowest
teacher value (in a restriction domain, every action the teacher does not answer)."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.oracles import TableOracle, TrustConfig


@dataclass
class AdversaryConfig(TrustConfig):
    """The adversary: the actions of lowest value (``decline: true`` lets the control learn to stop following it)."""

    name: str = "adversary"


class Adversary(TableOracle):
    name = "adversary"
    schema = AdversaryConfig
    table = "adversary"


ORACLE = Adversary()
