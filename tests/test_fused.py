"""The fused engine against the literal reference (learner.engine=autograd, the
general TorchRL loop): the same metrics on tiny schedules, parameters within float
rounding (the native code sums in another order), the same Q-tables."""

import logging

import pytest
import torch

from tests.conftest import every_gate, load_scenario, needs_native, run
from tsc import engines, native
from tsc.domains.automata import AutomataTrainer
from tsc.domains.lunar import LunarScenario, LunarTrainer
from tsc.envs.automata import SharedAutomataEnv
from tsc.learners.iosti import ForwardAccumulationLearner, IostiConfig as LearnerConfig
from tsc.config import Schedule
from tsc.runs import RunSpec

pytestmark = needs_native  # where a native build is expected, a missing module fails here

SCHEDULE = Schedule(epochs=2, max_length=5, repeats=2, test_executions=6, test_steps=30)
# every gate the native engine implements; the expert among them: case 3 on Cases
EVERY_HEURISTIC = every_gate(seed=4, native=True, query_cost=1.0)
PARAM_TOLERANCE = 1e-5


def _numbers(trainer):
    trainer.train()
    results = trainer.test()
    numbers = [(r.test_failure_pct, r.test_queries_per_execution, r.train_failure_pct_per_epoch,
                r.train_queries_per_epoch, r.test_total_reward, r.test_outcomes) for r in results]
    return numbers, trainer.learner.params, trainer.gate_state.get("rl", {}).get("q_table")


def _assert_same(reference, ours):
    (a, pa, qa), (b, pb, qb) = reference, ours
    assert a == b
    for k in pa:
        assert torch.allclose(pa[k], pb[k], atol=PARAM_TOLERANCE), k
    assert (qa is None and qb is None) or torch.equal(qa, qb)


def _automata(scenario, engine, runs=EVERY_HEURISTIC, schedule=SCHEDULE, loop="auto", **learner):
    return AutomataTrainer(scenario, runs, schedule, LearnerConfig(engine=engine, **learner), loop=loop)


@pytest.mark.parametrize("learner", [
    {}, {"lookahead": 2}, {"grad_mode": "truncated"}, {"loss_input": "logits", "lookahead": 1},
    {"failure_sign": False}, {"action_weights": "first x3"}])
def test_fused_loop_equals_autograd(scenario, learner):
    if learner.get("action_weights") == "first x3":  # the scenario's first action weighs 3 as the right answer
        learner = {"action_weights": {scenario.actions[0]: 3.0}, "lookahead": 1}
    reference = _numbers(_automata(scenario, "autograd", **learner))
    trainer = _automata(scenario, "fused", **learner)
    assert engines.choose(trainer) is engines.FUSED_AGREEMENT  # the whole loop runs natively
    _assert_same(reference, _numbers(trainer))


def test_weighted_util_in_the_fused_loop_equals_autograd(scenario):
    """heuristic.weighted: util weighs a wrong answer by the learner's action_weights;
    the native gate decides as the Python one does, with and without the weights."""
    runs = [RunSpec(seed=s, heuristic="util", beta=b, weighted=w) for s, b, w in
            ((1, 0.3, True), (1, 0.3, False), (2, 0.6, True), (3, 0.99, True))]
    for learner in ({"action_weights": {scenario.actions[0]: 5.0}}, {}):
        reference = _numbers(_automata(scenario, "autograd", runs=runs, **learner))
        trainer = _automata(scenario, "fused", runs=runs, **learner)
        assert engines.choose(trainer) is engines.FUSED_AGREEMENT
        _assert_same(reference, _numbers(trainer))
        if learner and scenario.name == "combination_lock":
            weighted, unweighted = reference[0][0], reference[0][1]
            assert weighted[3] != unweighted[3], "weighing the costly miss should change the training queries"


def test_native_learner_in_the_general_loop_equals_autograd(scenario):
    reference = _numbers(_automata(scenario, "autograd", lookahead=1))
    general = _automata(scenario, "fused", lookahead=1, loop="general")
    assert engines.choose(general) is engines.GENERAL
    _assert_same(reference, _numbers(general))


def test_mixed_use_cases_in_one_fused_batch_equal_autograd():
    names = ("cases", "strategy", "combination_lock")
    per_run = [load_scenario(names[i % 3]) for i in range(len(EVERY_HEURISTIC))]
    reference = _numbers(_automata(per_run, "autograd"))
    _assert_same(reference, _numbers(_automata(per_run, "fused")))


def test_fused_runs_are_the_same_alone_in_a_batch_and_on_two_threads():
    s = load_scenario("strategy")
    batch, params, q = _numbers(_automata(s, "fused"))
    for i in (2, 5):
        alone, p_alone, _ = _numbers(_automata(s, "fused", runs=[EVERY_HEURISTIC[i]]))
        assert alone[0] == batch[i]
        assert all(torch.equal(p_alone[k][0], params[k][i]) for k in params)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert _numbers(_automata(s, "fused"))[0] == batch
    finally:
        torch.set_num_threads(threads)


def test_lunar_fused_step_loop_equals_autograd():
    runs = every_gate(native=True, beta=0.9)
    runs.append(run(len(runs), "util", beta=0.9, weighted=True))
    scenario = LunarScenario(episode_steps=30, test_episodes=2)

    def trainer(engine):
        return LunarTrainer(scenario, runs, Schedule(epochs=2), LearnerConfig(engine=engine))

    reference = _numbers(trainer("autograd"))
    ours = trainer("fused")
    assert engines.choose(ours) is engines.FUSED_STEPS
    _assert_same(reference, _numbers(ours))


def test_case_3_trains_on_the_recorded_action(scenario):
    """Cases, the expert, always: at (g1, e1) the expert answers b or c, which g1
    cannot execute; the control records its only enabled action, a. With L = 0 the
    failure reinforces the other enabled actions: none, so the loss is zero and one
    training step leaves the learner unchanged, in every engine."""
    cases = load_scenario("cases")
    runs = [RunSpec(seed=3, heuristic="always", oracle="expert")]
    one_step = Schedule(epochs=1, max_length=1, repeats=1, test_executions=1, test_steps=1)
    for engine, general in (("autograd", True), ("forward", True), ("fused", True), ("fused", False)):
        trainer = _automata(cases, engine, runs=runs, schedule=one_step, loop="general" if general else "auto")
        before = {k: v.clone() for k, v in trainer.learner.params.items()}
        _numbers(trainer)
        assert trainer.train_results[0].train_failure_pct_per_epoch == [100.0]
        for k, v in trainer.learner.params.items():
            assert torch.equal(v, before[k]), (engine, general, k)


def test_dqn_gate_runs_on_the_general_loop_with_a_line_saying_so(caplog):
    s = load_scenario("strategy")
    runs = [RunSpec(seed=1, heuristic="rl", at_test=True, variant="dqn"), RunSpec(seed=2, heuristic="util", beta=0.9)]
    schedule = Schedule(epochs=1, max_length=6, repeats=1, test_executions=2, test_steps=10)
    engines._said.clear()
    with caplog.at_level(logging.INFO, logger="tsc"):
        torch.manual_seed(0)
        ours = _numbers(_automata(s, "fused", runs=runs, schedule=schedule))
    assert sum("cannot run heuristic.variant=dqn" in r.message for r in caplog.records) == 1
    torch.manual_seed(0)
    reference = _numbers(_automata(s, "autograd", runs=runs, schedule=schedule))
    assert ours[0] == reference[0]


def test_rollouts_run_on_the_general_loop_with_the_fused_numbers():
    s = load_scenario("combination_lock")
    fused_numbers = _numbers(_automata(s, "fused"))
    trainer = _automata(s, "fused")
    seen = []
    trainer.train(on_step=seen.append)
    results = trainer.test(on_step=seen.append)
    assert seen and [r.test_failure_pct for r in results] == [n[0] for n in fused_numbers[0]]


def test_native_env_step_equals_the_tensor_step(scenario):
    n = 500
    gen = torch.Generator().manual_seed(0)
    envs = [SharedAutomataEnv(scenario, batch_size=n, native=native) for native in (True, False)]
    assert envs[0].native and not envs[1].native
    tds = []
    for env in envs:
        env.set_stream_keys(torch.arange(n) * 7919)
        tds.append(env.reset())
    for _ in range(40):
        action = torch.randint(0, env.num_actions, (n,), generator=gen)  # every step case, unexecutable actions too
        for i, env in enumerate(envs):
            tds[i]["action"] = action
            tds[i] = env.step(tds[i])["next"]
        for key in ("control_state", "last_action", "failure", ("black_box", "state"), "action_mask"):
            assert torch.equal(tds[0][key], tds[1][key]), key


def test_without_the_native_module_fused_falls_back_with_one_warning(monkeypatch, caplog):
    monkeypatch.setattr(native, "module", None)  # as after an install without a C++ compiler
    monkeypatch.setattr(native, "MISSING", "the native module tsc._fused is not built (No module named 'tsc._fused')")
    monkeypatch.setattr(native, "_warned", False)
    s = load_scenario("cases")
    with caplog.at_level(logging.WARNING, logger="tsc"):
        a = _automata(s, "fused")
        b = _automata(s, "fused")
        env = SharedAutomataEnv(s)
    assert isinstance(a.learner, ForwardAccumulationLearner) and engines.choose(a) is engines.GENERAL and not env.native
    warnings = [r for r in caplog.records if "native module" in r.message]
    assert len(warnings) == 1 and "learner.engine=forward" in warnings[0].message
    assert _numbers(a)[0] == _numbers(_automata(s, "forward"))[0] == _numbers(b)[0]


def test_native_streams_are_the_python_streams():
    from tsc.rng import CounterRNG, derive_keys, stream_id

    for seed, name, copy in ((0, "train/0/env", 0), (7, "test/learner", 99), (-3, "train/3039/panel", 1)):
        assert native.module.derive_key(seed, stream_id(name), copy) == int(derive_keys(seed, stream_id(name), copy))
    keys = derive_keys(5, stream_id("test/oracle"), torch.arange(4))
    rng = CounterRNG(keys)
    first = torch.stack([rng.uniform() for _ in range(3)])
    start = rng.advance(2)  # two draws handed to native code, then Python's stream goes on
    assert start == 3 and torch.equal(CounterRNG(keys).uniform(), first[0])
    again = CounterRNG(keys)
    assert torch.equal(torch.stack([again.uniform() for _ in range(6)])[5], rng.uniform())


def test_the_native_module_is_built_with_the_python_constants():
    """tsc/core.py owns every limit the native code also knows; the module exports
    what it was built with, and tsc.native refuses a module whose values differ (a
    constant changed on one side only)."""
    assert native.module.constants() == native.expected_constants()


def test_a_limit_changed_on_the_python_side_refuses_the_built_module(monkeypatch):
    from tsc import core

    monkeypatch.setattr(core, "MAX_MEMBERS", core.MAX_MEMBERS + 1)
    module, missing = native._load()
    assert module is None and "other limits" in missing


# -- the learner's kernels ------------------------------------------------------------

def _floats_to_check() -> torch.Tensor:
    """Every 8191st float32 bit pattern (every exponent, both signs), every 211th from
    1/16 to 32 (where a learner's gates are), and each side of every branch of
    fdlibm's tanhf: |x| = 1 and 22, 2|x| at ln2 / 2, 1.5 ln2 and k ln2 for the k where
    expm1f changes formula, the tiny, zero, inf and NaN."""
    import math

    dense = torch.arange(0x3D800000, 0x42000000, 211, dtype=torch.int64)
    ints = torch.cat([torch.arange(0, 2**32, 8191, dtype=torch.int64), dense, dense | 0x80000000])
    edges = [1.0, 22.0, 2.0**-25, 2.0**-26, 0.0] + [k * math.log(2) / 2 for k in (0.5, 1.5, 2, 3, 22, 23, 56, 57)]
    edge_bits = torch.tensor(edges, dtype=torch.float32).view(torch.int32).to(torch.int64)
    near = (edge_bits[:, None] + torch.arange(-3, 4)).flatten()
    ints = torch.cat([ints, near, near | 0x80000000, torch.tensor([0x7F800000, 0xFF800000, 0x7FC00000])])
    ints = ints & 0xFFFFFFFF
    return torch.where(ints >= 2**31, ints - 2**32, ints).to(torch.int32).view(torch.float32)


def _native_tanh(x: torch.Tensor, avx2: bool) -> torch.Tensor:
    out = torch.empty_like(x)
    native.module.tanh({"values": x.data_ptr(), "out": out.data_ptr(), "n": x.numel(), "avx2": int(avx2)})
    return out


def _fdlibm_tanhf():
    """The C library's tanhf where it is fdlibm's algorithm (glibc before 2.41), else None."""
    import ctypes
    import ctypes.util
    import platform

    lib, version = platform.libc_ver()
    if lib != "glibc" or tuple(int(v) for v in version.split(".")[:2]) >= (2, 41):
        return None
    tanhf = ctypes.CDLL(ctypes.util.find_library("m")).tanhf
    tanhf.restype, tanhf.argtypes = ctypes.c_float, [ctypes.c_float]
    return tanhf


def test_the_learners_tanh_is_fdlibms_tanhf_bit_for_bit_with_either_kernel_set():
    """The learner computes tanh 8 lanes at a time, every branch of fdlibm's tanhf
    for every lane: each lane must give tanhf's bits. Checked against the C library
    where it is fdlibm's (glibc before 2.41, as on CI), and everywhere against tanh
    in float64 (within 3 ulp: fdlibm's tanhf is off by up to 2.05) and between the two
    kernel sets."""
    x = _floats_to_check()
    ours = _native_tanh(x, avx2=False)
    if native.module.kernels() == "avx2":
        assert torch.equal(ours.view(torch.int32), _native_tanh(x, avx2=True).view(torch.int32))
    finite = torch.isfinite(x)
    exact = torch.tanh(x[finite].double())
    ulp = (exact.float().nextafter(torch.tensor(float("inf"))) - exact.float()).double().abs()
    assert ((ours[finite].double() - exact).abs() <= 3 * ulp).all()
    assert torch.isnan(ours[torch.isnan(x)]).all()
    tanhf = _fdlibm_tanhf()
    if tanhf is None:
        pytest.skip("the C library's tanhf is not fdlibm's here: checked against float64 only")
    theirs = torch.tensor([tanhf(v) for v in x.tolist()], dtype=torch.float32)
    same = ours.view(torch.int32) == theirs.view(torch.int32)
    assert (same | (torch.isnan(ours) & torch.isnan(theirs))).all(), x[~same][:5]


KERNEL_RUN = """
import hashlib, json, torch
from tests.conftest import every_gate, load_scenario
from tsc import native
from tsc.domains.automata import AutomataTrainer
from tsc.learners.iosti import IostiConfig
from tsc.config import Schedule
trainer = AutomataTrainer(load_scenario("cases"), every_gate(seed=4, native=True, query_cost=1.0),
                          Schedule(epochs=3, max_length=8, repeats=2, test_executions=10, test_steps=40),
                          IostiConfig(engine="fused"), loop="auto")
trainer.train()
results = trainer.test()
digest = hashlib.sha256()
for name, value in sorted(trainer.learner.params.items()):
    digest.update(value.numpy().tobytes())
digest.update(json.dumps([(r.test_failure_pct, r.train_failure_pct_per_epoch) for r in results]).encode())
print(native.module.kernels(), digest.hexdigest())
"""


def test_the_avx2_and_baseline_kernels_train_to_the_same_bits():
    """The learner's kernels are compiled for the baseline CPU and for AVX2 (the ones
    that run where the CPU has it): a training with each gives the same parameters,
    bit for bit, and the same numbers."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    if native.module.kernels() != "avx2":
        pytest.skip("this CPU runs the baseline kernels only")
    root = Path(__file__).resolve().parents[1]

    def run_with(kernels: str) -> list[str]:
        env = {**os.environ, "TSC_NATIVE_KERNELS": kernels}
        out = subprocess.run([sys.executable, "-c", KERNEL_RUN], cwd=root, env=env, capture_output=True, text=True,
                             check=True)
        return out.stdout.split()

    avx2, baseline = run_with("auto"), run_with("baseline")
    assert avx2[0] == "avx2" and baseline[0] == "baseline"
    assert avx2[1] == baseline[1]
