"""The answer tables a domain gives its oracles (docs: model.md and oracles.md).

An oracle maps the joint state to a set of actions; the answer is one action drawn
uniformly from that set. What each kind of knowledge answers is a table of the joint
state, one per name of :data:`tsc.core.TABLES`, which
:class:`tsc.envs.oracle.OracleTransform` reads (the general loop) as the fused loop
does; every oracle (:mod:`tsc.oracles`) answers from one of them:

- ``teacher``: the actions of highest value on the fully observed joint MDP;
- ``expert``: the actions the black box accepts now (myopic);
- ``adversary``: the executable action of *lowest* teacher value (it misleads).
"""

from __future__ import annotations

import logging
import time

import torch

from tsc import native
from tsc.core import TABLES
from tsc.native import addr
from tsc.scenarios import SharedAutomata

PROGRESS_EVERY = 2.0  # seconds of value iteration between progress lines
MAX_SWEEPS = 100_000  # value iteration stops here if it has not converged


class _JointMDP:
    """The joint MDP's Bellman backup as gathers over ``[black_box_state, control_state]``
    value tables (black box first: a failure's moves are then whole rows): per action,
    the rows the black box moves to and the columns the control moves to. A value table
    padded with a row and a column of ``-inf`` stands for the moves that are not
    enabled, so no ``[c, e, a]`` index is ever built."""

    def __init__(self, scenario: SharedAutomata, gamma: float):
        control_next, black_box_next = scenario.control_next, scenario.black_box_next
        self.n_c, self.n_a = control_next.shape
        self.n_e = black_box_next.shape[0]
        self.gamma = gamma
        self.rows = torch.where(black_box_next >= 0, black_box_next, self.n_e).T.contiguous()  # [a, e]
        self.cols = torch.where(control_next >= 0, control_next, self.n_c).T.contiguous()  # [a, c]
        self.moved = black_box_next.clamp(min=0).T.contiguous()  # [a, e]: where the black box goes on its own
        own = (black_box_next >= 0).double()
        self.own = (own / own.sum(-1, keepdim=True)).T[:, :, None].contiguous()  # [a, e, 1]: its uniform choice
        self.control_ok = control_next >= 0
        # a failure is possible where an action the control can execute is one the black box cannot
        self.can_fail = (self.control_ok[None, :, :] & (black_box_next < 0)[:, None, :]).any(-1)  # [e, c]
        self.padded = torch.full((self.n_e + 1, self.n_c + 1), float("-inf"), dtype=torch.float64)

    def _next(self, a: int) -> torch.Tensor:
        """``value[black_box_next, control_next]`` for action ``a`` (-inf where it does not succeed)."""
        return self.padded.index_select(0, self.rows[a]).index_select(1, self.cols[a])

    def _fail(self, value: torch.Tensor) -> torch.Tensor:
        """On a failure the control stays and the black box moves by its own choice."""
        fail = torch.zeros_like(value)
        for a in range(self.n_a):
            fail.addcmul_(value.index_select(0, self.moved[a]), self.own[a])
        return fail

    def backup(self, value: torch.Tensor) -> torch.Tensor:
        """The value of the best action in every joint state."""
        self.padded[: self.n_e, : self.n_c] = value
        best = self._next(0)
        for a in range(1, self.n_a):
            torch.maximum(best, self._next(a), out=best)
        fail = self._fail(value).mul_(self.gamma).masked_fill_(~self.can_fail, float("-inf"))
        return torch.maximum(best.mul_(self.gamma).add_(1.0), fail)  # rounding is monotone: max commutes

    def q(self, value: torch.Tensor) -> torch.Tensor:
        """Every action's value ``[c, e, a]`` (-inf where the control cannot execute it)."""
        self.padded[: self.n_e, : self.n_c] = value
        fail = self._fail(value).mul_(self.gamma)
        columns = []
        for a in range(self.n_a):
            after = self._next(a)
            columns.append(torch.where(after > float("-inf"), 1.0 + self.gamma * after, fail).T)
        q = torch.stack(columns, dim=-1)
        return q.masked_fill_(~self.control_ok[:, None, :], float("-inf"))


def teacher_values(scenario: SharedAutomata, gamma: float = 0.9, tol: float = 1e-10) -> torch.Tensor:
    """The joint MDP's action values ``[control_state, black_box_state, action]``
    (``-inf`` where the control cannot execute the action).

    Value iteration on the fully observed joint MDP: reward 1 per successful step,
    on a failure the black box moves uniformly among its enabled actions. It runs in
    the native module where it is built (the same numbers, ``tsc/csrc/fused.cpp``),
    else as torch gathers (:meth:`_JointMDP.backup`); a long one (large automata) says
    how far it is on the ``tsc`` logger.
    """
    mdp = _JointMDP(scenario, gamma)
    iterate = _native_iteration if native.available() else _torch_iteration
    return mdp.q(iterate(mdp, tol, _Progress(mdp, tol)))


class _Progress:
    """A progress line every :data:`PROGRESS_EVERY` seconds of value iteration."""

    def __init__(self, mdp: _JointMDP, tol: float):
        self.mdp, self.tol = mdp, tol
        self.start = self.said = time.perf_counter()

    def __call__(self, sweep: int, change: float) -> None:
        now = time.perf_counter()
        if now - self.said >= PROGRESS_EVERY:
            self.said = now
            logging.getLogger("tsc").info(
                f"[tsc] teacher's value iteration over {self.mdp.n_c} x {self.mdp.n_e} joint states: sweep {sweep}, "
                f"largest change {change:.1e} (done below {self.tol:.0e}), {now - self.start:.0f} s")


def _torch_iteration(mdp: _JointMDP, tol: float, progress: _Progress) -> torch.Tensor:
    """Jacobi value iteration to a largest change below ``tol`` (that last sweep not
    kept), at most :data:`MAX_SWEEPS` sweeps: the value table ``[black_box_state,
    control_state]``. The reference the native sweeps compute."""
    value = torch.zeros(mdp.n_e, mdp.n_c, dtype=torch.float64)
    for sweep in range(1, MAX_SWEEPS + 1):
        new_value = mdp.backup(value)
        change = float((new_value - value).abs().max())
        if change < tol:
            break
        value = new_value
        progress(sweep, change)
    return value


def _torch_fuses() -> bool:
    """Whether torch's ``addcmul_`` (:meth:`_JointMDP._fail`) rounds ``self + t1 * t2``
    once (an FMA: its AVX2 / AVX512 kernels) or twice (its default kernels); the
    native sweeps round as it does. Probed on the broadcast shape ``_fail`` uses."""
    tiny = 2.0 ** -30  # (1 + tiny)(1 - tiny) = 1 - 2^-60 rounds to 1: -1 + it is 0 unless fused
    probe = torch.full((2, 67), -1.0, dtype=torch.float64)
    probe.addcmul_(torch.full((2, 67), 1 + tiny, dtype=torch.float64),
                   torch.full((2, 1), 1 - tiny, dtype=torch.float64))
    return bool((probe != 0).all())


class _NativeSweeps:
    """The native module's sweeps of :meth:`_JointMDP.backup` (``value_iteration`` in
    ``tsc/csrc/fused.cpp``) over the buffers this holds."""

    def __init__(self, mdp: _JointMDP):
        self.mdp = mdp
        self.own = mdp.own[:, :, 0].contiguous()  # [a, e]
        self.can_fail = mdp.can_fail.to(torch.uint8).contiguous()  # [e, c]
        self.sweeps = torch.zeros(1, dtype=torch.int64)
        self.change = torch.zeros(1, dtype=torch.float64)
        self.args = {"control_states": mdp.n_c, "black_box_states": mdp.n_e, "num_actions": mdp.n_a,
                     "rows": addr(mdp.rows), "cols": addr(mdp.cols), "moved": addr(mdp.moved),
                     "own": addr(self.own), "can_fail": addr(self.can_fail), "gamma": float(mdp.gamma),
                     "fused": int(_torch_fuses()), "sweeps_out": addr(self.sweeps), "change_out": addr(self.change)}

    def __call__(self, value: torch.Tensor, tol: float, max_sweeps: int, seconds: float = float("inf"),
                 threads: int | None = None) -> tuple[int, float]:
        """Sweeps on ``value`` (``[black_box_state, control_state]`` float64, in place)
        until the largest change is below ``tol`` (that sweep not kept), ``max_sweeps``
        sweeps, or ``seconds`` have passed: the sweeps done and the last one's largest change."""
        assert value.dtype == torch.float64 and value.shape == (self.mdp.n_e, self.mdp.n_c)
        native.module.value_iteration({**self.args, "value": addr(value), "tol": float(tol),
                                       "max_sweeps": int(max_sweeps), "seconds": float(seconds),
                                       "threads": threads or torch.get_num_threads()})
        return int(self.sweeps[0]), float(self.change[0])


def _native_iteration(mdp: _JointMDP, tol: float, progress: _Progress) -> torch.Tensor:
    """:func:`_torch_iteration` in the native module (the same numbers), in calls of
    at most :data:`PROGRESS_EVERY` seconds, saying how far it is between them."""
    sweeps = _NativeSweeps(mdp)
    value = torch.zeros(mdp.n_e, mdp.n_c, dtype=torch.float64)
    done = 0
    while done < MAX_SWEEPS:
        count, change = sweeps(value, tol, MAX_SWEEPS - done, PROGRESS_EVERY)
        done += count
        if change < tol:
            break
        progress(done, change)
    return value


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
    """Every table of :data:`~tsc.core.TABLES` as an answer set of the joint state,
    ``[table, control_state, black_box_state, action]``."""
    q = teacher_values(scenario, gamma)  # value iteration once, for the teacher and the adversary
    teacher = _best(q)
    tables = {"teacher": teacher, "expert": expert_answers(scenario).unsqueeze(0).expand_as(teacher),
              "adversary": _worst(q)}
    return torch.stack([tables[name] for name in TABLES])


def restriction_answer_tables(teacher: torch.Tensor, expert: torch.Tensor, num_states: int) -> torch.Tensor:
    """The tables of a restriction domain whose answers do not depend on the control's
    state (Lunar Lander, lane changes): ``teacher`` and ``expert`` are
    ``[black_box_state, action]``; the adversary answers every action the teacher does
    not (the other one, with two actions). Returns ``[table, control_state,
    black_box_state, action]`` over :data:`~tsc.core.TABLES`."""
    tables = {"teacher": teacher, "expert": expert, "adversary": ~teacher}
    return torch.stack([tables[name] for name in TABLES]).unsqueeze(1).expand(len(TABLES), num_states,
                                                                               *teacher.shape)
