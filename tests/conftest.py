from pathlib import Path

import pytest
import torch
import yaml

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


@pytest.fixture(scope="session")
def hostile_folder(tmp_path_factory):
    """The shared folder of hostile files (tests/hostile.py), built once per process."""
    from tests import hostile

    return hostile.build(tmp_path_factory.mktemp("hostile"))
