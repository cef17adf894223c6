"""Panels of oracles, drifting oracles and trust learned online (tsc/oracles/panel.py
and its native twin in tsc/csrc/fused.cpp)."""

import pytest
import torch
from tensordict import TensorDict

from tests.conftest import load_scenario, needs_native, require_native
from tsc.domains.automata import AutomataTrainer
from tsc.learners.iosti import IostiConfig as LearnerConfig
from tsc.core import MAX_MEMBERS, TABLES, stream, trust_means
from tsc.oracles import PanelSpec
from tsc.oracles.panel import PanelOracle
from tsc.oracles.tables import answer_tables
from tsc.stats import wilson
from tsc.config import Schedule
from tsc.runs import RunSpec

SCHEDULE = Schedule(epochs=3, max_length=6, repeats=2, test_executions=5, test_steps=20)
PANEL_RUNS = [
    RunSpec(1, "always", "panel", at_test=True, members=["teacher", "expert"]),
    RunSpec(2, "util", "panel", beta=0.9, members=["teacher", "adversary"], chooser="uniform", horizon=3),
    RunSpec(3, "always", "adversary", at_test=True, decline=True),
    RunSpec(4, "rl", "drifting", at_test=True, first="teacher", then="adversary", after=20, memory=0.9),
    RunSpec(5, "entropy", "expert", beta=0.2),  # a single oracle beside panels
    RunSpec(6, "always", "panel", error_rate=0.2, members=["teacher", "drifting", "expert"], first="expert",
            then="adversary", after=5, explore=0.5),
]


def _run(scenario, runs, engine="fused", general=False):
    trainer = AutomataTrainer(scenario, runs, SCHEDULE, LearnerConfig(engine=engine), loop="general" if general else "auto")
    trainer.train()
    results = trainer.test()
    numbers = [(r.test_failure_pct, r.train_queries_per_epoch, r.train_failure_pct_per_epoch, r.train_trust_per_epoch)
               for r in results]
    return numbers, trainer.trust.clone(), trainer.asked.clone()


@needs_native
def test_panels_fused_equal_the_general_loop_with_autograd(scenario):
    a, trust_a, asked_a = _run(scenario, PANEL_RUNS, "autograd", general=True)
    b, trust_b, asked_b = _run(scenario, PANEL_RUNS)
    assert a == b
    assert torch.equal(trust_a, trust_b) and torch.equal(asked_a, asked_b)


def test_a_panel_run_inside_a_batch_equals_it_alone():
    s = load_scenario("strategy")
    batch, trust, asked = _run(s, PANEL_RUNS)
    for i in (0, 3, 5):
        alone, trust_alone, asked_alone = _run(s, [PANEL_RUNS[i]])
        assert alone[0] == batch[i]
        assert torch.equal(trust_alone[0], trust[i]) and torch.equal(asked_alone[0], asked[i])


def _panel(spec, copies=1, runs=1, name="strategy"):
    s = load_scenario(name)
    tables = answer_tables(s)
    module = PanelOracle([spec] * runs, tables, torch.zeros(runs), torch.zeros(runs, MAX_MEMBERS, 2),
                         torch.zeros(runs, MAX_MEMBERS, dtype=torch.long), torch.arange(runs) + 11)
    module.begin(copies, testing=False)
    module.rng.reseed(stream(torch.arange(runs) + 11, "train/0/panel", copies))  # per copy, as the loop does
    return s, tables, module


def _td(s, control, black_box, n=1, query=True):
    return TensorDict({"gate": {"query": torch.full((n,), query)},
                       "control_state": torch.full((n,), s.control.states.index(control)),
                       "black_box": {"state": torch.full((n,), s.black_box.states.index(black_box))},
                       "oracle": {"action": torch.zeros(n, dtype=torch.long)}}, [n])


def test_trust_credits_the_outcome_over_its_horizon():
    """A followed answer is judged by the successes and failures of the horizon's
    steps from it on, added to a Beta(1, 1) prior; an execution's end judges what
    an open window saw."""
    s, _, panel = _panel(PanelSpec(("teacher",), horizon=3))
    for failed in (True, False, False):  # the teacher's answer at g2: one failure, then successes
        panel(_td(s, "g2", "e4"))
        panel.observe(torch.tensor([failed]), torch.tensor([True]))
    # windows opened at steps 0, 1, 2; the first closed after 3 steps: 2 successes, 1 failure
    assert panel.trust[0, 0].tolist() == [2.0, 1.0]
    panel.end()  # the others saw 2 and 1 steps, all successes
    assert panel.trust[0, 0].tolist() == [5.0, 1.0]
    assert float(trust_means(panel.trust[0, :1])) == pytest.approx(6 / 8)


def test_the_uniform_chooser_asks_members_alike_and_trust_picks_the_trusted_at_test():
    s, _, panel = _panel(PanelSpec(("teacher", "expert", "adversary"), chooser="uniform"), copies=600)
    members = panel(_td(s, "g2", "e4", 600))["oracle", "member"]
    for m in range(3):
        lo, hi = wilson(int((members == m).sum()), 600)
        assert lo < 1 / 3 < hi
    s, _, panel = _panel(PanelSpec(("teacher", "expert")), copies=4)
    panel.trust[0, :2] = torch.tensor([[9.0, 1.0], [2.0, 8.0]])
    panel.begin(4, testing=True)
    assert panel(_td(s, "g2", "e4", 4))["oracle", "member"].tolist() == [0] * 4
    s, _, panel = _panel(PanelSpec(("teacher", "expert")))  # in training an untried member gets the bonus
    panel.trust[0, :2] = torch.tensor([[3.0, 1.0], [0.0, 0.0]])
    assert panel(_td(s, "g2", "e4"))["oracle", "member"].tolist() == [1]


@pytest.mark.parametrize("name,state", [("cases", ("g2", "e4")), ("strategy", ("g2", "e4")),
                                        ("combination_lock", ("g0", "s0"))])
def test_a_drifting_member_turns_after_its_queries_and_a_distrusted_one_is_declined(name, state):
    s, tables, panel = _panel(PanelSpec(("drifting",), drift=("teacher", "adversary", 3), decline=True), name=name)
    teacher, adversary = (tables[TABLES.index(k)] for k in ("teacher", "adversary"))
    c, e = s.control.states.index(state[0]), s.black_box.states.index(state[1])
    assert not (teacher[c, e] & adversary[c, e]).any()  # a state where they disagree
    answers = [int(panel(_td(s, *state))["oracle", "action"]) for _ in range(6)]
    assert all(teacher[c, e, a] for a in answers[:3]) and all(adversary[c, e, a] for a in answers[3:])
    panel.trust[0, 0] = torch.tensor([1.0, 9.0])  # trusted below one half: the control acts on its own
    td = panel(_td(s, *state))
    assert not td["oracle", "followed"].item() and td["oracle", "member"].item() == 0


def test_a_noisy_member_errs_at_its_rate(scenario):
    tables = answer_tables(scenario)
    n = 3000
    module = PanelOracle([PanelSpec(("teacher",))], tables, torch.full((1,), 0.25), torch.zeros(1, MAX_MEMBERS, 2),
                         torch.zeros(1, MAX_MEMBERS, dtype=torch.long), torch.tensor([5]))
    module.begin(n, testing=True)
    module.rng.reseed(stream(torch.tensor([5]), "test/panel", n))
    td = TensorDict({"gate": {"query": torch.ones(n, dtype=torch.bool)}, "control_state": torch.zeros(n, dtype=torch.long),
                     "black_box": {"state": torch.zeros(n, dtype=torch.long)},
                     "oracle": {"action": torch.zeros(n, dtype=torch.long)}}, [n])
    answer = module(td)["oracle", "action"]
    right = tables[TABLES.index("teacher"), 0, 0][answer]
    if (~tables[TABLES.index("teacher"), 0, 0]).any():  # an error needs a wrong action to name
        lo, hi = wilson(int((~right).sum()), n)
        assert lo < 0.25 < hi


def test_bad_panel_configs_are_refused(tmp_path):
    from hydra import compose, initialize_config_dir

    from tests.conftest import ROOT, TINY_OVERRIDES
    from tsc.configstore import register_configs
    from tsc.experiment import ConfigError, run_experiment

    register_configs()
    for override, message in (("oracle.members=[teacher,psychic]", "'psychic' is not one of"),
                              ("oracle.horizon=0", r"oracle.horizon=0 is outside \[1, 32\]"),
                              ("oracle.chooser=vote", "oracle.chooser='vote'"),
                              ("oracle.members=[teacher,expert,adversary,drifting,teacher]", "1 to 4 members")):
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name="config", overrides=["oracle=panel", override, *TINY_OVERRIDES])
        with pytest.raises(ConfigError, match=message):
            run_experiment(cfg, tmp_path)


@pytest.mark.parametrize("engine", ["forward", "fused"])  # the general loop and the native one
def test_a_drifting_panel_learns_the_same_alone_and_beside_longer_episodes(engine):
    """Lunar Lander episodes end at different steps, and a batch steps on while any copy
    runs: a copy whose episode ended must count no query and no trust, or a drifting
    oracle's switch would depend on what else shares its batch."""
    from tsc.domains.lunar import LunarScenario, LunarTrainer

    if engine == "fused":
        require_native()
    scenario = LunarScenario(episode_steps=200, test_episodes=1)
    drifting = RunSpec(3, "always", "panel", members=["teacher", "drifting"], after=40, memory=0.9)
    beside = [RunSpec(1, "none"), RunSpec(2, "util", beta=0.9)]

    def learned(runs):
        trainer = LunarTrainer(scenario, runs, Schedule(epochs=3), LearnerConfig(engine=engine))
        trainer.train()
        result = trainer.test()[runs.index(drifting)]
        steps = [trainer.train_results[k].train_steps_per_epoch for k in range(len(runs))]
        return (result.train_queries_per_epoch, result.train_trust_per_epoch, result.test_failure_pct,
                trainer.asked[runs.index(drifting)].tolist()), steps

    alone, steps_alone = learned([drifting])
    together, steps = learned([drifting, *beside])
    assert any(s != steps[0] for s in steps[1:]), "the episodes should end at different steps"
    assert together == alone
