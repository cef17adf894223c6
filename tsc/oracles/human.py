"""``oracle=human``: a person answers in the terminal, asked only when the gate
queries (:mod:`tsc.people`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from tsc.core import ConfigError
from tsc.oracles import Oracle, OracleConfig, OracleContext
from tsc.plugins import setting


@dataclass
class HumanConfig(OracleConfig):
    """A person: shown what this oracle may know (``sees``), answering in the terminal or from a file."""

    name: str = "human"
    sees: str = setting("all", "all: the person sees the black box's state too, as the teacher knows it; control: "
                        "only what the control sees", choices=("all", "control"))
    answers: Optional[str] = setting(None, "a file of answers, one per line, instead of the terminal (a pipe on "
                                     "stdin works too)")


class Human(Oracle):
    name = "human"
    schema = HumanConfig
    person = True

    def check(self, cfg: HumanConfig) -> None:
        super().check(cfg)
        from tsc.files import not_a_file

        problem = cfg.answers and not_a_file(cfg.answers)
        if problem:
            raise ConfigError(f"oracle.answers={cfg.answers}: {problem}; name a file of answers, one per line")

    def module(self, ctx: OracleContext):
        from tsc.people import PersonOracle, PersonSettings

        table = ctx.table
        return PersonOracle(table.uses("oracle", self.name), table.seed.tolist(), ctx.names,
                            ctx.person or PersonSettings())

    def reads_finished_copies(self) -> bool:
        return True  # the person is asked about every copy the gate queries


ORACLE = Human()
