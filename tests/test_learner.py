import pytest
import torch

from tsc.core import ConfigError
from tsc.learners import LearnerLayout, loss_weights
from tsc.learners.iosti import LEARNER, ForwardAccumulationLearner, IostiConfig as LearnerConfig, RNNLearner


def layout(num_states: int, num_actions: int, seeds: list[int]) -> LearnerLayout:
    return LearnerLayout(seeds=seeds, num_actions=num_actions, num_states=[num_states] * len(seeds))


def make_learner(num_states, num_actions, seeds, cfg=None):
    return LEARNER.make(cfg or LearnerConfig(), layout(num_states, num_actions, seeds))


def test_encoding_hand_worked():
    learner = RNNLearner(layout(2, 3, [0]))
    # last action b (1) into control state g2 (1), succeeded: entry b*|S_C| + g2 = 3 is +1
    x = learner.encode(torch.tensor([1]), torch.tensor([1]), torch.tensor([False]), torch.tensor([False]))
    assert x.flatten().tolist() == [0, 0, 0, 1, 0, 0]
    x = learner.encode(torch.tensor([0]), torch.tensor([2]), torch.tensor([True]), torch.tensor([False]))
    assert x.flatten().tolist() == [0, 0, 0, 0, -1, 0]
    x = learner.encode(torch.tensor([0]), torch.tensor([2]), torch.tensor([True]), torch.tensor([True]))
    assert x.flatten().tolist() == [0] * 6  # first step of an execution


def test_loss_weights_hand_worked():
    mask = torch.tensor([[True, True, False], [True, True, True], [True, True, True]])
    chosen = torch.tensor([0, 2, 1])
    w = loss_weights(chosen, mask, torch.tensor([0.0, 1.0, 1.0]), window=1)
    assert w.tolist() == [[1, 0, 0], [1, 1, 0], [1, 0, 1]]
    w = loss_weights(torch.tensor([0]), mask[1:2], torch.tensor([1.0]), window=3)
    assert torch.allclose(w, torch.tensor([[2 / 3, 1 / 3, 1 / 3]]))


def test_loss_takes_log_softmax_of_the_softmax_output():
    """One step from the zero state: the head bias moves by -lr * dL/db_out with
    L = NLL(log_softmax(softmax(y)))[chosen], computed here with autograd."""
    learner = make_learner(2, 3, [5], LearnerConfig())
    learner.begin(1)
    mask = torch.tensor([[True, True, True]])
    probs, output, _ = learner(torch.tensor([0]), torch.tensor([0]), torch.tensor([False]), mask, torch.tensor([True]))
    y = torch.log(output).detach().requires_grad_(True)  # logits up to a constant
    loss = -torch.log_softmax(torch.softmax(y, -1), -1)[0, 1]
    (g,) = torch.autograd.grad(loss, y)
    before = learner.params["b_out"].clone()
    learner.learn(torch.tensor([1]), mask, torch.tensor([False]), torch.tensor([True]))
    assert torch.allclose(learner.params["b_out"] - before, -0.1 * g, atol=1e-6)


def _head_step(action_weights, chosen: int, failed: bool):
    """The head bias's change after one step from the zero state, with the logits loss
    and no clipping: -lr * dL/db_out."""
    names = ["a", "b", "c"]
    cfg = LearnerConfig(engine="autograd", loss_input="logits", clip_norm=1e9, action_weights=action_weights)
    learner = LEARNER.make(cfg, LearnerLayout(seeds=[5], num_actions=3, num_states=[2], action_names=names))
    learner.begin(1)
    mask = torch.tensor([[True, True, True]])
    _, output, _ = learner(torch.tensor([0]), torch.tensor([0]), torch.tensor([False]), mask, torch.tensor([True]))
    before = learner.params["b_out"].clone()
    learner.learn(torch.tensor([chosen]), mask, torch.tensor([failed]), torch.tensor([True]))
    return learner.params["b_out"] - before, output.detach()


def test_action_weights_scale_the_right_answers_gradient_on_a_hand_built_step():
    """With the logits loss, dL/dlogits = -w + sum(w) softmax(logits), w the paper's
    weights times each action's weight as the right answer: a success trains the
    chosen action with its weight, a failure the others with theirs."""
    lr = 0.1
    step, p = _head_step({"b": 4.0}, chosen=1, failed=False)  # success of b: w = (0, 4, 0)
    w = torch.tensor([[0.0, 4.0, 0.0]])
    assert torch.allclose(step, -lr * (-w + w.sum() * p), atol=1e-6)
    plain, _ = _head_step(None, chosen=1, failed=False)
    assert torch.allclose(step, 4 * plain, atol=1e-6)
    step, p = _head_step({"b": 4.0, "c": 0.5}, chosen=0, failed=True)  # a failed: the others b (x4) and c (x0.5)
    w = torch.tensor([[0.0, 4.0, 0.5]])
    assert torch.allclose(step, -lr * (-w + w.sum() * p), atol=1e-6)


def test_action_weights_name_the_domains_actions():
    names = LearnerLayout(seeds=[1], num_actions=2, num_states=[2], action_names=["restrict", "allow"])
    with pytest.raises(ConfigError, match=r"action 'restrcit'.*\['restrict', 'allow'\]"):
        LEARNER.make(LearnerConfig(action_weights={"restrcit": 2.0}), names)
    for bad in (0.0, -1.0, float("nan"), "x"):
        with pytest.raises(ConfigError, match="must be a finite number > 0"):
            LEARNER.make(LearnerConfig(action_weights={"restrict": bad}), names)
    with pytest.raises(ConfigError, match="a map of action names"):
        LEARNER.make(LearnerConfig(action_weights=[1.0, 2.0]), names)


@pytest.mark.parametrize("lookahead,loss_input", [(0, "probs"), (2, "logits")])
def test_forward_engine_equals_autograd_with_action_weights(lookahead, loss_input):
    cfg = dict(lookahead=lookahead, loss_input=loss_input, action_weights={"1": 5.0, "2": 0.5})
    a = _drive(RNNLearner(layout(4, 3, [1, 2, 3]), LearnerConfig(engine="autograd", **cfg)), steps=9, executions=5)
    b = _drive(ForwardAccumulationLearner(layout(4, 3, [1, 2, 3]), LearnerConfig(**cfg)), steps=9, executions=5)
    plain = _drive(RNNLearner(layout(4, 3, [1, 2, 3]), LearnerConfig(engine="autograd", lookahead=lookahead,
                                                                      loss_input=loss_input)), steps=9, executions=5)
    for k in a.params:
        assert torch.allclose(a.params[k], b.params[k], atol=2e-6), k
    assert not torch.allclose(a.params["b_out"], plain.params["b_out"])  # the weights change what is learned


def _drive(learner, steps, executions, seed=0):
    gen = torch.Generator().manual_seed(seed)
    runs = learner.num_runs
    for _ in range(executions):
        learner.begin(1)
        state = torch.zeros(runs, dtype=torch.long)
        last = torch.zeros(runs, dtype=torch.long)
        fail = torch.zeros(runs, dtype=torch.bool)
        init = torch.ones(runs, dtype=torch.bool)
        for _ in range(steps):
            mask = torch.rand(runs, 3, generator=gen) < 0.7
            mask[:, 0] = True
            probs, _, _ = learner(state, last, fail, mask, init)
            chosen = torch.randint(0, 3, (runs,), generator=gen)
            f = torch.rand(runs, generator=gen) < 0.5
            learner.learn(chosen, mask, f, torch.tensor([True] * (runs - 1) + [False]))
            state = torch.randint(0, 4, (runs,), generator=gen)
            last, fail, init = chosen, f, torch.zeros(runs, dtype=torch.bool)
    return learner


@pytest.mark.parametrize("grad_mode,lookahead,loss_input", [
    ("history", 0, "probs"), ("truncated", 0, "probs"), ("history", 2, "logits"), ("history", 1, "probs")])
def test_forward_engine_equals_autograd(grad_mode, lookahead, loss_input):
    cfg = dict(grad_mode=grad_mode, lookahead=lookahead, loss_input=loss_input)
    a = _drive(RNNLearner(layout(4, 3, [1, 2, 3]), LearnerConfig(engine="autograd", **cfg)), steps=9, executions=5)
    b = _drive(ForwardAccumulationLearner(layout(4, 3, [1, 2, 3]), LearnerConfig(**cfg)), steps=9, executions=5)
    for k in a.params:
        assert torch.allclose(a.params[k], b.params[k], atol=2e-6), k
    assert torch.equal(a.params["w_out"][2], RNNLearner(layout(4, 3, [1, 2, 3])).params["w_out"][2])  # inactive run


def test_history_semantics_equal_literal_leaf_copies():
    """The reference engine: a fresh leaf copy of the parameters at every step, the
    graph kept, each step's loss back-propagated through the execution so far and
    the copies' gradients summed, then clip and SGD."""
    torch.manual_seed(0)
    learner = ForwardAccumulationLearner(layout(3, 3, [7]), LearnerConfig())
    params = {k: v.clone() for k, v in learner.params.items()}
    ref = RNNLearner(layout(3, 3, [7]), LearnerConfig(engine="autograd"))
    learner.begin(1)
    h = torch.zeros(1, 1, 5)
    c = torch.zeros(1, 1, 5)
    copies = []
    mask = torch.tensor([[True, True, False]])
    states, actions, fails = [0, 1, 2, 1, 0, 2], [0, 1, 0, 1, 1, 0], [False, True, True, False, True, False]
    last, fail, init = torch.tensor([0]), torch.tensor([False]), torch.tensor([True])
    for t in range(6):
        theta = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
        copies.append(theta)
        x = ref.encode(torch.tensor([states[t]]), last, fail, init)
        logits, h, c = ref.cell(theta, x, h, c)
        out = torch.softmax(logits, -1).reshape(1, 3)
        learner(torch.tensor([states[t]]), last, fail, mask, init)
        chosen, f = torch.tensor([actions[t]]), torch.tensor([fails[t]])
        w = loss_weights(chosen, mask, f.float(), 1)
        loss = (w * -torch.log_softmax(out, -1)).sum()
        names = list(params)
        grads = torch.autograd.grad(loss, [cp[k] for cp in copies for k in names], retain_graph=True,
                                    allow_unused=True, materialize_grads=True)
        total = {k: sum(grads[i * len(names) + j] for i in range(len(copies))) for j, k in enumerate(names)}
        norm = torch.sqrt(sum(g.pow(2).sum() for g in total.values()))
        scale = min(1.0, 5.0 / float(norm))
        params = {k: (params[k] - 0.1 * scale * total[k]).detach() for k in names}
        learner.learn(chosen, mask, f, torch.tensor([True]))
        last, fail, init = chosen, f, torch.tensor([False])
    for k in params:
        assert torch.allclose(params[k], learner.params[k], atol=1e-6), k


def test_single_enabled_action_is_taken():
    learner = make_learner(2, 3, [0, 1])
    learner.begin(1)
    mask = torch.tensor([[False, True, False]] * 2)
    probs, _, action = learner(torch.tensor([0, 0]), torch.tensor([0, 0]), torch.tensor([False] * 2), mask,
                               torch.tensor([True] * 2))
    assert action.tolist() == [1, 1] and torch.allclose(probs[:, 1], torch.ones(2))


def test_bad_learner_config_rejected():
    with pytest.raises(ValueError, match="grad_mode"):
        LEARNER.check(LearnerConfig(grad_mode="bptt"))
    with pytest.raises(ValueError, match="recompute"):
        LEARNER.check(LearnerConfig(grad_mode="recompute"))
    LEARNER.check(LearnerConfig(grad_mode="recompute", engine="autograd"))


def test_sparse_input_gradient_norm_counts_repeated_rows_once():
    from tsc.learners.iosti import _row_sum_norm2

    rows = torch.tensor([[3, 1, 3, 0, 1], [2, 2, 2, 2, 2]])
    values = torch.randn(2, 5, 4)
    dense = torch.zeros(2, 5, 4).index_put_((torch.arange(2).unsqueeze(1).expand(2, 5), rows), values, accumulate=True)
    assert torch.allclose(_row_sum_norm2(rows, values), dense.pow(2).sum((1, 2)), atol=1e-5)


def test_failure_sign_option():
    learner = RNNLearner(layout(2, 3, [0]), LearnerConfig(failure_sign=False))
    x = learner.encode(torch.tensor([0]), torch.tensor([2]), torch.tensor([True]), torch.tensor([False]))
    assert x.flatten().tolist() == [0, 0, 0, 0, 1, 0]


def test_recompute_mode_is_exact_backprop_with_current_parameters():
    """One-step executions have no history: recompute equals history there, and
    differs once the prefix is recomputed with parameters that moved since."""
    def run(mode, steps):
        return _drive(RNNLearner(layout(4, 3, [1, 2]), LearnerConfig(engine="autograd", grad_mode=mode)), steps=steps,
                      executions=3)

    for k in ("w_input", "w_hidden", "w_out"):
        assert torch.allclose(run("recompute", 1).params[k], run("history", 1).params[k], atol=1e-6)
    assert not torch.allclose(run("recompute", 6).params["w_hidden"], run("history", 6).params["w_hidden"], atol=1e-6)


def test_repeated_input_rows_match_autograd():
    """An execution that revisits the same (last action, state) inputs, as Lunar
    Lander episodes do: the sparse input-row update gives autograd's numbers."""
    def drive(learner):
        for _ in range(3):
            learner.begin(1)
            init = torch.tensor([True, True])
            for t in range(12):
                state = torch.tensor([t % 2, (t // 3) % 2])
                mask = torch.tensor([[True, True, False], [True, True, True]])
                probs, _, action = learner(state, torch.tensor([t % 3 % 2, 1]), torch.tensor([t % 4 == 1, t % 5 == 0]),
                                           mask, init)
                learner.learn(action, mask, torch.tensor([t % 3 == 0, t % 2 == 0]), torch.tensor([True, True]))
                init = torch.tensor([False, False])
        return learner

    a = drive(RNNLearner(layout(2, 3, [11, 12]), LearnerConfig(engine="autograd")))
    b = drive(ForwardAccumulationLearner(layout(2, 3, [11, 12]), LearnerConfig()))
    for k in a.params:
        assert torch.allclose(a.params[k], b.params[k], atol=2e-6), k
