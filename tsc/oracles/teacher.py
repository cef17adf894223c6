"""``oracle=teacher``: knows the whole system; answers the control actions of highest
long-run value on the joint MDP (value iteration, :mod:`tsc.oracles.tables`)."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.oracles import TableOracle, TrustConfig


@dataclass
class TeacherConfig(TrustConfig):
    """The teacher: the actions that maximise the joint system's discounted return."""

    name: str = "teacher"


class Teacher(TableOracle):
    name = "teacher"
    schema = TeacherConfig
    table = "teacher"


ORACLE = Teacher()
