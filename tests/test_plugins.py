"""Tests generated from the registries of gates and oracles (tsc.gates, tsc.oracles)
and from what the native module claims (tsc.native.claims), as PyTorch's OpInfo
tests are generated from its operators' declarations: a gate or an oracle added to a
registry gets them with no test file edited, and a native claim without a working
C++ copy fails them.

- every gate the registry expects natively (``native=True``) is claimed by the native
  module, at its version and with every per-run field it declares; every claim names a
  registered plug-in;
- every gate × every oracle × every engine that claims the pair, on the automata,
  Lunar Lander and highway: the per-seed numbers of the reference (the general loop,
  the autograd learner) and of the engine are equal;
- every declared per-run field changes the numbers on every engine that claims it;
- a gate or an oracle the native module does not claim runs on the general loop,
  with one line; a stale native build (another ``fused.cpp``) fails where a native
  build is expected (a C++ compiler here).
"""

from __future__ import annotations

import dataclasses
import logging

import pytest

from tests.conftest import load_scenario, needs_native, require_native
from tsc import engines, native
from tsc.config import Schedule
from tsc.domains.automata import AutomataTrainer
from tsc.domains.lunar import LunarScenario, LunarTrainer
from tsc.envs.lunar import DIMENSIONS
from tsc.gates import builtin_gates, gate_for
from tsc.learners.iosti import IostiConfig
from tsc.oracles import builtin_oracles
from tsc.runs import RunSpec

GATES = builtin_gates() + [gate_for("tests.toy_gate")]  # and a gate from outside tsc, found by its module path
ORACLES = [o for o in builtin_oracles() if not o.person]  # a person cannot answer a generated test
SCHEDULE = Schedule(epochs=2, max_length=6, repeats=1, test_executions=4, test_steps=20)
PROBE_SCHEDULE = Schedule(epochs=3, max_length=8, repeats=2, test_executions=5, test_steps=30)


# -- what the native module claims --------------------------------------------------------
@needs_native
def test_the_native_module_is_built_and_current():
    """Where a native build is expected, a missing module or one built from another
    fused.cpp fails here (and would silently lose its speed or serve older code)."""
    assert native.module is not None, f"{native.MISSING}"
    assert native.stale() is not True, "tsc._fused was built from another fused.cpp: rebuild it (pip install -e .)"


@needs_native
@pytest.mark.parametrize("plugin", [p for p in GATES + builtin_oracles() if p.native], ids=lambda p: p.name)
def test_every_plugin_declared_native_is_claimed_with_its_fields(plugin):
    claim = native.claims().of(plugin.group).get(plugin.name)
    assert claim is not None, f"{plugin.group}={plugin.name} is declared native but tsc._fused does not claim it"
    assert claim.version == plugin.version, f"{plugin.name}: native version {claim.version}, Python's {plugin.version}"
    for f in plugin.run_fields:
        assert f.name in claim.fields, f"{plugin.group}.{f.name} of {plugin.name} is not read by the native code"
        kind = claim.fields[f.name]
        if f.choices is not None:
            assert set(kind) == set(f.choices), f"{plugin.name}.{f.name}: native choices {kind}, Python's {f.choices}"
        else:
            assert kind == f.kind, f"{plugin.name}.{f.name}: native type {kind}, Python's {f.kind}"


@needs_native
def test_every_native_claim_names_a_registered_plugin():
    registered = {"heuristic": {p.name: p for p in GATES}, "oracle": {p.name: p for p in builtin_oracles()}}
    for group, plugins in registered.items():
        for name, claim in native.claims().of(group).items():
            assert name in plugins, f"tsc._fused claims {group}={name}, which no registry holds"
            schema_fields = {f.name for f in plugins[name].fields}
            assert set(claim.fields) <= schema_fields, f"{name}: native fields {set(claim.fields) - schema_fields}"


# -- every gate x every oracle x every engine ------------------------------------------------
PAIRS = [(g, o) for g in GATES for o in ORACLES]


def _runs(pairs) -> list[RunSpec]:
    """A run per (gate, oracle) pair, its seed the pair's place among every pair."""
    return [RunSpec(PAIRS.index((gate, oracle)), gate.name, oracle.name) for gate, oracle in pairs]


def _numbers(trainer, learned: bool = False) -> list[tuple]:
    """Each run's numbers (with ``learned``, also what it learned: the learner's and
    its gate's parameters, its oracles' trust)."""
    trainer.train()
    numbers = [(r.train_failure_pct_per_epoch, r.train_queries_per_epoch, r.test_failure_pct,
                r.test_queries_per_execution, r.test_total_reward, r.test_outcomes, r.train_trust_per_epoch)
               for r in trainer.test()]
    if learned:
        tensors = trainer.learned_tensors() + ([trainer.trust] if trainer.trust is not None else [])
        numbers = [n + tuple(t[r].flatten().tolist() for t in tensors) for r, n in enumerate(numbers)]
    return numbers


def _automata(runs, engine, schedule=SCHEDULE, scenario="strategy", **learner):
    return AutomataTrainer(load_scenario(scenario), runs, schedule, IostiConfig(engine=engine, **learner))


def _lunar(runs, engine):
    coarse = {d: [0.0] for d in DIMENSIONS}  # 64 control states: the reference learner stays small
    return LunarTrainer(LunarScenario(episode_steps=12, test_episodes=1, edges=coarse), runs, Schedule(epochs=1),
                        IostiConfig(engine=engine))


def _highway(runs, engine):
    pytest.importorskip("highway_env")
    from tsc.domains.highway import HighwayScenario, HighwayTrainer

    return HighwayTrainer(HighwayScenario(episode_steps=4, test_episodes=1, driver="careless", driver_p=0.5), runs,
                          Schedule(epochs=1), IostiConfig(engine=engine))


DOMAINS = {"automata": (_automata, engines.FUSED_AGREEMENT), "lunar": (_lunar, engines.FUSED_STEPS),
           "highway": (_highway, engines.FUSED_STEPS)}


def _claimed_run(run: RunSpec) -> bool:
    """Whether the native module claims this run's gate and oracle, with their values."""
    return all(native.unclaimed(run.plugin(g), run.config(g), g) is None for g in ("heuristic", "oracle"))


def _claimed(gate, oracle) -> bool:
    return _claimed_run(RunSpec(0, gate.name, oracle.name))


@pytest.mark.parametrize("domain", list(DOMAINS))
def test_every_engine_gives_the_reference_numbers_for_every_gate_and_oracle(domain):
    """The general loop with the autograd learner is the reference; each engine that
    claims a (gate, oracle) pair must give its per-seed numbers exactly."""
    make, engine = DOMAINS[domain]
    reference = dict(zip(PAIRS, _numbers(make(_runs(PAIRS), "autograd"))))
    require_native()  # where no native module can be built, the general loop is the only engine
    claimed = [pair for pair in PAIRS if _claimed(*pair)]
    assert claimed, "the native module claims no pair of a built-in gate and oracle"
    trainer = make(_runs(claimed), "fused")
    assert engines.choose(trainer) is engine
    ours = dict(zip(claimed, _numbers(trainer)))
    wrong = [f"{g.name} x {o.name}" for (g, o) in claimed if ours[(g, o)] != reference[(g, o)]]
    assert not wrong, f"{engine.name} differs from the reference for {wrong}"
    for gate in GATES:  # a gate declared native is claimed with every oracle the native code has
        if gate.native and native.module is not None:
            assert all((gate, o) in claimed for o in ORACLES if o.native), gate.name


# -- every declared field matters ---------------------------------------------------------------
def _probes():
    """(plug-in, field, the two values, the other fields they need) for every declared per-run field."""
    out = []
    for plugin in GATES + ORACLES:
        for f in plugin.run_fields:
            if f.name in getattr(plugin, "inert", ()):
                continue
            assert f.probe is not None, f"{plugin.group}.{f.name} of {plugin.name} declares no probe"
            fields = {f2.name for f2 in dataclasses.fields(plugin.schema)}
            extra = {k: v for k, v in {**plugin.probe_context, **f.probe.get("with", {})}.items() if k in fields}
            out.append((plugin, f, f.probe["values"], extra))
    return out


def _probe_runs(probes) -> list[RunSpec]:
    runs = []
    for plugin, f, values, extra in probes:
        for value in values:
            fields = {**extra, f.name: value}
            config = plugin.schema(**fields)
            if plugin.group == "heuristic":  # the teacher answers; a gate's field decides when it is asked
                runs.append(RunSpec(7, config, "teacher"))
            else:  # the control asks at every training step; an oracle's field decides what it answers
                runs.append(RunSpec(7, "always", config))
    return runs


@pytest.mark.parametrize("engine", ["autograd", "fused"])
def test_every_declared_field_changes_the_numbers(engine):
    """Two runs of the same seed that differ in one declared per-run field (its
    declaration's probe) give different numbers or learn different values, on Strategy
    or the Combination lock, on the reference and on the engine that claims it."""
    probes = _probes()
    if engine == "fused":
        require_native()
        probes = [p for p in probes if all(_claimed_run(r) for r in _probe_runs([p]))]
    runs = _probe_runs(probes)
    same = set(range(len(probes)))
    for scenario in ("strategy", "combination_lock"):
        trainer = _automata(runs, engine, PROBE_SCHEDULE, scenario=scenario, action_weights={"b": 5.0})
        if engine == "fused":
            assert engines.choose(trainer) is engines.FUSED_AGREEMENT
        numbers = _numbers(trainer, learned=True)
        same &= {k for k in range(len(probes)) if numbers[2 * k] == numbers[2 * k + 1]}
    unchanged = [f"{probes[k][0].name}.{probes[k][1].name}" for k in sorted(same)]
    assert not unchanged, f"these fields changed no number ({engine}): {unchanged}"


# -- what the native module does not claim ------------------------------------------------------
def test_a_gate_the_native_module_does_not_claim_runs_on_the_general_loop_with_one_line(monkeypatch, caplog):
    require_native()
    gate = next(g for g in GATES if g.native and g.knob)  # a gate with a field of its own
    claims = native.claims()
    stale = dataclasses.replace(claims, gates={k: v for k, v in claims.gates.items() if k != gate.name})
    monkeypatch.setattr(native, "_claims", stale)  # as a module built before the gate was written
    engines._said.clear()
    other = next(g.name for g in GATES if g.native and g is not gate)
    mixed = [RunSpec(0, gate.name), RunSpec(1, other)]
    with caplog.at_level(logging.INFO, logger="tsc"):
        assert engines.choose(_automata(mixed, "fused")) is engines.GENERAL
        assert engines.choose(_automata(mixed, "fused")) is engines.GENERAL
    lines = [r.message for r in caplog.records if f"heuristic={gate.name} (not in the native module)" in r.message]
    assert len(lines) == 1  # one line, once
    assert engines.choose(_automata([RunSpec(1, other)], "fused")) is engines.FUSED_AGREEMENT  # the others stay native
    monkeypatch.setattr(native, "_claims", claims)
    reference = _numbers(_automata(mixed, "autograd"))
    monkeypatch.setattr(native, "_claims", stale)
    assert _numbers(_automata(mixed, "fused")) == reference


def test_a_native_claim_of_another_version_or_field_is_not_used(monkeypatch):
    require_native()
    gate = next(g for g in GATES if g.native and g.knob)
    claims = native.claims()
    old = dataclasses.replace(claims.gates[gate.name], version=gate.version - 1)
    monkeypatch.setattr(native, "_claims", dataclasses.replace(claims, gates={**claims.gates, gate.name: old}))
    assert "version" in engines.fused.unsupported(_automata([RunSpec(0, gate.name)], "fused"), None)
    fewer = dataclasses.replace(claims.gates[gate.name], fields={})
    monkeypatch.setattr(native, "_claims", dataclasses.replace(claims, gates={**claims.gates, gate.name: fewer}))
    assert "does not implement" in engines.fused.unsupported(_automata([RunSpec(0, gate.name)], "fused"), None)


def test_the_native_code_refuses_a_gate_id_it_does_not_know(monkeypatch):
    """An id past the native claims tables is an error, never a gate that never asks."""
    require_native()
    from tsc.engines.fused import FusedAutomataLoop

    trainer = _automata([RunSpec(0, "always")], "fused")
    loop = FusedAutomataLoop(trainer)
    loop.keep["gate"][0] = len(native.claims().gates)
    with pytest.raises(ValueError, match="gate id"):
        loop.train()
