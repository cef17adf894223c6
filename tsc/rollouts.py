"""Saving a run's rollouts as memory-mapped TensorDicts for step-by-step inspection.

``rollouts=test`` keeps every step of the test (shape ``[seeds, executions, steps]``),
``rollouts=all`` also the training steps (``[seeds, steps]``, with their ``epoch``
and ``execution`` indices). Load one with ``TensorDict.load_memmap(folder)`` or
:func:`load_rollouts`; ``notebooks/inspect_rollouts.ipynb`` shows how to read it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase

from tsc.files import make_folder, write_json_atomic


class RolloutRecorder:
    """Collects the per-step tensordicts of one phase and stacks them over time."""

    def __init__(self):
        self.steps: list[TensorDictBase] = []
        self.keys = None

    def __call__(self, td: TensorDictBase) -> None:
        # an execution's first step has the fewest keys (no previous reward): keep those
        if self.keys is None:
            self.keys = list(td.keys(True, True))
        self.steps.append(td.select(*self.keys).detach().clone())

    def stacked(self, runs: int) -> TensorDict | None:
        """``[runs, copies, T]`` (copies dropped when 1)."""
        if not self.steps:
            return None
        td = torch.stack(self.steps, dim=-1)  # [R*C, T]
        copies = td.shape[0] // runs
        td = td.reshape(runs, copies, td.shape[-1])
        return td.squeeze(1) if copies == 1 else td


def save_rollouts(folder: Path, rollouts: dict[str, TensorDict], names: dict) -> None:
    """Write each phase's rollout under ``folder/<phase>`` and the state/action names."""
    make_folder(folder)
    for phase, td in rollouts.items():
        td.memmap(folder / phase)
    write_json_atomic(folder / "names.json", names)


def load_rollouts(run_folder: str | Path) -> tuple[dict[str, TensorDict], dict]:
    """The rollouts saved in a run folder and the names of states and actions."""
    folder = Path(run_folder) / "rollouts"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder} does not exist: run with rollouts=test (or all) to save rollouts")
    phases = {p.name: TensorDict.load_memmap(p) for p in sorted(folder.iterdir()) if p.is_dir()}
    return phases, json.loads((folder / "names.json").read_text())


def step_table(rollout: TensorDict, names: dict, seed: int = 0, execution: int | None = 0, steps: int | None = None):
    """A per-step table (pandas) of one seed's execution: what the control saw, the
    black box's hidden state, the learner's probabilities, the oracle's answer, the
    gate's decision and why, the action taken and whether the step failed."""
    import pandas as pd

    td = rollout[seed] if execution is None else rollout[seed, execution]
    td = td[:steps] if steps else td
    actions = names["actions"]

    def name(values, table):  # -1: none (a person not asked)
        return ["–" if int(v) < 0 else table[int(v)] if table else int(v) for v in values]

    frame = {
        "control_state": name(td["control_state"], names.get("control_states")),
        "black_box_state (hidden)": name(td["black_box", "state"], names.get("black_box_states")),
        "learner_probs": [" ".join(f"{actions[i]}:{p:.2f}" for i, p in enumerate(row)) for row in td["learner", "probs"].tolist()],
        "learned": name(td["learner", "action"], actions),
        "oracle": name(td["oracle", "action"], actions),
        "query": td["gate", "query"].tolist(),
    }
    gate = td["gate"]
    if "info_gain" in gate.keys():
        frame["why: info_gain"] = [round(v, 3) for v in gate["info_gain"].tolist()]
    if "confidence" in gate.keys():
        frame["why: confidence"] = [round(v, 3) for v in gate["confidence"].tolist()]
    if "q_values" in gate.keys():
        frame["why: Q(learned, query)"] = [tuple(round(x, 2) for x in q) for q in gate["q_values"].tolist()]
    frame["action"] = name(td["action"], actions)
    frame["failure"] = td["next", "failure"].tolist()
    return pd.DataFrame(frame)
