"""A person as the oracle (``oracle=human``): asked only when the gate queries.

At each query the terminal shows what this oracle may know — the control state, the
black box's state (``oracle.sees=all``, as the teacher knows the whole system;
``oracle.sees=control`` hides it), the actions the control can execute, the
learner's probabilities and why the gate asks — and the person answers with the
action's name or its number. The screen is drawn with ``rich``; answers can also
come from a pipe (stdin) or a file (``oracle.answers=<file>``, one per line).

Every answer, with the seconds the person took, is appended to ``answers.jsonl`` in
the run folder as it comes, and goes into the rollouts (``("oracle", "action")``,
``("oracle", "latency")``). A run started again in the same folder replays the saved
answers first (the run is deterministic, so the same questions come in the same
order) and asks only the new ones: a session can be stopped and resumed.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

LOG = "answers.jsonl"


class AnswerError(RuntimeError):
    """The answers stopped, or do not belong to this run."""


@dataclass
class PersonSettings:
    """Where the answers come from and go: ``answers`` (a file) or the terminal;
    ``log``: the run folder's answers.jsonl; ``sees``: what the person is shown."""

    answers: str | None = None
    log: Path | None = None
    sees: str = "all"


class Terminal:
    """Asks a person (rich), or reads a pipe when stdin is not a terminal."""

    def __init__(self):
        from rich.console import Console

        self.console = Console(stderr=True)

    def ask(self, screen, choices: list[str]) -> str:
        from rich.prompt import Prompt

        self.console.print(screen)
        try:
            return Prompt.ask("answer", choices=choices, console=self.console)
        except EOFError:
            raise AnswerError("the answers on stdin ran out; answer in a terminal, or give more lines "
                              "(the run can be resumed: its answers so far are in answers.jsonl)") from None


class AnswerFile:
    """Answers from a file, one per line (an action's name or number)."""

    def __init__(self, path: str):
        file = Path(path)
        if not file.is_file():
            raise AnswerError(f"oracle.answers={path}: no such file")
        self.path = path
        self.lines = [line.strip() for line in file.read_text().splitlines() if line.strip()]

    def ask(self, screen, choices: list[str]) -> str:
        if not self.lines:
            raise AnswerError(f"oracle.answers={self.path} ran out of answers; add lines (the run resumes from "
                              "answers.jsonl)")
        return self.lines.pop(0)


class PersonOracle(TensorDictModuleBase):
    """Between the gate and the action selector: for every copy of a run whose
    oracle is the person and whose gate queried, asks, and writes the answer to
    ``("oracle", "action")`` (-1 where the person was not asked) and the seconds it
    took to ``("oracle", "latency")``."""

    in_keys = [("gate", "query"), "control_state", "action_mask", ("learner", "probs")]
    out_keys = [("oracle", "action"), ("oracle", "latency")]

    def __init__(self, human: torch.Tensor, seeds: list[int], names: dict[str, list[str]], settings: PersonSettings):
        super().__init__()
        self.human = human.bool()
        self.seeds = seeds
        self.names = names
        self.settings = settings
        self.source = AnswerFile(settings.answers) if settings.answers else Terminal()
        self.replay = self._saved() if settings.log else []
        self.asked = 0
        self.begin(1, "train", 0)

    def _saved(self) -> list[dict]:
        path = self.settings.log
        if not path.is_file():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def begin(self, copies: int, phase: str, execution: int) -> None:
        self.copies, self.phase, self.execution, self.step = copies, phase, execution, 0
        self.human_copy = self.human.repeat_interleave(copies)

    def _screen(self, td: TensorDictBase, i: int):
        from rich.panel import Panel
        from rich.table import Table

        actions = self.names["actions"]
        run, copy = divmod(i, self.copies)
        grid = Table.grid(padding=(0, 2))
        state = int(td["control_state"][i])
        grid.add_row("control state", self._name("control_states", state))
        if self.settings.sees == "all":
            grid.add_row("black box state", self._name("black_box_states", int(td["black_box", "state"][i])))
        mask = td["action_mask"][i]
        grid.add_row("the control can execute", ", ".join(a for a, ok in zip(actions, mask.tolist()) if ok))
        probs = td["learner", "probs"][i].tolist()
        grid.add_row("the learner", "  ".join(f"{a} {p:.2f}" for a, p in zip(actions, probs) if p > 0))
        grid.add_row("why the gate asks", self._why(td, i))
        title = (f"query {self.asked + 1} · run {run} (seed {self.seeds[run]}) · {self.phase}, execution "
                 f"{self.execution}, step {self.step}" + (f", copy {copy}" if self.copies > 1 else ""))
        return Panel(grid, title=title, expand=False)

    def _name(self, kind: str, index: int) -> str:
        names = self.names.get(kind) or []
        return names[index] if 0 <= index < len(names) else str(index)

    @staticmethod
    def _why(td: TensorDictBase, i: int) -> str:
        gate = td["gate"]
        if "info_gain" in gate.keys():
            return f"information gain {float(gate['info_gain'][i]):.3f} bits"
        if "confidence" in gate.keys():
            return f"confidence in the learned action {float(gate['confidence'][i]):.3f}"
        if "q_values" in gate.keys():
            learned, query = gate["q_values"][i].tolist()
            return f"Q(learned) = {learned:.1f}, Q(query) = {query:.1f}"
        return "it always asks"

    def _answer(self, td: TensorDictBase, i: int) -> tuple[int, float]:
        actions = self.names["actions"]
        run, copy = divmod(i, self.copies)
        where = {"run": run, "copy": copy, "phase": self.phase, "execution": self.execution, "step": self.step}
        if self.replay:
            saved = self.replay.pop(0)
            if {k: saved.get(k) for k in where} != where:
                raise AnswerError(f"{self.settings.log} does not belong to this run: its next answer was given at "
                                  f"{ {k: saved.get(k) for k in where} }, this run asks at {where}; use a new run "
                                  "folder (or delete the file)")
            return actions.index(saved["answer"]), saved["latency"]
        choices = [a for a, ok in zip(actions, td["action_mask"][i].tolist()) if ok]
        numbers = {str(k + 1): a for k, a in enumerate(actions)}
        start = time.perf_counter()
        while True:
            reply = self.source.ask(self._screen(td, i), choices + [k for k, a in numbers.items() if a in choices])
            reply = numbers.get(reply, reply)
            if reply in actions:
                break
            print(f"[tsc] '{reply}' is not an action; answer one of {actions} (or its number)", file=sys.stderr)
        latency = time.perf_counter() - start
        if self.settings.log is not None:
            with open(self.settings.log, "a") as fh:
                fh.write(json.dumps({**where, "answer": reply, "latency": latency}) + "\n")
                fh.flush()
        return actions.index(reply), latency

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        ask = td["gate", "query"] & self.human_copy
        answer = torch.where(self.human_copy, -1, td["oracle", "action"])
        latency = torch.zeros(td.batch_size)
        for i in ask.nonzero().flatten().tolist():
            answer[i], latency[i] = self._answer(td, i)
            self.asked += 1
        td.set(("oracle", "action"), answer)
        td.set(("oracle", "latency"), latency)
        self.step += 1
        return td
