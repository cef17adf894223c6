import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from tests.conftest import load_scenario
from tsc.envs import SharedAutomataEnv
from tsc.envs.oracle import OracleTransform
from tsc.oracles import expert_answers, teacher_answers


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
    from tsc.oracles import adversary_answers, teacher_values

    q = teacher_values(scenario)
    a = adversary_answers(scenario)
    enabled = (scenario.control_next >= 0)[:, None, :].expand_as(a)
    assert (a <= enabled).all() and a.any(-1).all()
    low = q.masked_fill(~enabled, float("inf")).min(-1).values
    assert torch.allclose(q.masked_fill(~a, float("inf")).min(-1).values, low)  # an answer is a lowest one
    assert (q.masked_fill(~a, float("-inf")).max(-1).values <= low + 1e-7).all()  # and only those


def test_adversary_hand_checked():
    from tsc.oracles import adversary_answers

    lock = load_scenario("combination_lock")
    assert answers("combination_lock", adversary_answers(lock), "g0", "s0") == {"b"}  # into the sink
    assert answers("combination_lock", adversary_answers(lock), "g1", "s1") == {"a"}
    strategy = load_scenario("strategy")
    assert answers("strategy", adversary_answers(strategy), "g2", "e4") == {"c"}  # into the trap
    cases = load_scenario("cases")
    assert answers("cases", adversary_answers(cases), "g2", "e4") == {"c"}


def random_scenario(n_control, n_black_box, seed=0, actions=("a", "b", "c")):
    """Random shared automata: each state enables a random non-empty set of actions, each to a random state."""
    from tsc.scenarios import Automaton, SharedAutomata

    gen = torch.Generator().manual_seed(seed)

    def automaton(n, prefix):
        states = tuple(f"{prefix}{i}" for i in range(n))
        enabled = torch.rand(n, len(actions), generator=gen) < 0.6
        enabled[torch.arange(n), torch.randint(len(actions), (n,), generator=gen)] = True
        targets = torch.randint(n, (n, len(actions)), generator=gen).tolist()
        moves = {s: {a: states[t] for a, t, ok in zip(actions, targets[i], enabled[i].tolist()) if ok}
                 for i, s in enumerate(states)}
        return Automaton(states, states[0], moves)

    return SharedAutomata("random", tuple(actions), automaton(n_control, "g"), automaton(n_black_box, "e"))


def teacher_values_loop(scenario, gamma=0.9, tol=1e-10):
    """tsc.oracles.teacher_values as it was before it gathered per action: the reference."""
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
    from tsc.oracles import teacher_values

    for gamma in (0.9, 0.5):
        _same(teacher_values(scenario, gamma), teacher_values_loop(scenario, gamma))


@pytest.mark.parametrize("sizes, seed, actions", [((7, 5), 0, "abc"), ((30, 40), 1, "abc"), ((25, 9), 2, "ab"),
                                                  ((12, 20), 3, "abcde"), ((1, 1), 4, "a")])
def test_teacher_values_are_the_loops_on_random_automata(sizes, seed, actions):
    from tsc.oracles import teacher_values

    s = random_scenario(*sizes, seed=seed, actions=tuple(actions))
    _same(teacher_values(s), teacher_values_loop(s))


def test_a_2000_state_automaton_is_solved_in_seconds_and_says_how_far_it_is(caplog, monkeypatch):
    import time

    from tsc import oracles

    monkeypatch.setattr(oracles, "PROGRESS_EVERY", 0.5)
    s = random_scenario(2000, 60)
    start = time.perf_counter()
    with caplog.at_level("INFO", logger="tsc"):
        q = oracles.teacher_values(s)
    assert time.perf_counter() - start < 20
    assert q.shape == (2000, 60, 3) and (q.max(-1).values > 0).all()
    assert any("teacher's value iteration over 2000 x 60 joint states: sweep" in r.message for r in caplog.records)
