"""Learners made of a torch network, one per run: the base of ``learner=mlp``,
``learner=gru`` and of a learner of your own (:class:`NetworkPlugin`).

Each run owns a network built under its own seed and its own optimiser, and is
stepped on its own copies' rows, so a run computes the same numbers alone or in a
batch. The network maps the control's input to logits over its actions:

- the input: what the control sees (the domain's observation vector flattened;
  for automata the one-hot of the run's own control state) followed by the one-hot
  of the last action times the step's sign: +1 after a success, -1 after a
  failure (+1 either way with ``failure_sign: false``), 0 at an execution's first
  step — the same information as the Iosti learner's input;
- a recurrent network keeps a hidden state per copy, reset at every execution;
  its gradient flows through the current step only (the hidden state is detached).

After every training step the run takes one optimiser step on the paper's loss
(lookahead 0): the executed action's negative log-likelihood after a success, the
other enabled actions' after a failure, on the log-softmax of the logits, with the
gradient's global norm clipped to ``clip_norm``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from tsc.core import ConfigError
from tsc.learners import Learner, LearnerLayout, LearnerPlugin, action_weight_vector, loss_weights

OPTIMIZERS = {"sgd": torch.optim.SGD, "adam": torch.optim.Adam}


@dataclass
class NetworkConfig:
    """What every network learner takes: the optimiser (``sgd`` or ``adam``) and
    its learning rate, the gradient-norm clip, whether the input's sign
    tells a failure (``failure_sign``), and each action's weight in the loss as the
    right answer (``action_weights``, by name; None: all 1)."""

    name: str = ""  # the learner option (learner=<name>): a built-in one or a module path
    lr: float = 0.01
    optimizer: str = "adam"  # adam | sgd
    clip_norm: float = 5.0  # the gradient's norm is clipped to this
    failure_sign: bool = True
    action_weights: Any = None


class NetworkLearner(Learner):
    """One ``network`` per run (``plugin.network(cfg, inputs, actions)``), each with
    its optimiser. ``network(x, hidden)`` returns ``(logits, hidden)``; a
    feed-forward network returns ``hidden`` as it came (None)."""

    def __init__(self, plugin: "NetworkPlugin", cfg: NetworkConfig, layout: LearnerLayout):
        super().__init__(layout)
        self.cfg = cfg
        self.action_weights = action_weight_vector(cfg.action_weights, layout)
        self.observation_key = "features" if layout.observation_size is not None else "control_state"
        seen = ([layout.observation_size] * self.num_runs if layout.observation_size is not None
                else list(layout.num_states))
        self.own_states = torch.tensor(layout.num_states or [0] * self.num_runs)
        self.offsets = torch.tensor(layout.offsets or [0] * self.num_runs)
        nets = []
        self.input_sizes = [size + self.num_actions for size in seen]
        self._shapes: dict[str, tuple[int, ...]] | None = None  # recurrent_shapes, probed on first use
        for seed, size in zip(layout.seeds, seen):
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(seed))
                nets.append(plugin.network(cfg, size + self.num_actions, self.num_actions))
        self.nets = nn.ModuleList(nets)
        # one optimiser over every run's parameters: its update is element-wise, and a run outside the
        # step's loss has no gradient, so each run still takes its own step
        self.optimizer = OPTIMIZERS[cfg.optimizer](self.nets.parameters(), lr=cfg.lr, foreach=True)
        self.begin(1)

    def begin(self, copies: int, keys: torch.Tensor | None = None, train: bool = True) -> None:
        super().begin(copies, keys, train)
        self.hidden: list[Any] = [None] * self.num_runs
        self.logits: list[torch.Tensor] = []

    def inputs(self, observation, last_action, failure, is_init) -> list[torch.Tensor]:
        """Each run's input rows ``[C, inputs]``."""
        sign = torch.where(failure & self.cfg.failure_sign, -1.0, 1.0).masked_fill(is_init.reshape(failure.shape), 0.0)
        last = nn.functional.one_hot(last_action, self.num_actions).float() * sign.unsqueeze(-1)
        out = []
        for r in range(self.num_runs):
            rows = slice(r * self.copies, (r + 1) * self.copies)
            if self.observation_key == "features":
                seen = observation[rows].reshape(self.copies, -1).float()
            else:
                seen = nn.functional.one_hot(observation[rows] - self.offsets[r], int(self.own_states[r])).float()
            out.append(torch.cat([seen, last[rows]], -1))
        return out

    def forward(self, observation, last_action, failure, action_mask, is_init):
        logits = []
        with torch.set_grad_enabled(self.train_mode):
            for r, x in enumerate(self.inputs(observation, last_action, failure, is_init)):
                out, hidden = self.nets[r](x, self.hidden[r])
                self.hidden[r] = hidden.detach() if hidden is not None else None
                logits.append(out)
        self.logits = logits
        output = torch.softmax(torch.cat(logits).detach(), -1)
        return self.act(output, action_mask)

    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor, active: torch.Tensor) -> None:
        weights = loss_weights(chosen.reshape(-1), action_mask.reshape(-1, self.num_actions), failure.reshape(-1), 1,
                               self.action_weights)
        learning = [r for r in range(self.num_runs) if bool(active[r])]
        if not learning:
            return
        self.optimizer.zero_grad(set_to_none=True)
        losses = [-(weights[r * self.copies:(r + 1) * self.copies] * torch.log_softmax(self.logits[r], -1)).sum()
                  for r in learning]
        torch.stack(losses).sum().backward()  # the runs' graphs are disjoint: each gets its own gradient
        for r in learning:
            nn.utils.clip_grad_norm_(self.nets[r].parameters(), self.cfg.clip_norm, foreach=True)
        self.optimizer.step()

    def recurrent_shapes(self) -> dict[str, tuple[int, ...]]:
        """The hidden state the network returns from none (a feed-forward one: none),
        probed once: recurrent_state and set_recurrent_state read it at every step."""
        if self._shapes is None:
            with torch.no_grad():
                _, hidden = self.nets[0](torch.zeros(1, self.input_sizes[0]), None)
            self._shapes = {name: tuple(part.shape[1:]) for name, part in zip(_state_names(hidden), _parts(hidden))}
        return self._shapes

    def recurrent_state(self) -> dict[str, torch.Tensor]:
        shapes = self.recurrent_shapes()
        rows = [_parts(h) if h is not None else [torch.zeros(self.copies, *s) for s in shapes.values()]
                for h in self.hidden]
        return {name: torch.cat([run[k] for run in rows]) for k, name in enumerate(shapes)}

    def set_recurrent_state(self, state: dict[str, torch.Tensor]) -> None:
        names = list(self.recurrent_shapes())
        for r in range(self.num_runs):
            parts = [state[name][r * self.copies:(r + 1) * self.copies].float() for name in names]
            self.hidden[r] = None if not parts else parts[0] if names == ["hidden"] else tuple(parts)

    def run_state(self, runs: slice) -> dict[str, torch.Tensor]:
        states = [self.nets[r].state_dict() for r in range(self.num_runs)[runs]]
        return {k: torch.stack([s[k] for s in states]).clone() for k in states[0]}

    def load_run_state(self, state: dict[str, torch.Tensor]) -> None:
        for r, net in enumerate(self.nets):
            mine = {k: v[r] for k, v in state.items()}
            theirs = net.state_dict()
            if set(mine) != set(theirs) or any(mine[k].shape != theirs[k].shape for k in mine):
                raise ValueError("the checkpoint's network does not fit this config's (its sizes differ)")
            net.load_state_dict(mine)


def _parts(hidden: Any) -> list[torch.Tensor]:
    """A network's hidden state as a list of tensors (none, one, or a tuple's)."""
    return [] if hidden is None else [hidden] if isinstance(hidden, torch.Tensor) else list(hidden)


def _state_names(hidden: Any) -> list[str]:
    """The names of a hidden state's parts: ``hidden``, or ``hidden_0``, ``hidden_1`` ... of a tuple."""
    parts = _parts(hidden)
    return ["hidden"] if isinstance(hidden, torch.Tensor) else [f"hidden_{k}" for k in range(len(parts))]


class NetworkPlugin(LearnerPlugin):
    """A learner of one torch network per run: give :meth:`network` (and a schema
    extending :class:`NetworkConfig`)."""

    schema = NetworkConfig

    def network(self, cfg: Any, inputs: int, actions: int) -> nn.Module:
        """A module ``(x [C, inputs], hidden) -> (logits [C, actions], hidden)``."""
        raise NotImplementedError

    def check(self, cfg: Any) -> None:
        if cfg.optimizer not in OPTIMIZERS:
            raise ConfigError(f"learner.optimizer='{cfg.optimizer}' is unknown; choose one of {list(OPTIMIZERS)}")
        if not cfg.lr > 0:
            raise ConfigError(f"learner.lr={cfg.lr} must be > 0")
        if not cfg.clip_norm > 0:
            raise ConfigError(f"learner.clip_norm={cfg.clip_norm} must be > 0")

    def make(self, cfg: Any, layout: LearnerLayout) -> NetworkLearner:
        return NetworkLearner(self, cfg, layout)

    def memory(self, cfg: Any, inputs: int, actions: int) -> int:
        """The network's parameters, counted on the meta device (nothing allocated),
        each with its gradient and two optimiser moments, float32."""
        with torch.device("meta"):
            network = self.network(cfg, inputs, actions)
        return 4 * 4 * sum(p.numel() for p in network.parameters())


class FeedForward(nn.Module):
    """A feed-forward module as a network learner's: ``(x, hidden) -> (module(x), None)``."""

    def __init__(self, module: nn.Module):
        super().__init__()
        self.module = module

    def forward(self, x: torch.Tensor, hidden: Any = None):
        return self.module(x), None
