import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from tests.conftest import load_scenario, needs_native, require_native
from tsc.envs import SharedAutomataEnv
from tsc.envs.oracle import OracleTransform
from tsc.oracles.tables import expert_answers, teacher_answers


def answers(name, table, control, black_box):
    s = load_scenario(name)
    row = table[s.control.states.index(control), s.black_box.states.index(black_box)]
    return {s.actions[i] for i in range(len(s.actions)) if row[i]}


def test_teacher_reference_answers():
    s = load_scenario("strategy")
    t = teacher_answers(s)
    assert answers("strategy", t, "g2", "e4") == {"b"}
    assert answers("strategy", t, "g2", "e5") == {"c"}
    lock = load_scenario("combination_lock")
    t = teacher_answers(lock)
    assert answers("combination_lock", t, "g0", "s0") == {"a"}
    assert answers("combination_lock", t, "g1", "s1") == {"b"}
    assert answers("combination_lock", t, "g2", "s2") == {"a"}
    assert answers("combination_lock", t, "g3", "s3") == {"c"}
    cases = load_scenario("cases")
    t = teacher_answers(cases)
    assert answers("cases", t, "g1", "e1") == {"a"}
    assert answers("cases", t, "g2", "e4") == {"b"}
    assert answers("cases", t, "g2", "e3") == {"c"}


def test_teacher_only_names_enabled_control_actions(scenario):
    t = teacher_answers(scenario)
    enabled = (scenario.control_next >= 0)[:, None, :]
    assert (t <= enabled).all() and t.any(-1).all()


def test_expert_is_the_black_box_enabled_set(scenario):
    e = expert_answers(scenario)
    assert torch.equal(e, scenario.black_box_next >= 0)
    s = load_scenario("strategy")
    # the expert's myopic answer at e4 is c: the trap the teacher avoids
    assert expert_answers(s)[s.black_box.states.index("e4")].tolist() == [False, False, True]


def test_transform_injects_answers_and_specs(scenario):
    n = 6
    kind = torch.tensor([0, 1] * 3)
    env = TransformedEnv(SharedAutomataEnv(scenario, n), OracleTransform.for_scenario(scenario, kind, torch.zeros(n)))
    check_env_specs(env)
    td = env.reset()
    assert td["oracle", "available"][td["oracle", "action"].new_tensor(range(n)), td["oracle", "action"]].all()
    expert = expert_answers(scenario)[td["black_box", "state"]]
    assert torch.equal(td["oracle", "available"][1::2], expert[1::2])


def test_error_rate_answers_outside_the_set():
    s = load_scenario("combination_lock")
    n = 2000
    env = TransformedEnv(SharedAutomataEnv(s, n), OracleTransform.for_scenario(s, torch.zeros(n), torch.full((n,), 0.3)))
    td = env.reset()
    right = td["oracle", "available"].gather(-1, td["oracle", "action"].unsqueeze(-1)).squeeze(-1)
    assert torch.equal(~right, td["oracle", "erred"])
    assert 0.25 < (~right).float().mean() < 0.35


def test_adversary_answers_the_executable_action_of_lowest_teacher_value(scenario):
    from tsc.oracles.tables import adversary_answers, teacher_values

    q = teacher_values(scenario)
    a = adversary_answers(scenario)
    enabled = (scenario.control_next >= 0)[:, None, :].expand_as(a)
    assert (a <= enabled).all() and a.any(-1).all()
    low = q.masked_fill(~enabled, float("inf")).min(-1).values
    assert torch.allclose(q.masked_fill(~a, float("inf")).min(-1).values, low)  # an answer is a lowest one
    assert (q.masked_fill(~a, float("-inf")).max(-1).values <= low + 1e-7).all()  # and only those


def test_adversary_hand_checked():
    from tsc.oracles.tables import adversary_answers

    lock = load_scenario("combination_lock")
    assert answers("combination_lock", adversary_answers(lock), "g0", "s0") == {"b"}  # into the sink
    assert answers("combination_lock", adversary_answers(lock), "g1", "s1") == {"a"}
    strategy = load_scenario("strategy")
    assert answers("strategy", adversary_answers(strategy), "g2", "e4") == {"c"}  # into the trap
    cases = load_scenario("cases")
    assert answers("cases", adversary_answers(cases), "g2", "e4") == {"c"}


def random_scenario(n_control, n_black_box, seed=0, actions=("a", "b", "c")):
    """Random shared automata: each state enables a random non-empty set of actions, each to a random state."""
    from tsc.scenarios import random_automata

    return random_automata(n_control, n_black_box, seed=seed, actions=actions)


def teacher_values_loop(scenario, gamma=0.9, tol=1e-10):
    """tsc.oracles.tables.teacher_values as it was before it gathered per action: the reference."""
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
    own = own / own.sum(-1, keepdim=True)
    value = torch.zeros(n_c, n_e, dtype=torch.float64)
    for _ in range(100_000):
        fail_value = (value[:, black_box_next.clamp(min=0)] * own[None]).sum(-1)
        q = torch.where(success, 1.0 + gamma * value[c_after, e_after], gamma * fail_value[:, :, None])
        q = q.masked_fill(~control_ok, float("-inf"))
        new_value = q.max(-1).values
        if (new_value - value).abs().max() < tol:
            break
        value = new_value
    return q


def _same(q, reference):
    assert q.dtype == torch.float64 and q.shape == reference.shape
    assert torch.equal(q == float("-inf"), reference == float("-inf"))
    finite = reference > float("-inf")
    assert (q[finite] - reference[finite]).abs().max() < 1e-9


def test_teacher_values_are_the_loops_on_the_use_cases(scenario):
    from tsc.oracles.tables import teacher_values

    for gamma in (0.9, 0.5):
        _same(teacher_values(scenario, gamma), teacher_values_loop(scenario, gamma))


@pytest.mark.parametrize("sizes, seed, actions", [((7, 5), 0, "abc"), ((30, 40), 1, "abc"), ((25, 9), 2, "ab"),
                                                  ((12, 20), 3, "abcde"), ((1, 1), 4, "a")])
def test_teacher_values_are_the_loops_on_random_automata(sizes, seed, actions):
    from tsc.oracles.tables import teacher_values

    s = random_scenario(*sizes, seed=seed, actions=tuple(actions))
    _same(teacher_values(s), teacher_values_loop(s))


@pytest.mark.parametrize("path", ["native", "torch"])
def test_a_2000_state_automaton_is_solved_in_seconds_and_says_how_far_it_is(path, caplog, monkeypatch):
    import time

    from tsc import native
    from tsc.oracles import tables as oracles

    if path == "native":
        require_native()
    if path == "torch":
        monkeypatch.setattr(native, "available", lambda: False)
    # a line after every sweep (torch) or call of them (native): a free machine solves it in under a second
    monkeypatch.setattr(oracles, "PROGRESS_EVERY", 0.0)
    import logging

    s = random_scenario(2000, 60)
    tsc_log = logging.getLogger("tsc")  # as a fresh process has it (a Hydra run in this process may have set it)
    monkeypatch.setattr(tsc_log, "propagate", True)
    monkeypatch.setattr(tsc_log, "disabled", False)
    start = time.perf_counter()
    with caplog.at_level("INFO", logger="tsc"):
        q = oracles.teacher_values(s)
    assert time.perf_counter() - start < 20
    assert q.shape == (2000, 60, 3) and (q.max(-1).values > 0).all()
    assert any("teacher's value iteration over 2000 x 60 joint states: sweep" in r.message for r in caplog.records)


# -- the native sweeps (tsc/csrc/fused.cpp): the torch path's numbers ---------------------------

native_only = needs_native


def _both_paths(s, gamma=0.9):
    """The value tables of the torch path and of the native sweeps, and their action values."""
    from tsc.oracles.tables import _JointMDP, _native_iteration, _Progress, _torch_iteration

    mdp = _JointMDP(s, gamma)
    torch_values = _torch_iteration(mdp, 1e-10, _Progress(mdp, 1e-10))
    native_values = _native_iteration(mdp, 1e-10, _Progress(mdp, 1e-10))
    return torch_values, native_values, mdp.q(torch_values), mdp.q(native_values)


def _native_is_torch(s, gamma=0.9):
    from tsc.oracles.tables import _best, _worst

    torch_values, native_values, torch_q, native_q = _both_paths(s, gamma)
    assert native_values.dtype == torch.float64 and native_values.shape == torch_values.shape
    assert (native_values - torch_values).abs().max() <= 1e-12
    assert torch.equal(native_values, torch_values)  # bit for bit: the same roundings (FMA where torch fuses)
    assert torch.equal(_best(native_q), _best(torch_q)) and torch.equal(_worst(native_q), _worst(torch_q))


@native_only
def test_native_values_are_the_torch_paths_on_the_use_cases(scenario):
    for gamma in (0.9, 0.5):
        _native_is_torch(scenario, gamma)


@native_only
@pytest.mark.parametrize("sizes, seed, actions", [((300, 150), 5, "abc"), ((40, 70), 6, "abcdefg"), ((7, 5), 0, "abc")])
def test_native_values_are_the_torch_paths_on_random_automata(sizes, seed, actions):
    _native_is_torch(random_scenario(*sizes, seed=seed, actions=tuple(actions)))


@native_only
def test_teacher_values_use_the_native_sweeps_where_built(monkeypatch):
    from tsc.oracles import tables as oracles

    def refused(*args):
        raise AssertionError("the torch path ran")

    monkeypatch.setattr(oracles, "_torch_iteration", refused)
    s = random_scenario(30, 40, seed=1)
    _same(oracles.teacher_values(s), teacher_values_loop(s))


def test_without_the_native_module_teacher_values_use_torch(monkeypatch):
    from tsc import native
    from tsc.oracles import tables as oracles

    def refused(*args):
        raise AssertionError("the native sweeps ran")

    monkeypatch.setattr(native, "available", lambda: False)
    monkeypatch.setattr(oracles, "_native_iteration", refused)
    for s in (load_scenario("strategy"), random_scenario(30, 40, seed=1)):
        _same(oracles.teacher_values(s), teacher_values_loop(s))


def _sweeps_against_backups(mdp, value, count, threads=1):
    """``count`` native sweeps (none stopping) against ``count`` of :meth:`_JointMDP.backup`."""
    from tsc.oracles.tables import _NativeSweeps

    native = value.clone()
    done, change = _NativeSweeps(mdp)(native, float("-inf"), count, threads=threads)
    reference = value
    for _ in range(count):
        new = mdp.backup(reference)
        last = float((new - reference).abs().max())
        reference = new
    assert done == count
    torch.testing.assert_close(native, reference, rtol=0, atol=0, equal_nan=True)
    assert change == last or (change != change and last != last)
    return native


@native_only
def test_native_sweeps_keep_torchs_infinities_and_nans():
    """Tables the value iteration of a use case never holds: -inf (a control state with
    no action), NaN; the sweeps are still torch's, entry by entry."""
    from tsc.oracles.tables import _JointMDP

    s = random_scenario(40, 30, seed=7, actions=tuple("abcd"))
    mdp = _JointMDP(s, 0.9)
    gen = torch.Generator().manual_seed(0)
    value = torch.rand(mdp.n_e, mdp.n_c, generator=gen, dtype=torch.float64) * 10
    _sweeps_against_backups(mdp, value, 3)  # finite
    value[torch.rand(value.shape, generator=gen) < 0.02] = float("-inf")
    value[torch.rand(value.shape, generator=gen) < 0.01] = float("nan")
    value[:, 3] = float("-inf")  # a column of -inf: x * 0 is NaN, so no term may be skipped
    _sweeps_against_backups(mdp, value, 3)
    # a control state with no action: its column becomes -inf in the first sweep (finite before)
    from tsc.scenarios import Automaton, SharedAutomata

    control = Automaton(s.control.states + ("dead",), s.control.initial, s.control.transitions)
    mdp = _JointMDP(SharedAutomata("dead end", s.actions, control, s.black_box), 0.9)
    _sweeps_against_backups(mdp, torch.rand(mdp.n_e, mdp.n_c, generator=gen, dtype=torch.float64), 4)


@native_only
def test_native_sweeps_do_not_depend_on_threads():
    from tsc.oracles.tables import _JointMDP

    s = random_scenario(1100, 1000, seed=8)  # over 2^20 entries: 4 threads get rows
    mdp = _JointMDP(s, 0.9)
    value = torch.rand(mdp.n_e, mdp.n_c, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    one = _sweeps_against_backups(mdp, value, 2, threads=1)
    assert torch.equal(_sweeps_against_backups(mdp, value, 2, threads=4), one)


@native_only
def test_native_sweeps_stop_when_asked():
    """In calls of a time budget (the progress lines): the same table as in one call."""
    from tsc.oracles.tables import _JointMDP, _NativeSweeps

    mdp = _JointMDP(random_scenario(30, 40, seed=1), 0.9)
    sweeps = _NativeSweeps(mdp)
    whole = torch.zeros(mdp.n_e, mdp.n_c, dtype=torch.float64)
    chunked = torch.zeros_like(whole)
    total, change = sweeps(whole, 1e-10, 100_000)
    assert change < 1e-10 and 100 < total < 1000
    done, calls = 0, 0
    while True:
        count, last = sweeps(chunked, 1e-10, 100_000, seconds=0.0)  # one sweep a call
        done, calls = done + count, calls + 1
        assert count == 1
        if last < 1e-10:
            break
    assert done == calls == total and last == change and torch.equal(chunked, whole)
    count, last = sweeps(torch.zeros_like(whole), 1e-10, 7)  # at most max_sweeps
    assert count == 7 and last > 1e-10
