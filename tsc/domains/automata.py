"""The automata domain: a control and a black box as automata under the agreement
protocol; the paper's three use cases are its scenarios."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import torch
from omegaconf import MISSING

from tsc.domains import Domain, Report
from tsc.oracles.tables import answer_tables
from tsc.scenarios import AgreementTables, ScenarioUnion, SharedAutomata, parse_scenario
from tsc.runs import RunSpec
from tsc.trainer import Trainer


@dataclass
class AutomataScenarioConfig:
    """A shared automata scenario (schema in the README): actions and two automata."""

    kind: str = "automata"
    name: str = ""  # defaults to the file's name
    actions: list[str] = MISSING  # the shared action alphabet
    control: Any = MISSING  # the control's automaton: {initial: state, transitions: {state: {action: next state}}}
    black_box: Any = MISSING  # the black box's automaton, in the same form


class AutomataTrainer(Trainer):
    """The automata domain's batch.

    ``scenario`` is one scenario for every run, or a list with one per run: runs of
    different use cases (same action alphabet) then train in one batch over the
    disjoint union of their automata, each run in its own part, with its own input
    layout, so it computes what it computes alone."""

    native_loop = "agreement"

    def __init__(self, scenario: SharedAutomata | list[SharedAutomata], runs: list[RunSpec], schedule=None,
                 learner=None, teacher_gamma: float = 0.9, **kwargs):
        self.initial = None
        run_states = run_offsets = None
        if isinstance(scenario, list):
            parts = list({repr(s): s for s in scenario}.values())  # distinct scenarios, in order
            union = ScenarioUnion.of(parts)
            part = [[repr(p) for p in parts].index(repr(s)) for s in scenario]
            run_states = [len(parts[k].control.states) for k in part]
            run_offsets = [union.control_offset[k] for k in part]
            control, black_box = union.initial_states()
            self.initial = ([control[k] for k in part], [black_box[k] for k in part])
            scenario = union.union
        self.scenario = scenario
        self.teacher_gamma = teacher_gamma
        self.tables = AgreementTables.of(scenario)
        self.num_states = len(scenario.control.states)
        self.num_actions = len(scenario.actions)
        super().__init__(runs, schedule, learner, run_states=run_states, run_offsets=run_offsets, **kwargs)

    @cached_property
    def oracle_tables(self) -> torch.Tensor:
        """Every table's answer sets, ``[table, control, black box, action]``."""
        return answer_tables(self.scenario, self.teacher_gamma)

    def initial_states(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Each run's initial control and black-box state (its part of a union)."""
        if self.initial is not None:
            return torch.tensor(self.initial[0]), torch.tensor(self.initial[1])
        s = self.scenario
        n = len(self.runs)
        return (torch.full((n,), s.control.states.index(s.control.initial)),
                torch.full((n,), s.black_box.states.index(s.black_box.initial)))

    def names(self) -> dict[str, list[str]]:
        s = self.scenario
        return {"actions": list(s.actions), "control_states": list(s.control.states),
                "black_box_states": list(s.black_box.states)}

    def make_env(self, copies: int, phase: str = "train"):
        from torchrl.envs import Compose, InitTracker, TransformedEnv

        from tsc.envs.automata import SharedAutomataEnv

        control, black_box = self.initial_states()
        base = SharedAutomataEnv(self.scenario, batch_size=len(self.runs) * copies,
                                 initial_control=control.repeat_interleave(copies),
                                 initial_black_box=black_box.repeat_interleave(copies))
        return TransformedEnv(base, Compose(InitTracker(), self.oracle_transform(copies)))


class AutomataDomain(Domain):
    kind = "automata"
    schema = AutomataScenarioConfig
    # the paper's Table I: its Entropy and Util columns query in training and test (its caption)
    report = Report(name="table1", layout="cells", title="Table I", order=("cases", "strategy", "combination_lock"),
                    columns=("No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train+Test",
                             "Util Train+Test", "RL Train", "RL Train+Test"),
                    paper="table1", paper_columns={"Entropy": "Entropy Train+Test", "Util": "Util Train+Test"},
                    stuck=("combination_lock",))

    def parse(self, raw: dict[str, Any], name: str, where: str) -> SharedAutomata:
        return parse_scenario(raw, name=name, where=where)

    def control_size(self, scenario: SharedAutomata) -> tuple[int, int]:
        return len(scenario.control.states), len(scenario.actions)

    def batch_key(self, raw: dict[str, Any]) -> Any:
        # use cases of one alphabet batch together, over the disjoint union of their automata
        return {"kind": "automata", "actions": list(raw.get("actions") or [])}

    def make_trainer(self, scenarios: list[SharedAutomata], runs: list[RunSpec], cfg, **settings) -> AutomataTrainer:
        distinct = {repr(s) for s in scenarios}
        scenario = scenarios[0] if len(distinct) == 1 else scenarios
        return AutomataTrainer(scenario, runs, cfg.schedule, cfg.learner, teacher_gamma=cfg.oracle.gamma, **settings)


DOMAIN = AutomataDomain()
