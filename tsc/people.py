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
order) and asks only the new ones: a session can be stopped and resumed. The file's
first line records the run the answers belong to (:attr:`PersonSettings.run`); a run
that differs is refused. Every answer, typed, piped, read from a file or replayed,
must be an action the control can execute in that state. A run that cannot go on
raises :class:`AnswerError`, whose one line says where it stopped and how to resume.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tsc.core import AnswerError, AnswersInterrupted
from tsc.files import FileError, append_record, excerpt, not_a_file, read_bytes, read_text, truncate

__all__ = ["AnswerError", "AnswersInterrupted", "PersonOracle", "PersonSettings"]

LOG = "answers.jsonl"
WHERE = ("run", "copy", "phase", "execution", "step")  # what a saved answer was given at


@dataclass
class PersonSettings:
    """Where the answers come from and go: ``answers`` (a file) or the terminal;
    ``log``: the run folder's answers.jsonl; ``sees``: what the person is shown;
    ``run``: what decides which questions come (the scenario, the heuristic and its
    thresholds, the schedule, ...), recorded with the answers so that they are
    replayed only into the same run (with the seeds and ``sees``)."""

    answers: str | None = None
    log: Path | None = None
    sees: str = "all"
    run: dict[str, Any] = field(default_factory=dict)


def _plain(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples as lists, other objects as text)."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def _first_difference(stored: Any, mine: Any, name: str = "") -> str | None:
    """The dotted name of the first field where two JSON values differ, or None."""
    if isinstance(stored, dict) and isinstance(mine, dict):
        for key in sorted(set(stored) | set(mine)):
            differs = _first_difference(stored.get(key), mine.get(key), f"{name}.{key}" if name else key)
            if differs:
                return differs
        return None
    return None if stored == mine else name


def _field(value: Any, name: str) -> Any:
    """The field at a dotted name (None where there is none)."""
    for key in name.split("."):
        value = value.get(key) if isinstance(value, dict) else None
    return value


class Terminal:
    """Asks a person (rich), or reads a pipe when stdin is not a terminal."""

    def __init__(self):
        from rich.console import Console

        self.console = Console(stderr=True)
        self.where = "the terminal" if sys.stdin.isatty() else "stdin"

    def ask(self, screen, choices: list[str]) -> str:
        from rich.prompt import Prompt
        from rich.text import Text

        self.console.print(screen)
        try:  # the answer is checked by the oracle, as every source's is
            return Prompt.ask(Text(f"answer [{'/'.join(choices)}]"), console=self.console).strip()
        except EOFError:
            self.console.print()  # the prompt's line ends before the message
            raise AnswerError(f"the answers on {self.where} ran out (answer in a terminal, or give more lines)") from None


class AnswerFile:
    """Answers from a file, one per line (an action's name or number)."""

    def __init__(self, path: str):
        problem = not_a_file(path)
        if problem:
            raise AnswerError(f"oracle.answers={path}: {problem}; name a file of answers, one per line")
        try:
            text = read_text(path)
        except (OSError, UnicodeDecodeError) as err:
            raise AnswerError(f"oracle.answers={path}: cannot be read as text ({err})") from None
        self.path = path
        self.lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
        self.where = f"oracle.answers={path}"

    def ask(self, screen, choices: list[str]) -> str:
        if not self.lines:
            raise AnswerError(f"oracle.answers={self.path} ran out of answers (add lines)")
        n, reply = self.lines.pop(0)
        self.where = f"oracle.answers={self.path}, line {n}"
        return reply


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
        self.identity = _plain({"seeds": list(seeds), "sees": settings.sees, **settings.run})
        self.replay = self._saved() if settings.log else []
        self.saved = len(self.replay)
        self.source = AnswerFile(settings.answers) if settings.answers else Terminal()
        self.asked = 0
        self.begin(1, "train", 0)

    def _saved(self) -> list[tuple[int, dict]]:
        """The answers saved in the log, ``(line, answer)``, once they are known to belong to this run."""
        path = self.settings.log
        if not os.path.lexists(path):
            return []
        entries = self._read(path)
        if not entries:
            return []
        (n, header), answers = entries[0], entries[1:]
        if not isinstance(header, dict) or set(header) != {"run"} or not isinstance(header["run"], dict):
            raise AnswerError(f"{path}, line {n}: records no run these answers belong to (an older tsc's file, or "
                              "not tsc's); use a new run folder (hydra.run.dir), or delete the file to answer again")
        differs = _first_difference(header["run"], self.identity)
        if differs:
            raise AnswerError(f"{path} holds the answers of another run: its {differs} is "
                              f"{_field(header['run'], differs)!r}, this run's is {_field(self.identity, differs)!r}; "
                              "use a new run folder (hydra.run.dir), or delete the file to answer again")
        for n, entry in answers:
            if not (isinstance(entry, dict) and all(k in entry for k in (*WHERE, "answer", "latency"))
                    and isinstance(entry["answer"], str) and isinstance(entry["latency"], (int, float))
                    and entry["latency"] >= 0):
                raise AnswerError(f"{path}, line {n}: not a saved answer (it needs {', '.join(WHERE)}, an answer "
                                  "and its latency in seconds); restore the line, or delete the file to answer again")
        return answers

    @staticmethod
    def _read(path: Path) -> list[tuple[int, Any]]:
        """The log's lines as JSON; a torn last line (a crash while it was written:
        never acted on) is dropped from the file, a torn line before it is an error."""
        try:
            data = read_bytes(path)
        except FileError as err:
            raise AnswerError(f"{err}") from None
        lines = data.split(b"\n")
        entries, end = [], 0
        for n, line in enumerate(lines, 1):
            start, end = end, end + len(line) + 1
            if not line.strip():
                continue
            try:
                entries.append((n, json.loads(line)))
            except ValueError:
                if any(rest.strip() for rest in lines[n:]):
                    raise AnswerError(f"{path}, line {n}: not JSON (torn or edited); restore the line, or delete the "
                                      "file to answer again") from None
                logging.getLogger("tsc").warning(f"[tsc] {path}: dropped its torn last line {n} (a stop while it was "
                                                 "written; that question is asked again)")
                truncate(path, start)
        return entries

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

    def _executable(self, reply: str, td: TensorDictBase, i: int) -> str | None:
        """The action ``reply`` names (by name or number) if the control can execute it in state ``i``, else None:
        the one check for every source of answers."""
        actions = self.names["actions"]
        name = {str(k + 1): a for k, a in enumerate(actions)}.get(reply, reply)
        return name if name in actions and bool(td["action_mask"][i][actions.index(name)]) else None

    def _replayed(self, td: TensorDictBase, i: int, where: dict) -> tuple[str, float]:
        n, saved = self.replay.pop(0)
        path = self.settings.log
        if {k: saved[k] for k in WHERE} != where:
            raise AnswerError(f"{path}, line {n}: this answer was given at {({k: saved[k] for k in WHERE})}, this run "
                              f"asks at {where}: the file belongs to another run; use a new run folder "
                              "(hydra.run.dir), or delete the file to answer again")
        action = self._executable(saved["answer"], td, i)
        if action is None:
            raise AnswerError(f"{path}, line {n}: the saved answer {excerpt(saved['answer'])} is not an action the "
                              f"control can execute in control state {self._name('control_states', int(td['control_state'][i]))}"
                              "; restore the line, or delete the file to answer again")
        return action, saved["latency"]

    def _asked(self, td: TensorDictBase, i: int) -> str:
        """The person's answer, asked again until it is one the control can execute."""
        actions = self.names["actions"]
        choices = [a for a, ok in zip(actions, td["action_mask"][i].tolist()) if ok]
        choices += [str(actions.index(a) + 1) for a in choices]
        while True:
            reply = self.source.ask(self._screen(td, i), choices)
            action = self._executable(reply, td, i)
            if action is not None:
                return action
            print(f"[tsc] {self.source.where}: {excerpt(reply)} is not an action the control can execute here; answer "
                  f"one of {', '.join(choices)}", file=sys.stderr)

    def _stopped(self) -> str:
        """Where the run stopped and how to resume it."""
        log = self.settings.log
        saved = (f"{self.saved} answers saved in {log}; to resume, run the same command with hydra.run.dir={log.parent}"
                 if log is not None else "no run folder keeps the answers")
        return f"stopped at {self.phase}, execution {self.execution}, step {self.step} (query {self.asked + 1}): {saved}"

    def _record(self, entry: dict) -> None:
        """Append the answer to the log, a whole line on disk (the first line says which run the answers belong to)."""
        log = self.settings.log
        if log is None:
            return
        header = "" if os.path.lexists(log) and log.stat().st_size else json.dumps({"run": self.identity}) + "\n"
        try:
            append_record(log, header + json.dumps(entry) + "\n", sync=True)
        except FileError as err:
            raise AnswerError(f"{err}; {self._stopped()}") from None
        self.saved += 1

    def _answer(self, td: TensorDictBase, i: int) -> tuple[int, float]:
        run, copy = divmod(i, self.copies)
        where = {"run": run, "copy": copy, "phase": self.phase, "execution": self.execution, "step": self.step}
        if self.replay:
            action, latency = self._replayed(td, i, where)
        else:
            start = time.perf_counter()
            try:
                action = self._asked(td, i)
            except KeyboardInterrupt:
                raise AnswersInterrupted(f"interrupted (Ctrl-C); {self._stopped()}") from None
            except AnswerError as err:
                raise type(err)(f"{err}; {self._stopped()}") from None
            latency = time.perf_counter() - start
            self._record({**where, "answer": action, "latency": latency})
        return self.names["actions"].index(action), latency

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
