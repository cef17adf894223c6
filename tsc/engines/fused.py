"""The native loops of the fused engine (``learner.engine=fused``, the default), in
``tsc/csrc/fused.cpp``; :mod:`tsc.engines` chooses them when a batch fits.

Both compute what the general loop computes (tests/test_fused.py):

- :class:`FusedAutomataLoop` (a domain whose steps are the agreement protocol's):
  the whole loop — learner forward, gate, env step, oracle, learner and Q-table
  updates — runs natively, one run per task, with no per-step Python;
- :class:`FusedStepLoop` (a domain whose env steps in Python, the gymnasium ones):
  each step is one native call for the policy and one for the updates around the
  domain's plain env step.

They run the gates and oracles the native module claims (:func:`tsc.native.claims`),
with the Iosti learner; :func:`unsupported` says why a batch cannot run in them. Each
run's gate and oracle reach the native code as the module's own ids, and each per-run
field the module reads as an array (:func:`tsc.native.encode_fields`).
"""

from __future__ import annotations

import torch

from tsc import native
from tsc.core import MAX_ACTIONS, MAX_HIDDEN, MAX_MEMBERS, Execution, RunResult, stream, stream_ids
from tsc.learners.iosti import native_args
from tsc.oracles.panel import native_inputs

addr = native.addr


class _FusedRuns:
    """The native arguments every fused loop shares: the runs' settings, the
    oracles' answer tables, the learner's parameters and the RL gate's Q-table
    (updated in place)."""

    def __init__(self, trainer, extra: dict[str, torch.Tensor]):
        self.trainer = trainer
        runs, learner, table = trainer.runs, trainer.learner, trainer.table
        tables = trainer.oracle_tables  # [table, control state, black-box state, action]
        claims = native.claims()
        keep = {
            "oracle_tables": tables.to(torch.uint8),
            "seed": table.seed,
            "gate": torch.tensor([claims.gates[r.heuristic].id for r in runs], dtype=torch.long),
            "oracle": torch.tensor([claims.oracles[r.oracle_name].id for r in runs], dtype=torch.long),
            "oracle_table": trainer.oracle_kinds(),
            "num_states": learner.run_states.long(), "offset": learner.run_offset.long(),
            "learns": table.learns.to(torch.uint8), "uniform": table.uniform.to(torch.uint8),
            **native.encode_fields(table, "heuristic"), **native.encode_fields(table, "oracle"),
            **native_inputs(trainer.panels),
            **extra,
        }
        if trainer.trust is None:  # read only where a run has a panel
            keep.update(trust=torch.zeros(len(runs), MAX_MEMBERS, 2),
                        asked=torch.zeros(len(runs), MAX_MEMBERS, dtype=torch.long))
        self.keep = {k: v.contiguous() for k, v in keep.items()}  # the tensors whose addresses the calls read
        self.static = {
            **{k: addr(v) for k, v in self.keep.items()},
            "runs": len(runs), "control_states": tables.shape[1], "black_box_states": tables.shape[2],
        }
        self.streams = claims.streams

    def _args(self) -> dict:
        t = self.trainer
        learned = {"trust": t.trust, "asked": t.asked} if t.trust is not None else {}
        # what the gates learn (the RL gate's "q_table"), by the names their states give it
        learned.update({k: v for state in t.gate_state.values() for k, v in state.items() if isinstance(v, torch.Tensor)})
        return {**self.static, **native_args(t.learner.cfg, t.learner.params, t.learner.num_actions, t.learner.action_weights),
                **{k: addr(v) for k, v in learned.items()}, "threads": torch.get_num_threads()}

    def stream_ids(self, phase: str) -> list[int]:
        """The ids of the streams the native code draws from, in its order."""
        return stream_ids(phase, self.streams)

    def _results(self):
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
            ids = torch.tensor([self.stream_ids(f"train/{index + e}") for e in range(len(lengths))], dtype=torch.long)
            index += len(lengths)
            counts = torch.zeros(len(trainer.runs), 3, dtype=torch.long)
            native.module.train_executions({**self._args(), "count": len(lengths), "lengths": addr(lengths),
                                     "stream_ids": addr(ids), "counts_out": addr(counts)})
            trainer.end_epoch(results, *counts.T.tolist())
            if progress is not None:
                progress(epoch)
        return results

    def test(self, on_step=None):
        trainer = self.trainer
        copies, steps = trainer.test_size()
        counts = torch.zeros(len(trainer.runs) * copies, 3, dtype=torch.long)
        ids = torch.tensor(self.stream_ids("test"), dtype=torch.long)
        native.module.test_executions({**self._args(), "copies": copies, "steps": steps, "stream_ids": addr(ids),
                                "counts_out": addr(counts)})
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
        self.copy_size = native.module.copy_size()
        self.record_size = native.module.record_size(trainer.learner.cfg.hidden_size, trainer.learner.num_actions)

    def execute(self, env, steps: int, copies: int, phase: str, train: bool):
        t = self.trainer
        n = len(t.runs) * copies
        env.set_stream_keys(stream(t.seeds, f"{phase}/env", copies))
        buffers = {"copy_states": torch.zeros(n * self.copy_size, dtype=torch.uint8),
                   "records": torch.zeros(n, steps, self.record_size) if train else None,
                   "int_records": torch.zeros(n, steps, 3, dtype=torch.int32) if train else None}
        base = {**self._args(), "copies": copies, "max_steps": steps,
                **{k: addr(v) if v is not None else None for k, v in buffers.items()}}
        ids = torch.tensor(self.stream_ids(phase), dtype=torch.long)
        native.module.copies_begin({**base, "stream_ids": addr(ids)})
        seen = env.reset()
        # the policy's outputs, written in place every step: their addresses are passed once
        decision = {k: torch.empty(n, dtype=torch.long) for k in ("action", "learned", "answer", "rl_choice", "row",
                                                                   "member")}
        decision["query"] = torch.empty(n, dtype=torch.uint8)
        decision["followed"] = torch.empty(n, dtype=torch.uint8)
        policy = {**base, "train": int(train), **{f"{k}_out": addr(v) for k, v in decision.items()}}
        last = torch.zeros(n, dtype=torch.long)
        failure = torch.zeros(n, dtype=torch.uint8)
        count = {k: torch.zeros(n, dtype=torch.long) for k in ("failures", "queries", "steps")}
        reward = torch.zeros(n)
        alive = torch.ones(n, dtype=torch.bool)
        terminated = torch.zeros(n, dtype=torch.bool)
        landed = torch.zeros(n, dtype=torch.bool)
        skip_finished = not t.reads_finished_copies(None)
        mask = masks = None
        for _ in range(steps):
            active = alive if skip_finished else None  # the copies to step: the running ones, when nothing reads the others
            if seen["mask"] is not masks:  # (an env's mask is most often the same tensor every step)
                masks = seen["mask"]
                mask = masks.to(torch.uint8).contiguous()
            inputs = {"control_state": seen["control_state"].contiguous(),
                      "black_box_state": seen["black_box_state"].contiguous(), "last_action": last.contiguous(),
                      "failure": failure, "mask": mask}
            native.module.policy_step({**policy, **{k: addr(v) for k, v in inputs.items()}})
            step = env.step(decision["action"].clone(), active)  # a tensor of its own: the env may keep it
            failed = step["failure"].to(torch.uint8).contiguous()
            if train:
                update = {"recorded": step["recorded"].contiguous(), "next_state": step["control_state"].contiguous(),
                          "failure": failed, "alive": alive.to(torch.uint8), "row": decision["row"],
                          "rl_choice": decision["rl_choice"], "query": decision["query"],
                          "member": decision["member"], "followed": decision["followed"],
                          "control_state": inputs["control_state"]}
                native.module.update_step({**base, **{k: addr(v) for k, v in update.items()}})
            count["failures"] += step["failure"] & alive
            count["queries"] += decision["query"].bool() & alive
            count["steps"] += alive
            reward += step["reward"] * alive
            terminated |= alive & step["terminated"]
            landed |= alive & step["landed"]
            alive &= ~step["done"]
            if not alive.any():
                break
            seen, last, failure = step, step["recorded"], failed
        if train:
            native.module.copies_end(base)
        return Execution(count["failures"], count["queries"], count["steps"], reward, terminated, landed)

    def train(self, progress=None, on_step=None):
        t = self.trainer
        results = self._results()
        env = t.plain_env(1, "train")
        try:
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
        finally:
            env.close()
        return results

    def test(self, on_step=None):
        t = self.trainer
        copies, steps = t.test_size()
        env = t.plain_env(copies, "test")
        try:
            t.begin_execution(env, "test", 0)
            out = self.execute(env, steps, copies, "test", train=False)
            t.summarise_test(out, copies)
        finally:
            env.close()
        return t.train_results


def unsupported(trainer, on_step) -> str | None:
    """Why a batch the native loops were asked for cannot run in one (None: it can):
    a gate, an oracle or a per-run field the native module does not claim, a person
    as the oracle, a per-step callback, or a learner setting its code does not have."""
    if not native.available():
        return "without its native module"
    for run in trainer.runs:
        for group in ("heuristic", "oracle"):
            reason = native.unclaimed(run.plugin(group), run.config(group), group)
            if reason is not None:
                return reason
    if on_step is not None:
        return "with a per-step callback (rollouts=test|all, scenario.render)"
    if trainer.learner.cfg.grad_mode not in ("history", "truncated"):
        return f"learner.grad_mode={trainer.learner.cfg.grad_mode}"
    if trainer.num_actions > MAX_ACTIONS or trainer.learner.cfg.hidden_size > MAX_HIDDEN:
        return f"more than {MAX_ACTIONS} actions or a hidden size above {MAX_HIDDEN}"
    return None
