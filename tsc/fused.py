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

ABI_VERSION = 2
STREAMS = ("learner", "env", "oracle", "random", "rl", "panel")  # the order fused.cpp reads them in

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


def _panels(trainer) -> dict[str, torch.Tensor]:
    """The runs' panels (tsc.oracles.PanelSpec) as fused.cpp reads them; the trust
    and query counts themselves are the trainer's (``_args``)."""
    from tsc.oracles import CHOOSERS, MAX_MEMBERS

    runs = len(trainer.runs)
    out = {"panel": torch.zeros(runs, dtype=torch.uint8), "uniform_chooser": torch.zeros(runs, dtype=torch.uint8),
           "decline": torch.zeros(runs, dtype=torch.uint8), "members": torch.ones(runs, dtype=torch.long),
           "horizon": torch.ones(runs, dtype=torch.long), "memory": torch.ones(runs),
           "explore": torch.zeros(runs)}
    out.update({k: torch.zeros(runs, MAX_MEMBERS, dtype=torch.long) for k in ("member_first", "member_then")})
    out["member_after"] = torch.full((runs, MAX_MEMBERS), -1, dtype=torch.long)
    if trainer.trust is None:  # read only where panel[r] is set
        out.update(trust=torch.zeros(runs, MAX_MEMBERS, 2), asked=torch.zeros(runs, MAX_MEMBERS, dtype=torch.long))
    for r, spec in enumerate(trainer.panels):
        if spec is None:
            continue
        out["panel"][r], out["uniform_chooser"][r] = 1, CHOOSERS.index(spec.chooser) == 1
        out["decline"][r], out["members"][r], out["horizon"][r] = spec.decline, len(spec.members), spec.horizon
        out["memory"][r], out["explore"][r] = spec.memory, spec.explore
        for i, (first, then, after) in enumerate(spec.tables()):
            out["member_first"][r, i], out["member_then"][r, i], out["member_after"][r, i] = first, then, after
    return out


def _stream_ids(phase: str) -> list[int]:
    return [stream_id(f"{phase}/{name}") for name in STREAMS]


NATIVE_HEURISTICS = ("none", "random", "always", "entropy", "util", "rl")  # tsc.config.HEURISTICS' indices


class _FusedRuns:
    """The native arguments every fused loop shares: the runs' settings, the
    oracles' answer tables, the learner's parameters and the RL gate's Q-table
    (updated in place)."""

    def __init__(self, trainer, extra: dict[str, torch.Tensor]):
        from tsc.config import HEURISTICS

        self.trainer = trainer
        runs, learner, cfg = trainer.runs, trainer.learner, trainer.rl_config
        tables = trainer.oracle_tables  # [oracle, control state, black-box state, action]
        keep = {
            "oracle_tables": tables.to(torch.uint8),
            "seed": trainer.seeds,
            "heuristic": torch.tensor([HEURISTICS.index(r.heuristic) for r in runs]),
            "oracle_table": trainer.oracle_kinds(),
            "budget": torch.tensor([r.budget for r in runs]),
            "num_states": learner.run_states.long(), "offset": learner.run_offset.long(),
            "at_test": torch.tensor([r.at_test for r in runs], dtype=torch.uint8),
            "learns": trainer.learns.to(torch.uint8), "uniform": trainer.uniform.to(torch.uint8),
            "beta": torch.tensor([r.beta for r in runs], dtype=torch.float32),
            "error_rate": torch.tensor([r.error_rate for r in runs], dtype=torch.float32),
            "epsilon": torch.tensor([r.epsilon for r in runs], dtype=torch.float32),
            "query_cost": torch.tensor([r.query_cost for r in runs], dtype=torch.float32),
            **_panels(trainer),
            **extra,
        }
        self.keep = {k: v.contiguous() for k, v in keep.items()}  # the tensors whose addresses the calls read
        self.static = {
            **{k: _addr(v) for k, v in self.keep.items()},
            "runs": len(runs), "control_states": tables.shape[1], "black_box_states": tables.shape[2],
            "rl_alpha": float(cfg.alpha), "rl_gamma": float(cfg.gamma), "reward_success": float(cfg.reward_success),
            "reward_failure": float(cfg.reward_failure), "reward_streak": float(cfg.reward_streak),
            "streak_length": cfg.streak_length,
        }

    def _args(self) -> dict:
        t = self.trainer
        learned = {"trust": t.trust, "asked": t.asked} if t.trust is not None else {}
        return {**self.static, **_learner_args(t.learner.cfg, t.learner.params, t.learner.num_actions),
                **{k: _addr(v) for k, v in learned.items()},
                "q_table": _addr(t.q_table) if t.q_table is not None else None, "threads": torch.get_num_threads()}

    def _results(self):
        from tsc.trainer import RunResult

        results = self.trainer.train_results = [RunResult() for _ in self.trainer.runs]
        return results


class FusedAutomataLoop(_FusedRuns):
    """The automata trainer's training and test loops, all native: one call per
    epoch (and one for the test), one run per task, runs in parallel threads."""

    def __init__(self, trainer):
        tables = trainer.tables
        control, black_box = trainer.initial_states()
        super().__init__(trainer, {
            "control_next": tables.control_next, "black_box_next": tables.black_box_next,
            "control_enabled": tables.control_enabled, "black_box_enabled": tables.black_box_enabled,
            "control_count": tables.control_count.float(), "black_box_count": tables.black_box_count.float(),
            "control_mask": tables.control_mask.to(torch.uint8),
            "initial_control": control.long(), "initial_black_box": black_box.long(),
        })

    def train(self, progress=None, on_step=None):
        trainer = self.trainer
        results = self._results()
        lengths = torch.tensor(trainer.train_lengths(), dtype=torch.long)
        index = 0
        for epoch in range(trainer.schedule.epochs):
            ids = torch.tensor([_stream_ids(f"train/{index + e}") for e in range(len(lengths))], dtype=torch.long)
            index += len(lengths)
            counts = torch.zeros(len(trainer.runs), 3, dtype=torch.long)
            native.train_executions({**self._args(), "count": len(lengths), "lengths": _addr(lengths),
                                     "stream_ids": _addr(ids), "counts_out": _addr(counts)})
            trainer.end_epoch(results, *counts.T.tolist())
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


class FusedStepLoop(_FusedRuns):
    """Native policy and updates for a domain whose env steps in Python (Lunar
    Lander): each step is one native call for the learner, the oracle's answer,
    the gate and the action, the domain's plain env step (``trainer.plain_env``:
    tensors in, tensors out, no TensorDicts), and one native call for the learner's
    and the RL gate's updates."""

    def __init__(self, trainer):
        super().__init__(trainer, {})
        self.copy_size = native.copy_size()
        self.record_size = native.record_size(trainer.learner.cfg.hidden_size, trainer.learner.num_actions)

    def execute(self, env, steps: int, copies: int, phase: str, train: bool):
        from tsc.trainer import Execution, stream

        t = self.trainer
        n = len(t.runs) * copies
        env.set_stream_keys(stream(t.seeds, f"{phase}/env", copies))
        buffers = {"copy_states": torch.zeros(n * self.copy_size, dtype=torch.uint8),
                   "records": torch.zeros(n, steps, self.record_size) if train else None,
                   "int_records": torch.zeros(n, steps, 3, dtype=torch.int32) if train else None}
        base = {**self._args(), "copies": copies, "max_steps": steps,
                **{k: _addr(v) if v is not None else None for k, v in buffers.items()}}
        ids = torch.tensor(_stream_ids(phase), dtype=torch.long)
        native.copies_begin({**base, "stream_ids": _addr(ids)})
        seen = env.reset()
        last = torch.zeros(n, dtype=torch.long)
        failure = torch.zeros(n, dtype=torch.uint8)
        count = {k: torch.zeros(n, dtype=torch.long) for k in ("failures", "queries", "steps")}
        reward = torch.zeros(n)
        alive = torch.ones(n, dtype=torch.bool)
        terminated = torch.zeros(n, dtype=torch.bool)
        landed = torch.zeros(n, dtype=torch.bool)
        for _ in range(steps):
            decision = {k: torch.empty(n, dtype=torch.long)
                        for k in ("action", "learned", "answer", "rl_choice", "row", "member")}
            decision["query"] = torch.empty(n, dtype=torch.uint8)
            decision["followed"] = torch.empty(n, dtype=torch.uint8)
            inputs = {"control_state": seen["control_state"], "black_box_state": seen["black_box_state"],
                      "last_action": last, "failure": failure, "mask": seen["mask"].to(torch.uint8)}
            inputs = {k: v.contiguous() for k, v in inputs.items()}
            native.policy_step({**base, "train": int(train), **{k: _addr(v) for k, v in inputs.items()},
                                **{f"{k}_out": _addr(v) for k, v in decision.items()}})
            step = env.step(decision["action"])
            failed = step["failure"].to(torch.uint8).contiguous()
            if train:
                update = {"recorded": step["recorded"].contiguous(), "next_state": step["control_state"].contiguous(),
                          "failure": failed, "alive": alive.to(torch.uint8), "row": decision["row"],
                          "rl_choice": decision["rl_choice"], "query": decision["query"],
                          "member": decision["member"], "followed": decision["followed"],
                          "control_state": inputs["control_state"]}
                native.update_step({**base, **{k: _addr(v) for k, v in update.items()}})
            count["failures"] += (step["failure"] & alive).long()
            count["queries"] += (decision["query"].bool() & alive).long()
            count["steps"] += alive.long()
            reward += step["reward"] * alive
            terminated |= alive & step["terminated"]
            landed |= alive & step["landed"]
            alive &= ~step["done"]
            if not alive.any():
                break
            seen, last, failure = step, step["recorded"], failed
        if train:
            native.copies_end(base)
        return Execution(count["failures"], count["queries"], count["steps"], reward, terminated, landed)

    def train(self, progress=None, on_step=None):
        t = self.trainer
        results = self._results()
        env = t.plain_env(1, "train")
        index = 0
        for epoch in range(t.schedule.epochs):
            totals = torch.zeros(3, len(t.runs), dtype=torch.long)
            for length in t.train_lengths():
                t.begin_execution(env, "train", index)
                out = self.execute(env, length, 1, f"train/{index}", train=True)
                index += 1
                totals += torch.stack([out.failures, out.queries, out.steps])
            t.end_epoch(results, *totals.tolist())
            if progress is not None:
                progress(epoch)
        env.close()
        return results

    def test(self, on_step=None):
        t = self.trainer
        copies, steps = t.test_size()
        env = t.plain_env(copies, "test")
        t.begin_execution(env, "test", 0)
        out = self.execute(env, steps, copies, "test", train=False)
        t.summarise_test(out, copies)
        env.close()
        return t.train_results


def unsupported(trainer, on_step) -> str | None:
    """Why this batch cannot run in a fused loop (None: it can)."""
    if not available():
        return "without its native module"
    for name in {r.heuristic for r in trainer.runs} - set(NATIVE_HEURISTICS):
        return f"heuristic '{name}'"
    from tsc.oracles import PEOPLE

    for name in {r.oracle for r in trainer.runs} & set(PEOPLE):
        return f"oracle '{name}' (a person answers)"
    if on_step is not None:
        return "with a per-step callback (rollouts=test|all, scenario.render)"
    if trainer.rl_config.variant != "tabular" and any(r.heuristic == "rl" for r in trainer.runs):
        return f"heuristic.variant={trainer.rl_config.variant}"
    if trainer.learner.cfg.grad_mode not in ("history", "truncated"):
        return f"learner.grad_mode={trainer.learner.cfg.grad_mode}"
    if trainer.num_actions > 16 or trainer.learner.cfg.hidden_size > 64:
        return "more than 16 actions or a hidden size above 64"
    return None


def fused_loop(trainer, cls, on_step=None):
    """A fused loop (``cls``) for a batch with ``learner.engine=fused``, or None
    (saying why, once) when it runs on the general loop."""
    if trainer.learner.cfg.engine != "fused":
        return None
    reason = unsupported(trainer, on_step)
    if reason is not None:
        if reason not in _said:
            log.info(f"[tsc] the fused loop cannot run {reason}: this batch runs on the general loop")
            _said.add(reason)
        return None
    return cls(trainer)


_said: set[str] = set()
