"""The RL gate's Q-learning machinery (``heuristic=rl``, declared in :mod:`tsc.gates.rl`),
built DQN-style from TorchRL parts: imported only by the batches that step it on the
general loop (TorchRL is heavy; the native loops never need it).

A Q-network (per-run, linear on the one-hot control state, which *is* a Q-table),
``QValueModule`` (greedy action and values) and an ``EGreedyModule`` (ε-greedy in
training; at test the exploration type is deterministic, so the gate is greedy, and it
is frozen). The update is tabular Q-learning, written in closed form for speed;
``tests/test_heuristics.py`` shows it is exactly one SGD step of TorchRL's ``DQNLoss``
on this network. :class:`DQNGate` is a real DQN for large state spaces: an MLP, a replay
buffer, a target network with soft updates and TorchRL's ``DQNLoss``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule, QValueModule

from tsc.rng import CounterRNG

__all__ = ["DQNGate", "RLGate", "Rewards", "RunLinear", "RunMLP"]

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


class Rewards:
    """The per-run numbers of the gate's reward and update (``[R]`` each, float32;
    ``streak_length`` int64), repeated per copy by :meth:`per_copy`."""

    NAMES = ("alpha", "gamma", "reward_success", "reward_failure", "reward_streak", "streak_length", "query_cost")

    def __init__(self, values: dict[str, torch.Tensor]):
        self.values = {name: values[name] for name in self.NAMES}
        self.per_copy(1)

    @classmethod
    def of(cls, configs: list) -> "Rewards":
        """The numbers of these runs' configs."""
        return cls({name: torch.tensor([getattr(c, name) for c in configs],
                                       dtype=torch.int64 if name == "streak_length" else torch.float32)
                    for name in cls.NAMES})

    def per_copy(self, copies: int) -> None:
        for name, value in self.values.items():
            setattr(self, name, value.repeat_interleave(copies))


class RLGate(TensorDictModuleBase):
    """The tabular gate: writes ``("gate", "q_values")`` and ``("gate", "wants")``;
    :meth:`learn` updates its Q-table; ``streams``: its exploration draws."""

    in_keys = ["control_state"]
    out_keys = [("gate", "wants"), ("gate", "q_values")]

    def __init__(self, num_states: int, runs: int, rewards: Rewards, rng: CounterRNG, epsilon: torch.Tensor,
                 q_table: torch.Tensor | None = None):
        super().__init__()
        self.rewards = rewards
        self.q_net = RunLinear(runs, num_states, 2, weight=q_table)
        spec = Categorical(2, dtype=torch.long)
        keys = dict(action_value_key=("gate", "q_values"),
                    out_keys=[("gate", "rl_choice"), ("gate", "q_values"), ("gate", "chosen_q")])
        self.explore = SeededEGreedyModule(spec, epsilon, rng, action_key=("gate", "rl_choice"))
        self.policy = TensorDictSequential(
            TensorDictModule(self.q_net, in_keys=["control_state"], out_keys=[("gate", "q_values")]),
            QValueModule(spec=spec, **keys),
            self.explore,
        )
        self.runs = runs
        self.testing = False
        self.streams = {"rl": rng}

    def begin(self, copies: int, testing: bool) -> None:
        self.q_net.set_copies(copies)
        self.explore.set_copies(copies)
        self.rewards.per_copy(copies)
        self.testing = testing
        self.streak = torch.zeros(self.runs * copies, dtype=torch.long)
        self.run = torch.arange(self.runs).repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():
            self.policy(td)
        td.set(("gate", "wants"), td["gate", "rl_choice"] == QUERY)
        return td

    def reward(self, failure: torch.Tensor, queried: torch.Tensor) -> torch.Tensor:
        """+50 success, -0.3 failure, +50 more once the last five steps succeeded
        (the paper's values; each run its own), minus the query cost."""
        w = self.rewards
        self.streak = torch.where(failure, 0, self.streak + 1)
        r = torch.where(failure, w.reward_failure, w.reward_success)
        r = r + torch.where(self.streak >= w.streak_length, w.reward_streak, 0.0)
        return r - queried.float() * w.query_cost

    @torch.no_grad()
    def learn(self, td: TensorDictBase, active: torch.Tensor) -> None:
        """Tabular Q-learning: Q(s,a) += α (r + γ max Q(s') - Q(s,a)), per run."""
        if self.testing:
            return
        choice = td["gate", "rl_choice"]
        r = self.reward(td["next", "failure"], td["gate", "query"])
        state, next_state = td["control_state"], td["next", "control_state"]
        weight, run = self.q_net.weight, self.run
        target = r + self.rewards.gamma * weight[run, :, next_state].max(-1).values
        error = target - weight[run, choice, state]
        step = self.rewards.alpha * error * active.float()  # training: one copy per run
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
    values near 10 rather than 1,000). Its discount and rewards are its batch's
    (the DQN jobs of a batch share them: :meth:`tsc.gates.rl.RLGatePlugin.batch_key`).

    Its replay sampling uses torch's global generator (seeded by the trainer), so
    unlike the tabular gate its runs are reproducible per batch, not per run."""

    def __init__(self, num_states: int, runs: int, rewards: Rewards, rng: CounterRNG, epsilon: torch.Tensor,
                 hidden: int = 32, buffer_size: int = 100, batch_size: int = 32, lr: float = 1e-2, tau: float = 0.1,
                 seed: int = 0, reward_scale: float | None = None, loss_function: str = "l2", gamma: float = 0.9):
        super().__init__(num_states, runs, rewards, rng, epsilon)
        from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        from torchrl.modules import QValueActor
        from torchrl.objectives import DQNLoss, SoftUpdate

        torch.manual_seed(seed)
        self.q_net = RunMLP(runs, num_states, hidden, torch.Generator().manual_seed(seed))
        self.policy[0].module = self.q_net
        actor = TensorDictModule(self.q_net, in_keys=["control_state"], out_keys=["action_value"])
        self.loss = DQNLoss(QValueActor(actor, spec=Categorical(2), action_space="categorical"),
                            loss_function=loss_function, delay_value=True, action_space="categorical")
        self.reward_scale = reward_scale
        self.loss.make_value_estimator(gamma=gamma)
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
