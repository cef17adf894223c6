import torch
from torchrl.envs.utils import check_env_specs

from tests.conftest import load_scenario
from tsc.envs import SharedAutomataEnv


def _step(env, control, black_box, action):
    td = env.reset()
    n = env.batch_size[0]
    td["control_state"] = torch.full((n,), control)
    td["black_box", "state"] = torch.full((n,), black_box)
    td["action"] = torch.full((n,), action)
    return env.step(td)["next"]


def test_specs(scenario):
    check_env_specs(SharedAutomataEnv(scenario, batch_size=7))


def test_reset_is_the_initial_joint_state():
    s = load_scenario("strategy")
    td = SharedAutomataEnv(s, batch_size=3).reset()
    assert td["control_state"].tolist() == [0, 0, 0]
    assert td["black_box", "state"].tolist() == [0, 0, 0]
    assert td["action_mask"][0].tolist() == [True, False, False]  # g1 enables only a


def test_case1_success_moves_both():
    s = load_scenario("strategy")  # (g2, e4) -c-> (g4, e6)
    C, E, A = s.control.states, s.black_box.states, s.actions
    nxt = _step(SharedAutomataEnv(s, 4), C.index("g2"), E.index("e4"), A.index("c"))
    assert nxt["control_state"].tolist() == [C.index("g4")] * 4
    assert nxt["black_box", "state"].tolist() == [E.index("e6")] * 4
    assert not nxt["failure"].any() and (nxt["reward"] == 1).all()
    assert nxt["last_action"].tolist() == [A.index("c")] * 4


def test_case2_failure_black_box_moves_uniformly():
    s = load_scenario("cases")  # (g1, e1) -a->: e1 refuses a, black box takes b or c
    C, E, A = s.control.states, s.black_box.states, s.actions
    nxt = _step(SharedAutomataEnv(s, 4000), C.index("g1"), E.index("e1"), A.index("a"))
    assert nxt["failure"].all() and (nxt["reward"] == 0).all()
    assert (nxt["control_state"] == C.index("g1")).all()
    counts = torch.bincount(nxt["black_box", "state"], minlength=len(E))
    assert counts[E.index("e2")] + counts[E.index("e3")] == 4000
    assert 1800 < counts[E.index("e2")] < 2200
    assert (nxt["last_action"] == A.index("a")).all()


def test_case3_unexecutable_action_black_box_executes_it():
    s = load_scenario("strategy")  # (g2, e1): expert names b? g2 enables b, c; use g1 (only a) with b
    C, E, A = s.control.states, s.black_box.states, s.actions
    nxt = _step(SharedAutomataEnv(s, 100), C.index("g1"), E.index("e1"), A.index("b"))
    assert nxt["failure"].all()
    assert (nxt["control_state"] == C.index("g1")).all()
    assert (nxt["black_box", "state"] == E.index("e2")).all()  # the black box executed b
    assert (nxt["last_action"] == A.index("a")).all()  # recorded: a draw from en_C(g1) = {a}


def test_sink_refuses_forever():
    s = load_scenario("combination_lock")
    C, E, A = s.control.states, s.black_box.states, s.actions
    nxt = _step(SharedAutomataEnv(s, 5), C.index("g3"), E.index("s4"), A.index("c"))
    assert nxt["failure"].all() and (nxt["black_box", "state"] == E.index("s4")).all()


def test_seeding_is_per_copy():
    s = load_scenario("cases")
    a, b = SharedAutomataEnv(s, 10), SharedAutomataEnv(s, 10)
    a.set_seed(3)
    b.set_seed(3)
    ta, tb = a.reset(), b.reset()
    for _ in range(5):
        ta["action"] = torch.zeros(10, dtype=torch.long)
        tb["action"] = torch.zeros(10, dtype=torch.long)
        ta, tb = a.step(ta)["next"], b.step(tb)["next"]
        assert torch.equal(ta["black_box", "state"], tb["black_box", "state"])
