import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import OneHot
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss

from tests.conftest import load_scenario
from tsc.gates import QueryGate, builtin_gates
from tsc.gates.always import AlwaysQuery
from tsc.gates.entropy import EntropyQuery
from tsc.gates.margin import MarginQuery
from tsc.gates.q_learning import RLGate, Rewards
from tsc.gates.rl import RLConfig
from tsc.gates.util import UtilQuery
from tsc.rng import CounterRNG
from tsc.domains.automata import AutomataTrainer
from tsc.config import Schedule
from tsc.runs import RunSpec


def _td(probs, output, mask, action):
    return TensorDict({
        "learner": {"probs": torch.tensor(probs), "output": torch.tensor(output), "action": torch.tensor(action)},
        "action_mask": torch.tensor(mask),
    }, batch_size=[len(probs)])


def test_entropy_rule_hand_worked():
    td = _td([[0.5, 0.5, 0.0], [0.99, 0.01, 0.0], [0.5, 0.5, 0.0]],
             [[0.4, 0.4, 0.2], [0.9, 0.0091, 0.0909], [0.05, 0.05, 0.9]],
             [[True, True, False]] * 3, [0, 0, 0])
    EntropyQuery(torch.tensor([0.25]))(td)
    # IG = H(s) - sum over unexecutable answers of p(s,o) * log2 |en_C(s)|
    h1 = 1.0
    h2 = -(0.99 * torch.log2(torch.tensor(0.99)) + 0.01 * torch.log2(torch.tensor(0.01)))
    expected = torch.tensor([h1 - 0.2, float(h2) - 0.0909, h1 - 0.9])
    assert torch.allclose(td["gate", "info_gain"], expected, atol=1e-4)
    assert td["gate", "wants"].tolist() == [True, False, False]


def test_entropy_never_queries_with_one_enabled_action():
    td = _td([[1.0, 0.0, 0.0]], [[0.3, 0.3, 0.4]], [[True, False, False]], [0])
    EntropyQuery(torch.tensor([0.0]))(td)
    assert td["gate", "info_gain"].item() == 0.0 and not td["gate", "wants"].item()


def test_util_rule_hand_worked():
    td = _td([[0.96, 0.04, 0.0], [0.96, 0.04, 0.0], [0.95, 0.05, 0.0]], [[0.9, 0.05, 0.05]] * 3,
             [[True, True, False]] * 3, [0, 1, 0])
    UtilQuery(torch.tensor([0.95]))(td)
    assert torch.allclose(td["gate", "confidence"], torch.tensor([0.96, 0.04, 0.95]))
    assert td["gate", "wants"].tolist() == [False, True, True]  # keep iff p > beta


def test_weighted_util_asks_at_the_doubt_a_costly_miss_is_worth():
    """heuristic.weighted: ask when sum over b != a of p(b) * w(b) >= 1 - beta. With
    restrict (action 0) weighing 10, an "allow" at p = 0.98 is a 0.2 expected cost:
    the weighted gate asks at beta 0.9 where plain util (0.98 > 0.9) does not."""
    probs = [[0.02, 0.98], [0.005, 0.995], [0.98, 0.02], [0.3, 0.7]]
    td = _td(probs, probs, [[True, True]] * 4, [1, 1, 0, 1])
    beta = torch.full((4,), 0.9)
    UtilQuery(beta, torch.ones(4, dtype=torch.bool), torch.tensor([10.0, 1.0]))(td)
    # 10 * 0.02 = 0.2 >= 0.1; 10 * 0.005 = 0.05 < 0.1; 1 * 0.02 < 0.1; 10 * 0.3 >= 0.1
    assert td["gate", "wants"].tolist() == [True, False, False, True]
    UtilQuery(beta)(td)
    assert td["gate", "wants"].tolist() == [False, False, False, True]
    mixed = UtilQuery(beta, torch.tensor([True, False, True, False]), torch.tensor([10.0, 1.0]))
    assert mixed(td)["gate", "wants"].tolist() == [True, False, False, True]


def test_weighted_util_with_equal_weights_is_util():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(200, 3, generator=g) + 0.05
    p = p / p.sum(-1, keepdim=True)
    action = torch.multinomial(p, 1, generator=g).squeeze(-1)
    td = _td(p.tolist(), p.tolist(), [[True] * 3] * 200, action.tolist())
    beta = torch.full((200,), 0.5)
    plain = UtilQuery(beta)(td)["gate", "wants"].clone()
    weighted = UtilQuery(beta, torch.ones(200, dtype=torch.bool), torch.ones(3))(td)["gate", "wants"]
    doubt = 1 - p.gather(-1, action[:, None]).squeeze(-1)
    away = (doubt - 0.5).abs() > 1e-4  # away from the threshold, where the two sums may round apart
    assert plain.any() and (~plain).any()
    assert torch.equal(plain[away], weighted[away])


def test_at_test_and_budget():
    td = _td([[0.5, 0.5, 0.0]] * 4, [[0.4, 0.4, 0.2]] * 4, [[True, True, False]] * 4, [0] * 4)
    gate = QueryGate({"always": AlwaysQuery()}, kind=torch.tensor([0, 0, 0, 0]),
                     at_test=torch.tensor([False, True, True, False]), budget=torch.tensor([-1, -1, 2, 0]))
    gate.begin(1, testing=True)
    assert gate(td.clone())["gate", "query"].tolist() == [False, True, True, False]
    gate.begin(1, testing=False)
    seen = torch.stack([gate(td.clone())["gate", "query"] for _ in range(5)]).sum(0)
    assert seen.tolist() == [5, 5, 2, 0]  # budget 2 never exceeded; budget 0 never asks
    gate.begin(1, testing=False)  # a new execution restores the budget
    assert gate(td.clone())["gate", "query"].tolist() == [True, True, True, False]


def test_rl_update_is_tabular_q_learning_and_one_dqn_loss_step():
    gate = RLGate(num_states=3, runs=1, rewards=Rewards.of([RLConfig()]), rng=CounterRNG(torch.tensor([1])),
                  epsilon=torch.tensor([0.05]))
    q0 = torch.tensor([[1.0, 2.0, -1.0], [0.5, 3.0, 4.0]])  # weight[action, state]
    gate.q_net.weight.data.copy_(q0)
    gate.begin(1, testing=False)
    td = TensorDict({"control_state": torch.tensor([1]), "gate": {"rl_choice": torch.tensor([1]),
                     "query": torch.tensor([True])},
                     "next": {"failure": torch.tensor([False]), "control_state": torch.tensor([2])}}, [1])
    gate.learn(td, torch.tensor([True]))
    # tabular rule: Q(1, query) += alpha (r + gamma max_a Q(2, a) - Q(1, query)), r = +50
    expected = q0.clone()
    expected[1, 1] += 0.5 * (50 + 0.9 * 4.0 - 3.0)
    assert torch.allclose(gate.q_net.weight.data, expected)

    # the same as one SGD step (lr alpha/2 on the squared TD error) of TorchRL's DQNLoss
    net = nn.Linear(3, 2, bias=False)
    net.weight.data.copy_(q0)
    loss = DQNLoss(QValueActor(net, in_keys=["observation"], spec=OneHot(2)), loss_function="l2",
                   delay_value=False, action_space="one-hot")
    loss.make_value_estimator(gamma=0.9)
    batch = TensorDict({
        "observation": torch.eye(3)[[1]], "action": torch.eye(2)[[1]].long(),
        "next": {"observation": torch.eye(3)[[2]], "reward": torch.tensor([[50.0]]),
                 "done": torch.tensor([[False]]), "terminated": torch.tensor([[False]])},
    }, [1])
    loss(batch)["loss"].backward()
    with torch.no_grad():
        net.weight -= 0.25 * net.weight.grad
    assert torch.allclose(net.weight.data, expected, atol=1e-5)


def test_rl_reward_streak_and_query_cost():
    gate = RLGate(2, 1, Rewards.of([RLConfig(query_cost=1.0)]), CounterRNG(torch.tensor([0])), torch.tensor([0.05]))
    gate.begin(1, testing=False)
    fails = [False] * 6 + [True, False]
    rewards = [float(gate.reward(torch.tensor([f]), torch.tensor([q]))) for f, q in zip(fails, [False] * 7 + [True])]
    assert rewards == pytest.approx([50, 50, 50, 50, 100, 100, -0.3, 49])


def test_rl_test_is_greedy_and_frozen():
    s = load_scenario("strategy")
    trainer = AutomataTrainer(s, [RunSpec(seed=3, heuristic="rl", at_test=True)], Schedule(epochs=1, max_length=4,
                              repeats=1, test_executions=4, test_steps=15), loop="general")
    trainer.train()
    table = trainer.gate_state["rl"]["q_table"]
    q = table.clone()
    assert q.abs().sum() > 0  # training updated the Q-table
    trainer.test()
    assert torch.equal(q, table)
    assert trainer.loop().gate.module("rl").q_net.weight.data_ptr() == table.data_ptr()  # one table


def test_margin_rule_hand_worked():
    """Ask iff the two likeliest enabled actions' probabilities differ by less than delta."""
    td = _td([[0.5, 0.4, 0.1], [0.9, 0.1, 0.0], [0.45, 0.45, 0.1], [1.0, 0.0, 0.0]], [[0.4, 0.4, 0.2]] * 4,
             [[True, True, True]] * 3 + [[True, False, False]], [0, 0, 1, 0])
    MarginQuery(torch.full((4,), 0.2))(td)
    assert torch.allclose(td["gate", "margin"], torch.tensor([0.1, 0.8, 0.0, 1.0]))
    assert td["gate", "wants"].tolist() == [True, False, True, False]  # one enabled action: never


@pytest.mark.parametrize("heuristic", [g.name for g in builtin_gates() if g.adaptive])
def test_heuristics_write_their_reasons(heuristic):
    """Every gate whose queries depend on the learner writes what it decided on
    (its module's out_keys beyond its wish), at every step."""
    s = load_scenario("combination_lock")
    trainer = AutomataTrainer(s, [RunSpec(0, heuristic)], Schedule(epochs=1, max_length=2,
                              repeats=1, test_executions=2, test_steps=5), loop="general")
    seen = []
    env = trainer.make_env(1)
    loop = trainer.loop()
    loop.reseed(env, "train", 1)
    trainer.learner.begin(1)
    loop.gate.begin(1, testing=False)
    loop.execute(env, 3, train=True, on_step=seen.append)
    reasons = [k for k in loop.gate.module(heuristic).out_keys if k != ("gate", "wants")]
    assert reasons and all(all(k in td.keys(True) for k in (*reasons, ("gate", "query"))) for td in seen)


def test_dqn_variant_learns_and_writes_q_values():
    from tsc.gates.q_learning import DQNGate

    s = load_scenario("strategy")
    trainer = AutomataTrainer(s, [RunSpec(1, "rl", at_test=True, variant="dqn"), RunSpec(2, "rl", variant="dqn")],
                              Schedule(epochs=1, max_length=8, repeats=2, test_executions=2, test_steps=10))
    gate = trainer.gate_state["rl"]["dqn"]
    assert isinstance(gate, DQNGate)
    before = gate.q_net.w2.detach().clone()
    trainer.train()
    assert not torch.equal(before, gate.q_net.w2.detach())  # the DQN loss updated the Q-network
    assert len(gate.buffer) > 0
    (first, second) = trainer.test()
    assert second.test_queries_per_execution == 0.0  # RL Train: no queries at test
