"""The RL query gate (SPEC §2.5): Q-learning over control states, actions {learned, query}.

Built DQN-style from TorchRL parts: a Q-network (per-run, linear on the one-hot
control state, which *is* a Q-table), ``QValueModule`` (greedy action and values)
and an ``EGreedyModule`` (ε-greedy in training; at test the exploration type is
deterministic, so the gate is greedy, and it is frozen). The update is tabular
Q-learning, written in closed form for speed; ``tests/test_rl_gate.py`` shows it is
exactly one SGD step of TorchRL's ``DQNLoss`` on this network.

For large state spaces, :class:`DQNGate` is a real DQN: an MLP, a replay buffer, a
target network with soft updates and TorchRL's ``DQNLoss``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule, QValueModule

from tsc.config import RLGateConfig
from tsc.rng import CounterRNG

__all__ = ["DQNGate", "RLGate", "RunLinear", "RunMLP"]

LEARNED, QUERY = 0, 1


class RunLinear(nn.Module):
    """A linear map with one weight matrix per run: ``[R·C, in] -> [R·C, out]``.

    On a one-hot input this is exactly a table lookup, so Q-learning on it with
    learning rate α is tabular Q-learning.
    """

    def __init__(self, runs: int, num_inputs: int, num_outputs: int, weight: torch.Tensor | None = None):
        super().__init__()
        # ``weight`` [runs, outputs, inputs]: a table owned elsewhere, updated in place
        self.weight = nn.Parameter(torch.zeros(runs, num_outputs, num_inputs) if weight is None else weight)
        self.set_copies(1)

    def set_copies(self, copies: int) -> None:
        self.run = torch.arange(self.weight.shape[0]).repeat_interleave(copies)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.weight[self.run, :, state]


class SeededEGreedyModule(EGreedyModule):
    """``EGreedyModule`` whose draws come from per-run counter streams, so a run
    explores the same way whichever other runs share its batch."""

    def __init__(self, spec, eps: torch.Tensor, rng: CounterRNG, action_key):
        super().__init__(spec, eps_init=1.0, eps_end=0.0, action_key=action_key)
        self.run_eps = eps.float()
        self.rng = rng
        self.set_copies(1)

    def set_copies(self, copies: int) -> None:
        self.eps_copy = self.run_eps.repeat_interleave(copies)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        action = tensordict.get(self.action_key)
        explore = self.rng.uniform() < self.eps_copy
        random_action = self.rng.choice(torch.ones(action.shape + (self.spec[self.action_key].n,), dtype=torch.bool))
        tensordict.set(self.action_key, torch.where(explore, random_action, action))
        return tensordict


class RLGate(TensorDictModuleBase):
    """Writes ``("gate", "q_values")`` and ``("gate", "wants")``; :meth:`learn` updates."""

    in_keys = ["control_state"]
    out_keys = [("gate", "wants"), ("gate", "q_values")]

    def __init__(self, num_states: int, runs: int, cfg: RLGateConfig, query_cost: torch.Tensor, rng: CounterRNG,
                 epsilon: torch.Tensor | None = None, q_table: torch.Tensor | None = None):
        super().__init__()
        self.cfg = cfg
        self.query_cost = query_cost.float()
        self.q_net = RunLinear(runs, num_states, 2, weight=q_table)
        spec = Categorical(2, dtype=torch.long)
        keys = dict(action_value_key=("gate", "q_values"),
                    out_keys=[("gate", "rl_choice"), ("gate", "q_values"), ("gate", "chosen_q")])
        eps = epsilon if epsilon is not None else torch.full((runs,), cfg.epsilon)
        self.explore = SeededEGreedyModule(spec, eps, rng, action_key=("gate", "rl_choice"))
        self.policy = TensorDictSequential(
            TensorDictModule(self.q_net, in_keys=["control_state"], out_keys=[("gate", "q_values")]),
            QValueModule(spec=spec, **keys),
            self.explore,
        )
        self.runs = runs
        self.testing = False

    def begin(self, copies: int, testing: bool) -> None:
        self.q_net.set_copies(copies)
        self.explore.set_copies(copies)
        self.testing = testing
        self.streak = torch.zeros(self.runs * copies, dtype=torch.long)
        self.run = torch.arange(self.runs).repeat_interleave(copies)
        self.cost_copy = self.query_cost.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():
            self.policy(td)
        td.set(("gate", "wants"), td["gate", "rl_choice"] == QUERY)
        return td

    def reward(self, failure: torch.Tensor, queried: torch.Tensor) -> torch.Tensor:
        """+50 success, -0.3 failure, +50 more once the last five steps succeeded."""
        cfg = self.cfg
        self.streak = torch.where(failure, 0, self.streak + 1)
        r = torch.where(failure, cfg.reward_failure, cfg.reward_success)
        r = r + torch.where(self.streak >= cfg.streak_length, cfg.reward_streak, 0.0)
        return r - queried.float() * self.cost_copy

    @torch.no_grad()
    def learn(self, td: TensorDictBase, active: torch.Tensor) -> None:
        """Tabular Q-learning: Q(s,a) += α (r + γ max Q(s') - Q(s,a)), per run."""
        if self.testing:
            return
        choice = td["gate", "rl_choice"]
        r = self.reward(td["next", "failure"], td["gate", "query"])
        state, next_state = td["control_state"], td["next", "control_state"]
        weight, run = self.q_net.weight, self.run
        target = r + self.cfg.gamma * weight[run, :, next_state].max(-1).values
        error = target - weight[run, choice, state]
        step = self.cfg.alpha * error * active.float()  # training: one copy per run
        weight.index_put_((run, choice, state), step, accumulate=True)


class RunMLP(nn.Module):
    """A two-layer MLP with one set of weights per run, on the one-hot control
    state: ``[..., R·C] states -> [..., R·C, 2]`` Q-values."""

    def __init__(self, runs: int, num_inputs: int, hidden: int, generator: torch.Generator):
        super().__init__()
        self.num_inputs = num_inputs
        bound1, bound2 = 1 / num_inputs**0.5, 1 / hidden**0.5
        self.w1 = nn.Parameter((torch.rand(runs, hidden, num_inputs, generator=generator) * 2 - 1) * bound1)
        self.b1 = nn.Parameter(torch.zeros(runs, hidden))
        self.w2 = nn.Parameter((torch.rand(runs, 2, hidden, generator=generator) * 2 - 1) * bound2)
        self.b2 = nn.Parameter(torch.zeros(runs, 2))

    def set_copies(self, copies: int) -> None:
        pass  # the MLP reads the copies off its input's shape

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        runs = self.w1.shape[0]
        x = nn.functional.one_hot(state, self.num_inputs).to(torch.float32)
        x = x.reshape(*x.shape[:-2], runs, -1, self.num_inputs)  # [..., R, C, S]
        h = torch.relu(torch.einsum("...rcs,rhs->...rch", x, self.w1) + self.b1.unsqueeze(1))
        q = torch.einsum("...rch,rah->...rca", h, self.w2) + self.b2.unsqueeze(1)
        return q.reshape(*q.shape[:-3], -1, 2)


class DQNGate(RLGate):
    """The RL gate as a real DQN for large state spaces: per-run MLP Q-networks,
    a replay buffer, a target network (soft updates) and TorchRL's ``DQNLoss``.

    Its defaults were chosen by measurement on Strategy, RL Train+Test
    (``docs/results/README.md``). The gate decides over control states while the
    black box is hidden, so values drift with the learner's policy; what works is
    what the tabular gate's α = 0.5 does: weigh recent experience. Hence a small
    replay buffer (the last 100 steps), a learning rate of 0.01, a target network
    that follows at tau = 0.1, and rewards scaled so the largest step reward is 1
    (the greedy choice does not change with a positive scale; Adam's steps fit
    values near 10 rather than 1,000).

    Its replay sampling uses torch's global generator (seeded by the trainer), so
    unlike the tabular gate its runs are reproducible per batch, not per run."""

    def __init__(self, num_states: int, runs: int, cfg: RLGateConfig, query_cost: torch.Tensor, rng: CounterRNG,
                 epsilon: torch.Tensor | None = None, hidden: int = 32, buffer_size: int = 100,
                 batch_size: int = 32, lr: float = 1e-2, tau: float = 0.1, seed: int = 0,
                 reward_scale: float | None = None, loss_function: str = "l2"):
        super().__init__(num_states, runs, cfg, query_cost, rng, epsilon)
        from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        from torchrl.objectives import DQNLoss, SoftUpdate

        torch.manual_seed(seed)
        self.q_net = RunMLP(runs, num_states, hidden, torch.Generator().manual_seed(seed))
        self.policy[0].module = self.q_net
        actor = TensorDictModule(self.q_net, in_keys=["control_state"], out_keys=["action_value"])
        from torchrl.modules import QValueActor

        self.loss = DQNLoss(QValueActor(actor, spec=Categorical(2), action_space="categorical"),
                            loss_function=loss_function, delay_value=True, action_space="categorical")
        largest = max(abs(cfg.reward_success + cfg.reward_streak), abs(cfg.reward_failure), 1e-9)
        self.reward_scale = 1.0 / largest if reward_scale is None else reward_scale
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.target_update = SoftUpdate(self.loss, tau=tau)
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=lr)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(buffer_size), batch_size=batch_size)
        self.batch_size = batch_size

    def learn(self, td: TensorDictBase, active: torch.Tensor) -> None:
        if self.testing:
            return
        r = self.reward(td["next", "failure"], td["gate", "query"]) * self.reward_scale
        self.buffer.add(TensorDict({
            "control_state": td["control_state"], "action": td["gate", "rl_choice"],
            "next": {"control_state": td["next", "control_state"], "reward": r.unsqueeze(-1),
                     "done": torch.zeros_like(r, dtype=torch.bool).unsqueeze(-1),
                     "terminated": torch.zeros_like(r, dtype=torch.bool).unsqueeze(-1)},
        }, batch_size=td.batch_size))
        if len(self.buffer) < self.batch_size:
            return
        sample = self.buffer.sample()
        loss = self.loss(sample)["loss"]
        self.optim.zero_grad()
        loss.backward()
        self.optim.step()
        self.target_update.step()
