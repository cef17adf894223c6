from pathlib import Path

import pytest
import torch
import yaml

from tsc import native
from tsc.scenarios import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("cases", "strategy", "combination_lock")

torch.set_num_threads(1)


def load_scenario(name: str):
    raw = yaml.safe_load((ROOT / "conf" / "scenario" / f"{name}.yaml").read_text())
    raw.pop("defaults", None)
    return parse_scenario(raw, name=name)


@pytest.fixture(params=SCENARIOS)
def scenario(request):
    return load_scenario(request.param)


TINY = dict(epochs=2, max_length=3, repeats=1, test_executions=3, test_steps=10)
TINY_OVERRIDES = [f"schedule.{k}={v}" for k, v in TINY.items()]


def run(seed: int, heuristic: str = "none", oracle: str = "teacher", **fields):
    """A run of ``heuristic`` and ``oracle``, with those of ``fields`` their schemas have
    (a batch of every gate can then share one set of settings)."""
    import dataclasses

    from tsc.gates import gate_for
    from tsc.oracles import oracle_for
    from tsc.runs import RunSpec

    known = {f.name for p in (gate_for(heuristic), oracle_for(oracle)) for f in dataclasses.fields(p.schema)}
    return RunSpec(seed, heuristic, oracle, **{k: v for k, v in fields.items() if k in known})


def every_gate(seed: int = 0, native: bool = False, **fields) -> list:
    """A run of every built-in gate (``native``: only those the native engine is
    expected to implement), seeds from ``seed``, each with those of ``fields`` its
    schema has; then the expert, an erring teacher and a budget among them."""
    from tsc.gates import builtin_gates

    gates = [g.name for g in builtin_gates() if g.native or not native]
    runs = [run(seed + k, name, **fields) for k, name in enumerate(gates)]
    n = seed + len(runs)
    return runs + [run(n, gates[-1], "expert", at_test=True, **fields), run(n + 1, gates[-1], error_rate=0.3, **fields),
                   run(n + 2, gates[-2], budget=2, at_test=True, **fields)]


def gate_config(heuristic: str, **fields):
    """``heuristic``'s config with those of ``fields`` its schema has."""
    return run(0, heuristic, **fields).gate


def builtin_gate_names() -> list[str]:
    from tsc.gates import BUILTIN

    return list(BUILTIN)


@pytest.fixture(scope="session")
def hostile_folder(tmp_path_factory):
    """The shared folder of hostile files (tests/hostile.py), built once per process."""
    from tests import hostile

    return hostile.build(tmp_path_factory.mktemp("hostile"))


def native_expected() -> bool:
    """Whether this install should have a native module: it has a C++ compiler (as CI does)."""
    import shutil
    import sysconfig

    compiler = (sysconfig.get_config_var("CXX") or "c++").split()[0]
    return shutil.which(compiler) is not None


def require_native() -> None:
    """Inside a test: skip where no native module can be built, fail where one is expected but missing."""
    if native.module is None:
        if not native_expected():
            pytest.skip("no native module, and no C++ compiler to build one")
        pytest.fail(f"the native module is expected here (a C++ compiler is installed) but missing: {native.MISSING}")


@pytest.fixture
def native_required() -> None:
    require_native()


# a test of the native module: skipped only where no module can be built; where one is
# expected (a compiler is there, as in CI), a missing module fails the test, saying so
needs_native = pytest.mark.usefixtures("native_required")
