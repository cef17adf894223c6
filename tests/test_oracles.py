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
