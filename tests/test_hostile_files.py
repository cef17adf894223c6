"""Hostile inputs to the entry points that read files: a person's answers in all their
forms, ``tsc.report``, ``tsc.play``'s arguments and damaged checkpoints.

Each is refused with one line naming the field or the file, a non-zero exit and no
traceback, and writes or changes nothing. The command-line cases run the real entry
point (a subprocess, ~2 s each, so few of them); the rest call the functions directly.
"""

import fractions
import json
import subprocess
import sys

import pytest
import torch

from tests.conftest import ROOT
from tsc import checkpoint


def listing(folder):
    """Every path below ``folder`` with its modification time: what a refusal must leave alone."""
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


def refused(folder, *command):
    """Runs ``python -m <command>`` in ``folder``; asserts a one-line refusal that touched nothing there."""
    before = listing(folder)
    proc = subprocess.run([sys.executable, "-m", *map(str, command)], cwd=folder, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert listing(folder) == before
    return lines[0]


# --- damaged checkpoints ---------------------------------------------------------


def test_a_checkpoint_holding_other_objects_is_refused_without_unsafe_advice(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"format": checkpoint.FORMAT, "config": fractions.Fraction(1, 3)}, run / checkpoint.NAME)
    line = refused(tmp_path, "tsc.evaluate", "run")
    assert "checkpoint.pt is not a checkpoint tsc can read safely" in line and "re-run the training" in line
    assert "weights_only" not in line and "False" not in line


@pytest.mark.parametrize("damage", ["truncated", "empty", "text"])
def test_a_damaged_checkpoint_says_what_is_wrong_in_tscs_words(tmp_path, damage):
    path = tmp_path / checkpoint.NAME
    torch.save({"format": checkpoint.FORMAT, "weights": torch.zeros(100)}, path)
    whole = path.read_bytes()
    path.write_bytes({"truncated": whole[: len(whole) // 2], "empty": b"", "text": b"not a checkpoint\n"}[damage])
    with pytest.raises(checkpoint.CheckpointError) as err:
        checkpoint.load(tmp_path)
    message = str(err.value)
    assert str(path) in message and "re-run the training" in message and "\n" not in message
    assert "weights_only" not in message
    assert ("is empty" if damage == "empty" else "truncated or corrupt") in message


# --- tsc.play's arguments --------------------------------------------------------


def test_play_refuses_no_episodes_before_it_flies_or_writes(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / checkpoint.NAME).write_bytes(b"")
    line = refused(tmp_path, "tsc.play", "run", "--episodes", "-1", "--pilot", "heuristic")
    assert line == "python -m tsc.play: argument --episodes: must be a whole number of at least 1, got '-1' (see --help)"


@pytest.mark.parametrize("args", [["--episodes", "0"], ["--episodes", "1.5"], ["--episodes", "two"],
                                  ["--max-steps", "0"]])
def test_play_counts_are_whole_numbers_of_at_least_one(tmp_path, capsys, args):
    from tsc.play import main

    with pytest.raises(SystemExit) as stop:
        main([str(tmp_path), *args])
    assert stop.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"argument {args[0]}: must be a whole number of at least 1, got '{args[1]}'" in line
    assert listing(tmp_path) == {}
