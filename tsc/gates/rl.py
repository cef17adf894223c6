"""``heuristic=rl`` (the paper's §IV-C): Q-learning of the query decision over control
states, actions {learned, query} (:mod:`tsc.gates.q_learning`: the Q-network, built
DQN-style from TorchRL parts, imported only by the batches that step it in Python).
Every number of the rule (α, γ, the rewards, ε, the query cost) may differ between the
runs of a batch. ``heuristic.variant=dqn`` is a real DQN for large state spaces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from tsc.core import ConfigError
from tsc.gates import Gate, GateConfig, GateContext
from tsc.plugins import per_run, setting
from tsc.rng import CounterRNG

VARIANTS = ("tabular", "dqn")


@dataclass
class RLConfig(GateConfig):
    """RL: a Q-function over control states with actions {learned, query}, ε-greedy in
    training, greedy and frozen at test (the paper's values)."""

    name: str = "rl"
    epsilon: float = per_run(0.05, "exploration rate of the ε-greedy query decision in training", low=0.0, high=1.0,
                             probe={"values": (0.05, 0.5)})
    alpha: float = per_run(0.5, "learning rate α of the Q-learning update", low=0.0, high=1.0, low_open=True,
                           probe={"values": (0.5, 0.1)})
    gamma: float = per_run(0.9, "discount γ of the Q-learning target", low=0.0, high=1.0, high_open=True,
                           probe={"values": (0.9, 0.2)})
    reward_success: float = per_run(50.0, "reward of a successful step", probe={"values": (50.0, 5.0)})
    reward_failure: float = per_run(-0.3, "reward of a failed step", probe={"values": (-0.3, -30.0)})
    reward_streak: float = per_run(50.0, "extra reward once the last streak_length steps all succeeded",
                                   probe={"values": (50.0, 0.0)})
    streak_length: int = per_run(5, "the successful steps in a row that earn reward_streak", low=1,
                                 probe={"values": (5, 1)})
    query_cost: float = per_run(0.0, "subtracted from the reward of every step that queried", low=0.0,
                                probe={"values": (0.0, 40.0)})
    variant: str = setting("tabular", "tabular: the paper's Q-table; dqn: an MLP with a replay buffer and a target "
                           "network (its runs are reproducible per batch, not per run)", choices=VARIANTS)


class RLGatePlugin(Gate):
    name = "rl"
    schema = RLConfig
    label = "RL"
    adaptive = True
    knob = "query_cost"
    native = True
    version = 2  # 2: every number of the rule per run

    def batch_key(self, cfg: RLConfig) -> dict[str, Any]:
        """A DQN's batch shares one network's discount and rewards: every field is the batch's."""
        if cfg.variant == "dqn":
            return {f.name: getattr(cfg, f.name) for f in self.fields if f.name not in ("at_test", "budget", "epsilon")}
        return super().batch_key(cfg)

    def _dqn(self, ctx: GateContext) -> bool:
        """Whether the batch's RL runs are DQN's (a batch holds one variant: batch_key keeps them apart)."""
        variants = {r.gate.variant for r in ctx.table.runs if r.heuristic == self.name}
        if len(variants) > 1:
            raise ConfigError(f"one batch holds one heuristic.variant, not {sorted(variants)}: train them apart")
        return variants == {"dqn"}

    @staticmethod
    def _rewards(ctx: GateContext):
        from tsc.gates.q_learning import Rewards  # TorchRL: only for the batches that step the gate in Python

        return Rewards({name: ctx.values(name) for name in Rewards.NAMES})

    def make_state(self, ctx: GateContext) -> dict[str, Any]:
        """The Q-table ``[run, {learned, query}, control state]`` (the native loops' too),
        or the DQN gate (its network is what it learns)."""
        if ctx.num_states is None:
            raise ConfigError("heuristic=rl decides over the discrete control state, which this domain does not give")
        if not self._dqn(ctx):
            return {"q_table": torch.zeros(len(ctx.table.runs), 2, ctx.num_states)}
        from tsc.gates.q_learning import DQNGate

        first = next(r.gate for r in ctx.table.runs if r.heuristic == self.name)
        largest = max(abs(first.reward_success + first.reward_streak), abs(first.reward_failure), 1e-9)
        seeds = ctx.table.seed
        return {"dqn": DQNGate(ctx.num_states, len(seeds), self._rewards(ctx), CounterRNG(seeds),
                               epsilon=ctx.values("epsilon"), seed=int(seeds[0]), reward_scale=1.0 / largest,
                               gamma=first.gamma)}

    def module(self, ctx: GateContext):
        from tsc.gates.q_learning import RLGate

        if "dqn" in ctx.state:  # the trainer's: its network is what the batch learns
            return ctx.state["dqn"]
        return RLGate(ctx.num_states, len(ctx.table.seed), self._rewards(ctx), CounterRNG(ctx.table.seed),
                      epsilon=ctx.values("epsilon"), q_table=ctx.state["q_table"])

    def learned_tensors(self, state: dict[str, Any]) -> list[torch.Tensor]:
        return [state["q_table"]] if "q_table" in state else []

    def save_state(self, state: dict[str, Any], runs: slice, states: slice) -> dict[str, Any]:
        if "q_table" in state:
            return {"q_table": state["q_table"][runs][:, :, states].clone()}
        dqn = {k: v.detach()[runs].clone() for k, v in state["dqn"].q_net.state_dict().items()}
        dqn["w1"] = dqn["w1"][..., states].clone()
        return {"dqn": dqn}

    def load_state(self, state: dict[str, Any], saved: dict[str, Any]) -> None:
        kind = "q_table" if "q_table" in state else "dqn"
        if saved.get(kind) is None:
            raise ConfigError(f"the run trained no {'RL gate' if kind == 'q_table' else 'DQN gate'}: a test with "
                              f"heuristic=rl{' heuristic.variant=dqn' if kind == 'dqn' else ''} needs a run trained "
                              "with it")
        if kind == "q_table":
            state["q_table"].copy_(saved["q_table"])
        else:
            state["dqn"].q_net.load_state_dict(saved["dqn"])

    def reads_finished_copies(self, ctx: GateContext) -> bool:
        return "dqn" in (ctx.state or {})  # its replay buffer takes every copy's steps


GATE = RLGatePlugin()
