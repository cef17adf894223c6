"""The Transform that injects the oracle's answer into every observation.

It answers whether or not the control queries: the gate decides whether the answer
is *used*, which keeps the draw sequence, and so the run, independent of the gate.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Categorical, Composite
from torchrl.envs import Transform

from tsc.oracles.tables import answer_tables
from tsc.rng import CounterRNG, derive_keys
from tsc.scenarios import SharedAutomata


class OracleTransform(Transform):
    """Injects ``("oracle", "action")``, ``("oracle", "available")`` and
    ``("oracle", "erred")`` into observations.

    ``tables[k]`` is oracle ``k``'s answer set for every joint state; ``kind`` (per
    environment copy, an index into ``tables``) and ``error_rate`` (per copy) make
    one transform serve a batch of runs with different oracles. With probability
    ``error_rate`` the answer is replaced by a uniformly drawn action outside the
    answer set (a misleading oracle, the paper's future work).
    """

    def __init__(self, tables: torch.Tensor, kind: torch.Tensor, error_rate: torch.Tensor):
        super().__init__(in_keys=[], out_keys=[("oracle", "action"), ("oracle", "available")])
        self.register_buffer("tables", tables.bool().contiguous())  # [oracle, control_state, black_box_state, action]
        self.register_buffer("kind", kind.long())
        self.register_buffer("error_rate", error_rate.float())
        self.num_actions = tables.shape[-1]
        self.rng = CounterRNG(derive_keys(0, torch.arange(kind.numel())))

    @classmethod
    def for_scenario(cls, scenario: SharedAutomata, kind: torch.Tensor, error_rate: torch.Tensor, gamma: float = 0.9):
        """Teacher by value iteration, expert = the black box's enabled actions."""
        return cls(answer_tables(scenario, gamma), kind, error_rate)

    def set_stream_keys(self, keys: torch.Tensor) -> None:
        self.rng.reseed(keys)

    def answer_set(self, control: torch.Tensor, black_box: torch.Tensor) -> torch.Tensor:
        return self.tables[self.kind, control, black_box]

    def _inject(self, tensordict: TensorDictBase) -> TensorDictBase:
        available = self.answer_set(tensordict["control_state"], tensordict["black_box", "state"])
        answer = self.rng.choice(available)
        wrong = ~available
        errs = (self.rng.uniform() < self.error_rate) & wrong.any(-1)
        answer = torch.where(errs, self.rng.choice(wrong), answer)
        tensordict.set(("oracle", "action"), answer)
        tensordict.set(("oracle", "available"), available)
        tensordict.set(("oracle", "erred"), errs)
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._inject(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._inject(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape
        observation_spec["oracle"] = Composite(
            action=Categorical(self.num_actions, shape=shape, dtype=torch.long),
            available=Binary(self.num_actions, shape=shape + (self.num_actions,), dtype=torch.bool),
            erred=Categorical(2, shape=shape, dtype=torch.bool),
            shape=shape,
        )
        return observation_spec
