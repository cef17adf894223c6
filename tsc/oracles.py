"""Oracles (docs: model.md and oracles.md): who answers a query.

An oracle maps the joint state to a set of actions; the answer is one action drawn
uniformly from that set. The table oracles are answer-set tables of the joint state,
which :class:`tsc.envs.oracle.OracleTransform` reads (the general loop) as the fused
loop does:

- ``teacher``: the actions of highest value on the fully observed joint MDP;
- ``expert``: the actions the black box accepts now (myopic);
- ``adversary``: the executable action of *lowest* teacher value (it misleads);
- ``human``: a person, asked only when the gate queries (:mod:`tsc.people`).

Any of them errs with ``oracle.error_rate`` (a noisy oracle). Beyond one table,
``drifting`` answers as one table oracle, then, after a number of queries, as another;
and a ``panel`` asks one of several members chosen by the trust it learned in them
(:class:`tsc.core.PanelSpec`, :mod:`tsc.panel`).
"""

from __future__ import annotations

import torch

from tsc.core import ORACLES
from tsc.scenarios import SharedAutomata


def teacher_values(scenario: SharedAutomata, gamma: float = 0.9, tol: float = 1e-10) -> torch.Tensor:
    """The joint MDP's action values ``[control_state, black_box_state, action]``
    (``-inf`` where the control cannot execute the action).

    Value iteration on the fully observed joint MDP: reward 1 per successful step,
    on a failure the black box moves uniformly among its enabled actions.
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
    return q


def teacher_answers(scenario: SharedAutomata, gamma: float = 0.9) -> torch.Tensor:
    """Teacher: the control actions maximising the joint system's discounted return,
    ``[control_state, black_box_state, action]``."""
    return _best(teacher_values(scenario, gamma))


def adversary_answers(scenario: SharedAutomata, gamma: float = 0.9) -> torch.Tensor:
    """Adversary: the executable control actions of lowest teacher value."""
    return _worst(teacher_values(scenario, gamma))


def _best(q: torch.Tensor) -> torch.Tensor:
    return q >= q.max(-1, keepdim=True).values - 1e-7


def _worst(q: torch.Tensor) -> torch.Tensor:
    low = q.masked_fill(q == float("-inf"), float("inf")).min(-1, keepdim=True).values
    return (q <= low + 1e-7) & (q > float("-inf"))


def expert_answers(scenario: SharedAutomata) -> torch.Tensor:
    """Expert: the actions the black box accepts now, ``[black_box_state, action]``."""
    return scenario.black_box_next >= 0


def answer_tables(scenario: SharedAutomata, gamma: float = 0.9) -> torch.Tensor:
    """Every oracle of :data:`ORACLES` as an answer-set table of the joint state,
    ``[oracle, control_state, black_box_state, action]``."""
    q = teacher_values(scenario, gamma)  # value iteration once, for the teacher and the adversary
    teacher = _best(q)
    tables = {"teacher": teacher, "expert": expert_answers(scenario).unsqueeze(0).expand_as(teacher),
              "adversary": _worst(q),
              "human": torch.ones_like(teacher)}  # a person answers when asked (tsc.people); never read
    return torch.stack([tables[name] for name in ORACLES])


def restriction_answer_tables(teacher: torch.Tensor, expert: torch.Tensor, num_states: int) -> torch.Tensor:
    """The tables of a restriction domain whose answers do not depend on the control's
    state (Lunar Lander, lane changes): ``teacher`` and ``expert`` are
    ``[black_box_state, action]``; the adversary answers the opposite of the teacher.
    Returns ``[oracle, control_state, black_box_state, action]`` over :data:`ORACLES`."""
    tables = {"teacher": teacher, "expert": expert, "adversary": ~teacher, "human": torch.ones_like(teacher)}
    return torch.stack([tables[name] for name in ORACLES]).unsqueeze(1).expand(len(ORACLES), num_states,
                                                                                *teacher.shape)
