"""Oracles (SPEC §2.3): who answers a query.

An oracle maps the joint state to a set of actions; the answer is one action drawn
uniformly from that set. Every oracle here is an answer-set table of the joint
state, which :class:`tsc.envs.oracle.OracleTransform` reads (the general loop) as
the fused loop does.
"""

from __future__ import annotations

import torch

from tsc.scenarios import SharedAutomata

ORACLES = ("teacher", "expert", "human")
PEOPLE = ("human",)  # oracles that are people: asked only when the gate queries (tsc.people)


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
    person = torch.ones_like(teacher)  # a person answers when asked (tsc.people); this table is never read
    return torch.stack([teacher, expert, person])
