import torch

from tests.conftest import every_gate, load_scenario
from tsc.domains.automata import AutomataTrainer
from tsc.config import Schedule
from tsc.runs import RunSpec

SCHEDULE = Schedule(epochs=2, max_length=5, repeats=2, test_executions=6, test_steps=30)
MIXED = every_gate(seed=4, query_cost=1.0)


def _numbers(scenario, runs):
    trainer = AutomataTrainer(scenario, runs, SCHEDULE)
    trainer.train()
    results = trainer.test()
    return [(r.test_failure_pct, r.train_queries_per_epoch, r.train_failure_pct_per_epoch, r.test_queries_per_execution)
            for r in results], trainer.learner.params


def test_same_seed_same_numbers(scenario):
    a, pa = _numbers(scenario, MIXED)
    b, pb = _numbers(scenario, MIXED)
    assert a == b
    assert all(torch.equal(pa[k], pb[k]) for k in pa)


def test_different_seeds_differ():
    s = load_scenario("cases")
    a, _ = _numbers(s, [RunSpec(seed=1)])
    b, _ = _numbers(s, [RunSpec(seed=2)])
    assert a != b


def test_run_in_a_batch_equals_run_alone(scenario):
    batch, pbatch = _numbers(scenario, MIXED)
    for i, run in enumerate(MIXED):
        alone, palone = _numbers(scenario, [run])
        assert alone[0] == batch[i], run
        for k in palone:
            assert torch.allclose(palone[k][0], pbatch[k][i], atol=1e-6), (run, k)


def test_runs_of_different_scenarios_in_one_batch_equal_runs_alone():
    """The disjoint union of the three use cases: each run computes what it does alone."""
    names = ("cases", "strategy", "combination_lock")
    scenarios = {n: load_scenario(n) for n in names}
    runs = every_gate(seed=3)
    per_run = [scenarios[names[i % 3]] for i in range(len(runs))]
    trainer = AutomataTrainer(per_run, runs, SCHEDULE)
    trainer.train()
    batch = [(r.test_failure_pct, r.train_queries_per_epoch, r.train_failure_pct_per_epoch, r.test_queries_per_execution)
             for r in trainer.test()]
    for i, run in enumerate(runs):
        alone, _ = _numbers(per_run[i], [run])
        assert alone[0] == batch[i], (names[i % 3], run)
