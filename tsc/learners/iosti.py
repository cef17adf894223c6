"""``learner=iosti`` (the default): the control's RNN learner of Iosti et al., which
the paper reuses, batched over independent runs.

``R`` runs each own a one-layer LSTM (hidden size 5) with a linear head; every run
keeps its own parameters and its own online SGD, stored as tensors with a leading
run dimension, so one process trains a whole sweep as one computation. Each run can
drive ``C`` executions side by side (the frozen learner at test time).

Gradient semantics (``grad_mode``); how the gradient flows decides whether the
paper's tables reproduce (the docs' model page has the measurements):

- ``history`` (default, the reference engine's): each step's forward uses the
  parameters of that moment, the execution's graph is kept, and each step's loss is
  back-propagated through the whole execution so far, the gradients of every step's
  use of the parameters summed into the one parameter set. In PyTorch this is one
  zero "delta" leaf per execution added to every step's parameter snapshot: the
  gradient with respect to it is exactly that sum, and the out-of-place SGD update
  leaves the kept graph valid.
- ``truncated``: the recurrent state is detached at every step (one-step gradients).
- ``recompute``: each step re-runs the execution's prefix with the current
  parameters and back-propagates through it.

Engines (``engine``): ``autograd`` (:class:`RNNLearner`, the literal reference),
``forward`` (:class:`ForwardAccumulationLearner`, forward sensitivities in torch) and
``fused`` (:class:`FusedLearner`, native code; the default, and the only one the
native loops of :mod:`tsc.engines.fused` run), all computing the same numbers.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import torch

from tsc import native
from tsc.core import MAX_ACTIONS, MAX_HIDDEN, ConfigError
from tsc.learners import Learner, LearnerLayout, LearnerPlugin, action_weight_vector, loss_weights

GRAD_MODES = ("history", "truncated", "recompute")
_said: set[str] = set()  # the fallback lines said in this process
ENGINES = ("fused", "forward", "autograd")
LOSS_INPUTS = ("probs", "logits")


@dataclass
class IostiConfig:
    """Hyperparameters of the RNN learner (defaults are the paper's)."""

    name: str = "iosti"  # the learner option (learner=iosti)
    hidden_size: int = 5
    lr: float = 0.1
    lookahead: int = 0  # L: the loss of the step L back weighs its action by the last L+1 steps' outcomes (0: its own)
    clip_norm: float = 5.0  # the gradient's norm is clipped to this
    forget_bias: float = 1.0  # added to the LSTM's forget gate
    grad_mode: str = "history"  # history (the reference engine's) | truncated (one step) | recompute (needs engine=autograd)
    loss_input: str = "probs"  # probs: log-softmax of the softmax output (the reference engine's) | logits
    engine: str = "fused"  # fused (native) | forward (forward sensitivities in torch) | autograd (the literal reference)
    failure_sign: bool = True  # the input entry is -1 after a failed step (Iosti et al.); false: always +1
    # an action's weight in the loss as the right answer, by name (e.g. {restrict: 10}); null: all 1 (the paper's)
    action_weights: Any = None


PARAM_NAMES = ("w_input", "w_hidden", "bias", "w_out", "b_out")


def glorot(shape: tuple[int, int], generator: torch.Generator) -> torch.Tensor:
    bound = math.sqrt(6.0 / (shape[0] + shape[1]))
    return (torch.rand(shape, generator=generator, dtype=torch.float32) * 2 - 1) * bound


def init_params(num_inputs: list[int], num_actions: int, hidden: int, seeds: list[int]) -> dict[str, torch.Tensor]:
    """Glorot-uniform weights and zero biases, one independent draw per run seed.

    ``num_inputs[r]`` is run r's own input size (its scenario's); runs of a batch
    with smaller inputs get zero rows below theirs, which their inputs never reach."""
    per_run = []
    width = max(num_inputs)
    for seed, inputs in zip(seeds, num_inputs):
        g = torch.Generator().manual_seed(int(seed))
        w_input = glorot((4 * hidden, inputs), g).T  # [input, gate]: rows are embeddings
        per_run.append(
            {
                "w_input": torch.cat([w_input, torch.zeros(width - inputs, 4 * hidden)]),
                "w_hidden": glorot((4 * hidden, hidden), g),
                "bias": torch.zeros(4 * hidden),
                "w_out": glorot((num_actions, hidden), g),
                "b_out": torch.zeros(num_actions),
            }
        )
    return {k: torch.stack([p[k] for p in per_run]) for k in PARAM_NAMES}


class RNNLearner(Learner):
    """Batched online LSTM learner; ``forward`` acts, :meth:`learn` updates.

    Input encoding: a vector of length ``|A|·|S_C|``, zero but for the entry of
    (last action, current control state), +1 if the last step succeeded and -1 if it
    failed; all zeros at an execution's first step (``is_init``).

    Each run sees its own control states ``offset .. offset + num_states - 1``
    (``layout``): runs of different scenarios share a batch over a disjoint union of
    automata, each with its own input layout.
    """

    def __init__(self, layout: LearnerLayout, cfg: IostiConfig | None = None):
        super().__init__(layout)
        self.cfg = cfg or IostiConfig()
        run_states = list(layout.num_states)
        self.run_states = torch.tensor(run_states)
        self.run_offset = torch.tensor(layout.offsets or [0] * self.num_runs)
        self.num_states = max(run_states)
        self.params = init_params([n * self.num_actions for n in run_states], self.num_actions, self.cfg.hidden_size,
                                  layout.seeds)
        self.action_weights = action_weight_vector(self.cfg.action_weights, layout)
        self.begin(1)

    # -- executions -------------------------------------------------------------
    def begin(self, copies: int, keys: torch.Tensor | None = None, train: bool = True) -> None:
        """Start ``copies`` fresh executions per run: zero recurrent state, new graph."""
        super().begin(copies, keys, train)
        self.copy_states = self.run_states.repeat_interleave(copies)
        self.copy_offset = self.run_offset.repeat_interleave(copies)
        shape = (self.num_runs, copies, self.cfg.hidden_size)
        self.h = torch.zeros(shape)
        self.c = torch.zeros(shape)
        self.delta = None
        if train and self.cfg.grad_mode == "history":
            self.delta = {k: torch.zeros_like(v, requires_grad=True) for k, v in self.params.items()}
        self.inputs: list[torch.Tensor] = []
        self.pending: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def _weights(self) -> dict[str, torch.Tensor]:
        if self.delta is None:
            if self.train_mode:
                return {k: v.detach().requires_grad_(True) for k, v in self.params.items()}
            return self.params
        return {k: self.params[k] + self.delta[k] for k in PARAM_NAMES}

    def encode(self, control_state: torch.Tensor, last_action: torch.Tensor, failure: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        """The ±1 one-hot input, shape ``[R, C, |A|·|S_C|]``."""
        index = self.input_index(control_state, last_action)
        sign = torch.where(failure & self.cfg.failure_sign, -1.0, 1.0).masked_fill(is_init, 0.0)
        x = torch.zeros(index.shape + (self.num_states * self.num_actions,))
        x.scatter_(-1, index.unsqueeze(-1), sign.unsqueeze(-1))
        return x.reshape(self.num_runs, self.copies, -1)

    def input_index(self, control_state: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
        """The input entry of (last action, control state), in each run's own layout."""
        return last_action * self.copy_states + (control_state - self.copy_offset)

    def cell(self, w: dict[str, torch.Tensor], x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        z = torch.einsum("rci,rig->rcg", x, w["w_input"]) + torch.einsum("rch,rgh->rcg", h, w["w_hidden"]) + w["bias"].unsqueeze(1)
        i, f, o, g = z.chunk(4, dim=-1)
        c = torch.sigmoid(f + self.cfg.forget_bias) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        logits = torch.einsum("rch,rah->rca", h, w["w_out"]) + w["b_out"].unsqueeze(1)
        return logits, h, c

    def forward(self, control_state, last_action, failure, action_mask, is_init):
        """Act: returns (sampling probabilities over enabled actions, the network's
        softmax output over all actions, the sampled action), flat ``[R·C, ...]``."""
        x = self.encode(control_state, last_action, failure, is_init.reshape(control_state.shape))
        if self.cfg.grad_mode == "recompute" and self.train_mode:
            self.inputs.append(x)
            w = self._weights()
            h = torch.zeros_like(self.h)
            c = torch.zeros_like(self.c)
            for xs in self.inputs:
                logits, h, c = self.cell(w, xs, h, c)
        else:
            w = self._weights()
            h, c = (self.h.detach(), self.c.detach()) if self.cfg.grad_mode == "truncated" else (self.h, self.c)
            logits, h, c = self.cell(w, x, h, c)
        self.h, self.c, self.w_used = h, c, w
        output = torch.softmax(logits, dim=-1).reshape(-1, self.num_actions)
        self.last_output = output if self.cfg.loss_input == "probs" else logits.reshape(-1, self.num_actions)
        return self.act(output.detach(), action_mask)

    def recurrent_state(self) -> dict[str, torch.Tensor]:
        return {"h": self.h.reshape(-1, self.cfg.hidden_size), "c": self.c.reshape(-1, self.cfg.hidden_size)}

    def set_recurrent_state(self, state: dict[str, torch.Tensor]) -> None:
        shape = (self.num_runs, self.copies, self.cfg.hidden_size)
        # copies: the native engine writes its state in place
        self.h, self.c = (state[k].reshape(shape).float().clone().contiguous() for k in ("h", "c"))

    # -- checkpoints ------------------------------------------------------------
    def learned_tensors(self) -> list[torch.Tensor]:
        return list(self.params.values())

    def run_state(self, runs: slice) -> dict[str, torch.Tensor]:
        """The runs' parameters, their input rows those of their own scenario."""
        rows = int(self.run_states[runs.start]) * self.num_actions
        state = {k: v[runs].clone() for k, v in self.params.items()}
        state["w_input"] = state["w_input"][:, :rows].clone()
        return state

    def load_run_state(self, state: dict[str, torch.Tensor]) -> None:
        for name, value in state.items():
            if name not in self.params or self.params[name].shape != value.shape:
                theirs = tuple(self.params[name].shape) if name in self.params else "missing"
                raise ValueError(f"the checkpoint's learner ({name} {tuple(value.shape)}) does not fit this config's "
                                 f"({theirs})")
            self.params[name].copy_(value)

    # -- online SGD -----------------------------------------------------------
    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor, active: torch.Tensor) -> None:
        """One SGD step per run from the step just taken.

        ``chosen``: the action trained on as if chosen: the step's *recorded*
        action. That is the oracle's answer when it answered one the
        control can execute; when it named one the control cannot execute (case 3)
        the control stays, its recorded action is a uniform draw from its own
        enabled set, and the learner trains on that recorded failure, as the
        reference does (with L = 0 it reinforces the control's other enabled
        actions, none where it has only one), never on the unexecutable answer.
        ``failure``: whether the step failed; ``active`` (per run): runs
        that learn (not the random baseline). With lookahead ``L`` the loss of the
        step ``L`` back weighs its chosen action by the successes and the other
        enabled actions by the failures among the last ``L+1`` steps; the last ``L``
        steps of an execution, whose windows never fill, are not trained on.
        """
        self.pending.append((self.last_output, chosen, action_mask, failure.float()))
        window = self.cfg.lookahead + 1
        if len(self.pending) < window:
            return
        output, chosen, mask, _ = self.pending[-window]
        k = torch.stack([p[3] for p in self.pending[-window:]]).sum(0)
        nll = -torch.log_softmax(output, dim=-1)
        weights = loss_weights(chosen, mask, k, window, self.action_weights)
        weights = weights * active.float().repeat_interleave(self.copies).unsqueeze(-1)
        loss = (weights * nll).sum()
        leaves = self.delta if self.delta is not None else self.w_used
        retain = self.cfg.grad_mode == "history"
        grads = torch.autograd.grad(loss, [leaves[k] for k in PARAM_NAMES], retain_graph=retain, allow_unused=True)
        grads = [torch.zeros_like(self.params[k]) if g is None else g for k, g in zip(PARAM_NAMES, grads)]
        norm = torch.sqrt(sum(g.pow(2).flatten(1).sum(1) for g in grads))
        scale = torch.clamp(self.cfg.clip_norm / (norm + 1e-12), max=1.0)
        self.params = {
            k: (self.params[k] - self.cfg.lr * scale.view(-1, *([1] * (g.dim() - 1))) * g).detach()
            for k, g in zip(PARAM_NAMES, grads)
        }
        self.pending = self.pending[-(window - 1):] if window > 1 else []


class ForwardAccumulationLearner(RNNLearner):
    """The same learner and the same ``history``/``truncated`` gradients, computed
    without autograd in O(1) tensor operations per step.

    Because activations are never recomputed, the gradient through the execution so
    far can be carried forward: for every past step ``s`` the learner keeps
    ``M[s] = d(h_t, c_t)/d z_s`` (the sensitivity of today's cell state to that
    step's gate pre-activations, ``2H x 4H`` numbers), updated by one batched matrix
    product per step. Step ``s``'s parameter gradient is then ``delta_s ⊗ (x_s,
    h_{s-1}, 1)`` with ``delta_s = dl/dh_t · M_h[s]``, summed over ``s``: exactly the
    sum over every step's use of the parameters that back-propagation through the
    kept graph gives (the tests check it against the autograd engine).
    """

    def begin(self, copies: int, keys: torch.Tensor | None = None, train: bool = True) -> None:
        super().begin(copies, keys, train)
        self.delta = None
        self.trace: tuple[torch.Tensor, ...] | None = None  # per past step: input index, sign, h_{s-1}
        self.sens = None  # [R, C, t, 2H, 4H]

    def forward(self, control_state, last_action, failure, action_mask, is_init):
        shape = (self.num_runs, self.copies)
        index = self.input_index(control_state, last_action).reshape(shape)
        sign = torch.where(failure & self.cfg.failure_sign, -1.0, 1.0)
        sign = sign.masked_fill(is_init.reshape(failure.shape), 0.0).reshape(shape)
        w = self.params
        h_prev, c_prev = self.h, self.c
        w_in = w["w_input"].gather(1, index.unsqueeze(-1).expand(-1, -1, w["w_input"].shape[-1]))  # [R, C, 4H]
        z = sign.unsqueeze(-1) * w_in + torch.bmm(h_prev, w["w_hidden"].transpose(1, 2)) + w["bias"].unsqueeze(1)
        zi, zf, zo, zg = z.chunk(4, dim=-1)
        i, f, o, g = torch.sigmoid(zi), torch.sigmoid(zf + self.cfg.forget_bias), torch.sigmoid(zo), torch.tanh(zg)
        c = f * c_prev + i * g
        tc = torch.tanh(c)
        h = o * tc
        logits = torch.bmm(h, w["w_out"].transpose(1, 2)) + w["b_out"].unsqueeze(1)
        output = torch.softmax(logits, dim=-1)
        self.h, self.c = h, c
        if self.train_mode:
            self._accumulate(index, sign, h_prev, c_prev, i, f, o, g, tc)
            self.step_out = (output, logits, h)
        return self.act(output, action_mask)

    def _accumulate(self, index, sign, h_prev, c_prev, i, f, o, g, tc) -> None:
        """Extend the sensitivities ``M`` by this step (forward form)."""
        hs = self.cfg.hidden_size
        k = o * (1 - tc * tc)  # dh/dc
        dc = torch.stack([g * i * (1 - i), c_prev * f * (1 - f), torch.zeros_like(o), i * (1 - g * g)], dim=-2)  # [R,C,4,H]
        dh = k.unsqueeze(-2) * dc
        dh[..., 2, :] = tc * o * (1 - o)
        eye = torch.eye(hs)
        # d(h_t, c_t)/d z_t: unit j depends on the four gates of unit j only.
        direct = torch.cat([dh, dc], dim=-1)  # [R,C,4,2H]: gate block, output unit
        direct = (direct.unsqueeze(-1) * torch.cat([eye, eye], dim=0).unsqueeze(0)).permute(0, 1, 3, 2, 4).reshape(
            self.num_runs, self.copies * 2 * hs, 4 * hs
        )
        n = self.num_runs * self.copies
        if self.sens is not None and self.cfg.grad_mode == "history":
            # d(h_t, c_t)/d(h_{t-1}, c_{t-1}) = [direct · W_h | diag(k f); diag(f)]
            jac_h = torch.bmm(direct, self.params["w_hidden"]).view(n, 2 * hs, hs)
            jac_c = torch.cat([torch.diag_embed(k * f), torch.diag_embed(f)], dim=-2).view(n, 2 * hs, hs)
            jac = torch.cat([jac_h, jac_c], dim=-1)  # [R*C, 2H, 2H]
            # M[s] for every past step s side by side: one matrix product per step
            self.sens = torch.cat([torch.bmm(jac, self.sens), direct.view(n, 2 * hs, 4 * hs)], dim=-1)
        else:
            self.sens = direct.view(n, 2 * hs, 4 * hs)  # [R*C, 2H, S*4H]
            self.trace = None
        step = (index.unsqueeze(2), sign.unsqueeze(2), h_prev.unsqueeze(2))
        self.trace = step if self.trace is None else tuple(torch.cat(pair, dim=2) for pair in zip(self.trace, step))

    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor, active: torch.Tensor) -> None:
        output, logits, h = self.step_out
        self.pending.append((output, logits, h, {k: v for k, v in self.params.items() if k in ("w_out",)},
                             self.sens[:, : self.cfg.hidden_size, :], self.trace,
                             chosen, action_mask, failure.float()))
        window = self.cfg.lookahead + 1
        if len(self.pending) < window:
            return
        output, logits, h, head, sens_h, trace, chosen, mask, _ = self.pending[-window]
        k_fail = torch.stack([p[-1] for p in self.pending[-window:]]).sum(0).view(self.num_runs, self.copies)
        shape = (self.num_runs, self.copies, self.num_actions)
        weights = loss_weights(chosen, mask, k_fail.flatten(), window, self.action_weights)
        weights = weights.view(shape) * active.float().view(-1, 1, 1)
        total = weights.sum(-1, keepdim=True)
        if self.cfg.loss_input == "probs":
            g_p = -weights + total * torch.softmax(output, dim=-1)
            g_y = output * (g_p - (g_p * output).sum(-1, keepdim=True))
        else:
            g_y = -weights + total * torch.softmax(logits, dim=-1)
        g_h = torch.bmm(g_y, head["w_out"])
        delta = torch.bmm(g_h.view(-1, 1, g_h.shape[-1]), sens_h)  # dl/dz_s for each past step s
        delta = delta.view(self.num_runs, self.copies, -1, 4 * self.cfg.hidden_size)
        index, sign, h_prev = trace  # [R,C,S], [R,C,S], [R,C,S,H]
        # The input weights are an embedding: only the rows of the inputs seen in this
        # execution get a gradient, so they are updated sparsely (Lunar Lander has
        # 31,250 inputs). Their squared norm counts repeated rows once: a Gram sum.
        rows = index.flatten(1)  # [R, T]
        row_grad = (delta * sign.unsqueeze(-1)).flatten(1, 2)  # [R, T, 4H]
        input_norm2 = _row_sum_norm2(rows, row_grad)
        grads = {
            "w_hidden": torch.bmm(delta.flatten(1, 2).transpose(1, 2), h_prev.flatten(1, 2)),
            "bias": delta.sum((1, 2)),
            "w_out": torch.bmm(g_y.transpose(1, 2), h),
            "b_out": g_y.sum(1),
        }
        norm = torch.sqrt(input_norm2 + sum(g.pow(2).flatten(1).sum(1) for g in grads.values()))
        scale = torch.clamp(self.cfg.clip_norm / (norm + 1e-12), max=1.0) * self.cfg.lr
        self.params = {k: (v - scale.view(-1, *([1] * (v.dim() - 1))) * grads[k]) if k in grads else v
                       for k, v in self.params.items()}
        run = torch.arange(self.num_runs).unsqueeze(1).expand_as(rows)
        self.params["w_input"].index_put_((run, rows), -scale.view(-1, 1, 1) * row_grad, accumulate=True)
        self.pending = self.pending[-(window - 1):] if window > 1 else []


def _row_sum_norm2(rows: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``|| sum_t e_{rows[t]} ⊗ values[t] ||^2`` per run: values sharing a row are
    summed first (sorted by row, segment sums from a cumulative sum)."""
    order = rows.argsort(dim=1, stable=True)
    rows = rows.gather(1, order)
    values = values.gather(1, order.unsqueeze(-1).expand_as(values))
    total = values.cumsum(1)
    steps = rows.shape[1]
    last = torch.ones_like(rows, dtype=torch.bool)
    last[:, :-1] = rows[:, 1:] != rows[:, :-1]  # the last position of each row's segment
    position = torch.arange(steps).expand_as(rows)
    ends = torch.where(last, position, -1)
    previous = torch.cat([torch.full_like(ends[:, :1], -1), ends[:, :-1]], 1).cummax(1).values
    before = total.gather(1, previous.clamp(min=0).unsqueeze(-1).expand_as(total)) * (previous >= 0).unsqueeze(-1)
    segment = (total - before) * last.unsqueeze(-1)
    return segment.pow(2).sum((1, 2))


def native_args(cfg: IostiConfig, params: dict[str, torch.Tensor], num_actions: int,
                action_weights: torch.Tensor | None = None) -> dict:
    """The learner's settings and parameter buffers as the native calls read them
    (``action_weights``: the learner's ``[A]`` vector, None for the paper's loss; the
    caller keeps it alive while the call runs)."""
    return {
        "hidden_size": cfg.hidden_size, "num_actions": num_actions, "num_inputs": params["w_input"].shape[1],
        "lr": float(cfg.lr), "clip_norm": float(cfg.clip_norm), "forget_bias": float(cfg.forget_bias),
        "lookahead": cfg.lookahead, "history": int(cfg.grad_mode == "history"),
        "probs_loss": int(cfg.loss_input == "probs"), "failure_sign": int(cfg.failure_sign),
        "action_weights": None if action_weights is None else native.addr(action_weights),
        **{name: native.addr(params[name]) for name in PARAM_NAMES},
    }


class FusedLearner(RNNLearner):
    """:class:`RNNLearner` stepped by the native module (``grad_mode`` history or
    truncated): the same parameters, the same random draws, the same updates up
    to float rounding. Its per-step records live in buffers allocated once and
    grown when an execution is longer than any before."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.record_size = native.module.record_size(self.cfg.hidden_size, self.num_actions)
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
        return {**native_args(self.cfg, self.params, self.num_actions, self.action_weights), "runs": self.num_runs,
                "copies": self.copies, "max_steps": self.records.shape[1] if train else 0,
                "h": native.addr(self.h), "c": native.addr(self.c), "t": self.t,
                "records": native.addr(self.records) if train else None,
                "int_records": native.addr(self.int_records) if train else None}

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
        native.module.learner_forward({**self._args(), **{k: native.addr(v) for k, v in buffers.items()}})
        self.rows = rows
        self.t += 1
        return probs, output, action

    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor, active: torch.Tensor) -> None:
        buffers = {"rows": self.rows, "chosen": chosen.reshape(-1).long().contiguous(),
                   "failure": failure.reshape(-1).to(torch.uint8).contiguous(),
                   "active": active.reshape(-1).to(torch.uint8).contiguous()}
        native.module.learner_learn({**self._args(), "t": self.t - 1, **{k: native.addr(v) for k, v in buffers.items()}})


class IostiLearner(LearnerPlugin):
    """``learner=iosti``: the paper's learner over the one-hot (last action, control
    state), with its engines."""

    name = "iosti"
    schema = IostiConfig
    discrete = True

    def check(self, cfg: IostiConfig) -> None:
        for field_name, allowed in (("engine", ENGINES), ("grad_mode", GRAD_MODES), ("loss_input", LOSS_INPUTS)):
            if getattr(cfg, field_name) not in allowed:
                raise ConfigError(f"learner.{field_name}='{getattr(cfg, field_name)}' is unknown; choose one of "
                                  f"{list(allowed)}")
        if cfg.engine != "autograd" and cfg.grad_mode == "recompute":
            raise ConfigError("learner.grad_mode=recompute needs learner.engine=autograd")
        if cfg.lookahead < 0:
            raise ConfigError(f"learner.lookahead={cfg.lookahead} must be >= 0")
        if not cfg.lr > 0:
            raise ConfigError(f"learner.lr={cfg.lr} must be > 0")
        if not cfg.clip_norm >= 0:
            raise ConfigError(f"learner.clip_norm={cfg.clip_norm} must be >= 0")
        if cfg.hidden_size < 1:
            raise ConfigError(f"learner.hidden_size={cfg.hidden_size} must be >= 1")

    def make(self, cfg: IostiConfig, layout: LearnerLayout) -> RNNLearner:
        """The learner for ``cfg.engine``: ``fused`` (native, the default; ``forward``
        when the native module is missing or cannot hold this learner's size),
        ``forward`` (forward sensitivities in torch) or ``autograd`` (the literal
        reference)."""
        if cfg.engine == "fused" and native.available() and self._fits(cfg, layout.num_actions):
            cls = FusedLearner
        else:
            cls = RNNLearner if cfg.engine == "autograd" else ForwardAccumulationLearner
        return cls(layout, cfg)

    def _fits(self, cfg: IostiConfig, actions: int) -> bool:
        """Whether the native code holds this learner: at most MAX_HIDDEN units and MAX_ACTIONS actions."""
        if cfg.hidden_size <= MAX_HIDDEN and actions <= MAX_ACTIONS:
            return True
        line = (f"[tsc] learner.engine=fused holds at most {MAX_HIDDEN} hidden units and {MAX_ACTIONS} actions "
                f"(here {cfg.hidden_size} and {actions}): using learner.engine=forward instead (the same numbers)")
        if line not in _said:
            logging.getLogger("tsc").warning(line)
            _said.add(line)
        return False

    def wants_native(self, cfg: IostiConfig) -> bool:
        return cfg.engine == "fused"

    def memory(self, cfg: IostiConfig, inputs: int, actions: int) -> int:
        """A row of 4 x hidden per input (state, action), the recurrent weights and the
        head, float32, each with its gradient (plain SGD)."""
        gates = 4 * cfg.hidden_size
        return 4 * 2 * (inputs * gates + gates * (cfg.hidden_size + 1) + actions * (cfg.hidden_size + 1))


LEARNER = IostiLearner()
