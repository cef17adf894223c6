"""Oracles (SPEC §2.3): who answers a query, and a Transform that injects the answer.

An oracle maps the joint state to a set of actions; the answer is one action drawn
uniformly from that set. The :class:`OracleTransform` writes the answer into every
observation, whether or not the control queries: the gate decides whether it is
*used*, which keeps the draw sequence, and so the run, independent of the gate.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Categorical, Composite
from torchrl.envs import Transform

from tsc.rng import CounterRNG, derive_keys
from tsc.scenarios import SharedAutomata

ORACLES = ("teacher", "expert")


def teacher_answers(scenario: SharedAutomata, gamma: float = 0.9, tol: float = 1e-10) -> torch.Tensor:
    """Teacher: control actions maximising the joint system's discounted return.

    Value iteration on the fully observed joint MDP: reward 1 per successful step,
    on a failure the black box moves uniformly among its enabled actions. Returns a
    boolean tensor ``[control_state, black_box_state, action]`` of optimal actions.
    """
    control_next = scenario.control_next
    black_box_next = scenario.black_box_next
    n_c, n_a = control_next.shape
    n_e = black_box_next.shape[0]
    control_ok = (control_next >= 0)[:, None, :].expand(n_c, n_e, n_a)
    black_box_ok = (black_box_next >= 0)[None, :, :].expand(n_c, n_e, n_a)
    success = control_ok & black_box_ok
    c_idx = torch.arange(n_c)[:, None, None].expand(n_c, n_e, n_a)
    c_after = torch.where(success, control_next.clamp(min=0)[:, None, :].expand(n_c, n_e, n_a), c_idx)
    e_after = black_box_next.clamp(min=0)[None, :, :].expand(n_c, n_e, n_a)
    own = (black_box_next >= 0).double()
    own = own / own.sum(-1, keepdim=True)  # [e, a_E]: the black box's uniform choice on a failure
    value = torch.zeros(n_c, n_e, dtype=torch.float64)
    for _ in range(100_000):
        # On a failure the control stays and the black box moves by its own choice.
        fail_value = (value[:, black_box_next.clamp(min=0)] * own[None]).sum(-1)  # [c, e]
        q = torch.where(success, 1.0 + gamma * value[c_after, e_after], gamma * fail_value[:, :, None])
        q = q.masked_fill(~control_ok, float("-inf"))
        new_value = q.max(-1).values
        if (new_value - value).abs().max() < tol:
            value = new_value
            break
        value = new_value
    return q >= q.max(-1, keepdim=True).values - 1e-7


def expert_answers(scenario: SharedAutomata) -> torch.Tensor:
    """Expert: the actions the black box accepts now, ``[black_box_state, action]``."""
    return scenario.black_box_next >= 0


def answer_tables(scenario: SharedAutomata, gamma: float = 0.9) -> torch.Tensor:
    """Every oracle of :data:`ORACLES` as an answer-set table of the joint state,
    ``[oracle, control_state, black_box_state, action]``."""
    teacher = teacher_answers(scenario, gamma)
    expert = expert_answers(scenario).unsqueeze(0).expand_as(teacher)
    return torch.stack([teacher, expert])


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
