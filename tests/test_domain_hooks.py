"""A domain hook that returns the wrong thing fails in one line naming it, on both
loops, before any loop reads it (the native one would crash the process)."""

import subprocess
import sys

import pytest

from tests.conftest import ROOT
from tests.toy_episodes import WalkScenario, WalkTrainer
from tsc import engines
from tsc.config import Schedule
from tsc.contract import HookError
from tsc.runs import RunSpec
from tsc.domains.episodes import EpisodeTrainer

BROKEN = {
    "float_state": r"FloatState.black_box_state returned the state as a float32 tensor of shape \[2\]; it must be "
                   r"an int64 tensor of shape \[2\] with values in \[0, 2\)",
    "column_state": r"ColumnState.black_box_state returned the state as an int64 tensor of shape \[2, 1\]; "
                    r"it must be an int64 tensor of shape \[2\]",
    "no_success": r"NoSuccess.advance returned no 'success' \(it returned \[.*\]\); it must return \[.*'success'",
    "raw_tables": r"WalkTrainer.oracle_tables is a bool tensor of shape \[3, 2\]; it must be a bool tensor \[oracle, "
                  r"control_state, black_box_state, action\] of shape \[3, 6, 2, 2\]",
    "control_state": r"Position.state_of returned the control state as values in \[\d, \d\]; it must be an int64 "
                     r"tensor of shape \[2\] with values in \[0, 6\)",
    "no_seen_from": r"Walker does not define the domain hook\(s\) seen_from",
}


def walk_trainer(broken: str, loop: str) -> WalkTrainer:
    runs = [RunSpec(seed=s, heuristic="always") for s in range(2)]
    return WalkTrainer(WalkScenario(broken=broken), runs, Schedule(epochs=1), loop=loop)


@pytest.mark.parametrize("loop", ["auto", "general"])
def test_the_walk_domain_trains_on_both_loops(loop):
    trainer = walk_trainer("", loop)
    assert engines.choose(trainer).name == ("fused step loop" if loop == "auto" else "general loop")
    trainer.train()
    assert len(trainer.test()) == 2


@pytest.mark.parametrize("loop", ["auto", "general"])
@pytest.mark.parametrize("broken", BROKEN)
def test_a_broken_hook_is_named_in_one_line(broken, loop):
    with pytest.raises(HookError, match=BROKEN[broken]) as caught:
        walk_trainer(broken, loop).train()
    assert "\n" not in str(caught.value)


def test_a_float_black_box_state_stops_the_run_in_one_line_not_the_process(tmp_path):
    """The fused loop's native code would read it as integers (the process died, rc 139)."""
    (tmp_path / "scenario").mkdir()
    (tmp_path / "scenario" / "walk.yaml").write_text("kind: tests.toy_episodes\nbroken: float_state\n")
    done = subprocess.run([sys.executable, "-m", "tsc.train", "--config-dir", str(tmp_path), "scenario=walk",
                           "num_seeds=2", "schedule.epochs=1", "progress=false",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    said = done.stdout + done.stderr
    assert done.returncode == 2, said[-2000:]
    assert "Traceback" not in said
    assert "[tsc] FloatState.black_box_state returned the state as a float32 tensor" in said


def test_a_control_view_or_a_trainer_that_leaves_out_its_hook_is_named():
    from tsc.envs.episodes import ControlStateTransform

    class Blind(ControlStateTransform):
        num_states = 1

    with pytest.raises(HookError, match=r"Blind does not define the domain hook\(s\) state_of"):
        Blind(in_keys=["observation"])

    class NoEpisodes(WalkTrainer):
        episodes = EpisodeTrainer.episodes

    with pytest.raises(HookError, match=r"NoEpisodes does not define the domain hook\(s\) episodes"):
        NoEpisodes(WalkScenario(), [RunSpec(seed=0)], Schedule(epochs=1))
