"""The fused engine (``learner.engine=fused``, the default): native code from
``tsc/csrc/fused.cpp``, built at install time.

Two levels, both computing what the Python engines compute (tests/test_fused.py):

- :class:`FusedLearner`: the learner of :class:`~tsc.learner.RNNLearner`, one
  native call per step for the forward pass and one for the SGD step (a backward
  sweep through the execution so far with each step's own weights, the reference
  engine's semantics). Any loop written in Python uses it: Lunar Lander, gates or
  oracles without a native counterpart.
- :class:`FusedAutomataLoop`: for the automata domain, the whole loop — learner
  forward, gate, env step, oracle, learner and Q-table updates — runs natively,
  one run per task, with no per-step Python. It covers the built-in table oracles
  and gates (none, random, always, entropy, util, tabular rl); anything else (a
  gate or oracle written in Python, rollout recording) runs on the general loop,
  chosen automatically with one line saying so.

Without the native module (no C++ compiler at install), ``learner.engine=fused``
falls back to ``forward`` with one warning.
"""

from __future__ import annotations

import logging

import torch

from tsc.learner import LearnerConfig, RNNLearner
from tsc.rng import stream_id

log = logging.getLogger("tsc")

ABI_VERSION = 1
STREAMS = ("learner", "env", "oracle", "random", "rl")  # the order fused.cpp reads them in

try:
    from tsc import _fused as native
except ImportError as err:  # built without a compiler
    native = None
    MISSING = f"the native module tsc._fused is not built ({err}); install a C++ compiler and reinstall (pip install -e .)"
else:
    MISSING = None
    if getattr(native, "ABI_VERSION", None) != ABI_VERSION:
        native = None
        MISSING = "the native module tsc._fused was built from another version of tsc; rebuild it: pip install -e ."

_warned = False


def available() -> bool:
    """Whether the native module is importable; warns once per process if not."""
    global _warned
    if native is None and not _warned:
        log.warning(f"[tsc] learner.engine=fused: {MISSING}; using learner.engine=forward instead")
        _warned = True
    return native is not None


def _addr(t: torch.Tensor) -> int:
    assert t.is_contiguous(), "fused engine buffers must be contiguous"
    return t.data_ptr()


def _learner_args(cfg: LearnerConfig, params: dict[str, torch.Tensor], num_actions: int) -> dict:
    return {
        "hidden_size": cfg.hidden_size, "num_actions": num_actions, "num_inputs": params["w_input"].shape[1],
        "lr": float(cfg.lr), "clip_norm": float(cfg.clip_norm), "forget_bias": float(cfg.forget_bias),
        "lookahead": cfg.lookahead, "history": int(cfg.grad_mode == "history"),
        "probs_loss": int(cfg.loss_input == "probs"), "failure_sign": int(cfg.failure_sign),
        **{name: _addr(params[name]) for name in ("w_input", "w_hidden", "bias", "w_out", "b_out")},
    }


class FusedLearner(RNNLearner):
    """:class:`RNNLearner` stepped by the native module (``grad_mode`` history or
    truncated): the same parameters, the same random draws, the same updates up
    to float rounding. Its per-step records live in buffers allocated once and
    grown when an execution is longer than any before."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.record_size = native.record_size(self.cfg.hidden_size, self.num_actions)
        self.records = torch.zeros(0)
        self.int_records = torch.zeros(0, dtype=torch.int32)

    def begin(self, copies: int, keys: torch.Tensor | None = None, train: bool = True) -> None:
        super().begin(copies, keys, train)
        self.delta = None
        self.t = 0

    def _reserve(self, steps: int) -> None:
        """Record buffers for ``steps`` steps, keeping the steps recorded so far."""
        n = self.num_runs * self.copies
        same = self.records.dim() == 3 and self.records.shape[0] == n
        if same and self.records.shape[1] >= steps:
            return
        old = self.records.shape[1] if same else 0
        capacity = max(steps, 2 * old, 32)
        records = torch.zeros(n, capacity, self.record_size)
        ints = torch.zeros(n, capacity, 3, dtype=torch.int32)
        if same:
            records[:, :old] = self.records
            ints[:, :old] = self.int_records
        self.records, self.int_records = records, ints

    def _args(self) -> dict:
        train = self.train_mode
        return {**_learner_args(self.cfg, self.params, self.num_actions), "runs": self.num_runs,
                "copies": self.copies, "max_steps": self.records.shape[1] if train else 0,
                "h": _addr(self.h), "c": _addr(self.c), "t": self.t,
                "records": _addr(self.records) if train else None,
                "int_records": _addr(self.int_records) if train else None}

    def forward(self, control_state, last_action, failure, action_mask, is_init):
        rows = self.input_index(control_state, last_action).reshape(-1).contiguous()
        sign = torch.where(failure & self.cfg.failure_sign, -1.0, 1.0).masked_fill(is_init.reshape(failure.shape), 0.0)
        n = rows.numel()
        probs, output = torch.empty(n, self.num_actions), torch.empty(n, self.num_actions)
        action = torch.empty(n, dtype=torch.long)
        if self.train_mode:
            self._reserve(self.t + 1)
        buffers = {"rows": rows, "sign": sign.reshape(-1).contiguous(), "u": self.rng.uniform().contiguous(),
                   "mask": action_mask.reshape(n, self.num_actions).contiguous().view(torch.uint8),
                   "probs_out": probs, "output_out": output, "action_out": action}
        native.learner_forward({**self._args(), **{k: _addr(v) for k, v in buffers.items()}})
        self.rows = rows
        self.t += 1
        return probs, output, action

    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor, active: torch.Tensor) -> None:
        buffers = {"rows": self.rows, "chosen": chosen.reshape(-1).long().contiguous(),
                   "failure": failure.reshape(-1).to(torch.uint8).contiguous(),
                   "active": active.reshape(-1).to(torch.uint8).contiguous()}
        native.learner_learn({**self._args(), "t": self.t - 1, **{k: _addr(v) for k, v in buffers.items()}})


def _stream_ids(phase: str) -> list[int]:
    return [stream_id(f"{phase}/{name}") for name in STREAMS]


NATIVE_HEURISTICS = ("none", "random", "always", "entropy", "util", "rl")  # tsc.config.HEURISTICS' indices


class FusedAutomataLoop:
    """The automata trainer's training and test loops in one native call per
    epoch (and one for the test). Reads the scenario's tables, the oracles' answer
    tables and the runs' settings off the trainer, and updates the learner's
    parameters and the RL gate's Q-table in place."""

    def __init__(self, trainer):
        from tsc.config import HEURISTICS

        self.trainer = trainer
        tables, runs, learner = trainer.tables, trainer.runs, trainer.learner
        control, black_box = trainer.initial_states()
        cfg = trainer.rl_config
        self.keep = {  # the tensors whose addresses the native calls read
            "control_next": tables.control_next, "black_box_next": tables.black_box_next,
            "control_enabled": tables.control_enabled, "black_box_enabled": tables.black_box_enabled,
            "control_count": tables.control_count.float(), "black_box_count": tables.black_box_count.float(),
            "control_mask": tables.control_mask.to(torch.uint8),
            "oracle_tables": trainer.oracle_tables.to(torch.uint8),
            "seed": trainer.seeds,
            "heuristic": torch.tensor([HEURISTICS.index(r.heuristic) for r in runs]),
            "oracle_table": trainer.oracle_kinds(),
            "budget": torch.tensor([r.budget for r in runs]),
            "num_states": learner.run_states.long(), "offset": learner.run_offset.long(),
            "initial_control": control.long(), "initial_black_box": black_box.long(),
            "at_test": torch.tensor([r.at_test for r in runs], dtype=torch.uint8),
            "learns": trainer.learns.to(torch.uint8), "uniform": trainer.uniform.to(torch.uint8),
            "beta": torch.tensor([r.beta for r in runs], dtype=torch.float32),
            "error_rate": torch.tensor([r.error_rate for r in runs], dtype=torch.float32),
            "epsilon": torch.tensor([r.epsilon for r in runs], dtype=torch.float32),
            "query_cost": torch.tensor([r.query_cost for r in runs], dtype=torch.float32),
        }
        self.keep = {k: v.contiguous() for k, v in self.keep.items()}
        self.static = {
            **{k: _addr(v) for k, v in self.keep.items()},
            "runs": len(runs), "control_states": tables.control_next.shape[0],
            "black_box_states": tables.black_box_next.shape[0],
            "rl_alpha": float(cfg.alpha), "rl_gamma": float(cfg.gamma), "reward_success": float(cfg.reward_success),
            "reward_failure": float(cfg.reward_failure), "reward_streak": float(cfg.reward_streak),
            "streak_length": cfg.streak_length,
        }

    def _args(self) -> dict:
        t = self.trainer
        learner = t.learner
        return {**self.static, **_learner_args(learner.cfg, learner.params, learner.num_actions),
                "q_table": _addr(t.q_table) if t.q_table is not None else None,
                "threads": torch.get_num_threads()}

    def train(self, progress=None, on_step=None):
        from tsc.trainer import RunResult

        trainer = self.trainer
        schedule = trainer.schedule
        results = trainer.train_results = [RunResult() for _ in trainer.runs]
        lengths = torch.tensor(trainer.train_lengths(), dtype=torch.long)
        index = 0
        for epoch in range(schedule.epochs):
            ids = torch.tensor([_stream_ids(f"train/{index + e}") for e in range(len(lengths))], dtype=torch.long)
            index += len(lengths)
            counts = torch.zeros(len(trainer.runs), 3, dtype=torch.long)
            native.train_executions({**self._args(), "count": len(lengths), "lengths": _addr(lengths),
                                     "stream_ids": _addr(ids), "counts_out": _addr(counts)})
            for result, (failures, queries, steps) in zip(results, counts.tolist()):
                result.train_failure_pct_per_epoch.append(100.0 * failures / max(steps, 1))
                result.train_queries_per_epoch.append(float(queries))
                result.train_steps_per_epoch.append(float(steps))
            if progress is not None:
                progress(epoch)
        return results

    def test(self, on_step=None):
        from tsc.trainer import Execution

        trainer = self.trainer
        copies, steps = trainer.test_size()
        counts = torch.zeros(len(trainer.runs) * copies, 3, dtype=torch.long)
        ids = torch.tensor(_stream_ids("test"), dtype=torch.long)
        native.test_executions({**self._args(), "copies": copies, "steps": steps, "stream_ids": _addr(ids),
                                "counts_out": _addr(counts)})
        failures, queries, taken = counts.unbind(-1)
        none = torch.zeros_like(failures, dtype=torch.bool)
        trainer.summarise_test(Execution(failures, queries, taken, (taken - failures).float(), none, none), copies)
        return trainer.train_results


def unsupported(trainer, on_step) -> str | None:
    """Why this automata batch cannot run in the fused loop (None: it can)."""
    if not available():
        return "without its native module"
    if on_step is not None:
        return "with a per-step callback (rollouts=test|all)"
    for name in {r.heuristic for r in trainer.runs} - set(NATIVE_HEURISTICS):
        return f"heuristic '{name}'"
    if trainer.rl_config.variant != "tabular" and any(r.heuristic == "rl" for r in trainer.runs):
        return f"heuristic.variant={trainer.rl_config.variant}"
    if trainer.learner.cfg.grad_mode not in ("history", "truncated"):
        return f"learner.grad_mode={trainer.learner.cfg.grad_mode}"
    if trainer.num_actions > 16 or trainer.learner.cfg.hidden_size > 64:
        return "more than 16 actions or a hidden size above 64"
    return None


def automata_loop(trainer, on_step=None) -> FusedAutomataLoop | None:
    """The fused loop for an automata batch with ``learner.engine=fused``, or
    None (saying why, once) when it runs on the general loop."""
    if trainer.learner.cfg.engine != "fused":
        return None
    reason = unsupported(trainer, on_step)
    if reason is not None:
        if reason not in _said:
            log.info(f"[tsc] the fused loop cannot run {reason}: this batch runs on the general loop")
            _said.add(reason)
        return None
    return FusedAutomataLoop(trainer)


_said: set[str] = set()
