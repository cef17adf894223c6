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
    assert line == "tsc-play: argument --episodes: must be a whole number of at least 1, got '-1' (see --help)"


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


# --- tsc.report on damaged sweeps ------------------------------------------------

GOOD_JOB = {"test/failure_pct": 1.0, "test/failure_pct_std": 0.0, "test/failure_pct_per_seed": [1.0],
            "test/queries_per_execution": 0.0, "train/queries_per_epoch_per_seed": [[0.0]],
            "config": {"scenario": "cases", "oracle": "teacher", "heuristic": "none", "at_test": False,
                       "num_seeds": 1, "schedule": {"epochs": 2}}}


def sweep_with(folder, bad: str):
    """A sweep of one good job and one whose metrics.json is ``bad``."""
    for job, text in (("0", json.dumps(GOOD_JOB)), ("1", bad)):
        (folder / job).mkdir(parents=True)
        (folder / job / "metrics.json").write_text(text)
    return folder / "1" / "metrics.json"


def test_report_refuses_a_sweep_with_a_truncated_job_and_names_it(tmp_path):
    bad = sweep_with(tmp_path / "sweep", json.dumps(GOOD_JOB)[:50])
    line = refused(tmp_path, "tsc.report", "sweep")
    assert line.startswith(f"tsc.report: 1 job(s) cannot be reported: {bad.relative_to(tmp_path)}: not readable JSON")
    assert "--skip-bad" in line


def test_report_skips_a_bad_job_when_asked_and_says_which(tmp_path):
    bad = sweep_with(tmp_path, "{}")
    proc = subprocess.run([sys.executable, "-m", "tsc.report", str(tmp_path), "--skip-bad"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines() == [f"tsc.report: skipped {bad}: lacks 'test/failure_pct', "
                                                "'test/failure_pct_std', 'test/queries_per_execution', "
                                                "'test/failure_pct_per_seed', 'train/queries_per_epoch_per_seed', "
                                                "'config' (not a finished tsc job)"]
    assert "cases/teacher" in (tmp_path / "table1.md").read_text()


@pytest.mark.parametrize("metrics, why", [
    ({**GOOD_JOB, "config": 5}, "'config' is 5, not a mapping"),
    ({k: v for k, v in GOOD_JOB.items() if k != "config"}, "lacks 'config'"),
    ({**GOOD_JOB, "config": {"scenario": "cases"}}, "'config' lacks 'oracle', 'heuristic', 'at_test', 'schedule'"),
    ({**GOOD_JOB, "test/failure_pct": "low"}, "'test/failure_pct' is 'low', not a number"),
    ({**GOOD_JOB, "test/failure_pct_per_seed": 3}, "'test/failure_pct_per_seed' is 3, not a list"),
    ([1, 2], "holds a JSON list, not a job's metrics"),
])
def test_report_names_the_file_and_the_field_of_a_foreign_job(tmp_path, metrics, why):
    from tsc.report import ReportError, report

    bad = sweep_with(tmp_path, json.dumps(metrics))
    before = listing(tmp_path)
    with pytest.raises(ReportError) as err:
        report(tmp_path)
    assert f"{bad}: {why}" in str(err.value) and "\n" not in str(err.value)
    assert listing(tmp_path) == before


# --- a person's answers: answers.jsonl and oracle.answers ------------------------

NAMES = {"actions": ["a", "b", "c"], "control_states": ["g0"], "black_box_states": ["s0"]}
HEADER = json.dumps({"run": {"seeds": [0], "sees": "all"}})
ANSWER = {"run": 0, "copy": 0, "phase": "train", "execution": 0, "step": 0, "answer": "a", "latency": 0.5}


def person(folder, answers=None):
    from tsc.people import LOG, PersonOracle, PersonSettings

    return PersonOracle(torch.tensor([True]), [0], NAMES, PersonSettings(answers and str(answers), folder / LOG))


def asked_once(oracle):
    from tensordict import TensorDict

    td = TensorDict({"gate": {"query": torch.tensor([True])}, "control_state": torch.tensor([0]),
                     "action_mask": torch.tensor([[True, True, False]]),
                     "learner": {"probs": torch.tensor([[0.5, 0.5, 0.0]])}, "oracle": {"action": torch.tensor([-1])},
                     "black_box": {"state": torch.tensor([0])}}, batch_size=[1])
    oracle(td)


@pytest.mark.parametrize("lines, why", [
    ([json.dumps({"run": {"seeds": [3], "sees": "all"}}), json.dumps(ANSWER)], "holds the answers of another run: its "
                                                                               "seeds is [3]"),
    ([json.dumps({"run": {"seeds": [0], "sees": "control"}})], "holds the answers of another run: its sees"),
    ([json.dumps(ANSWER)], ", line 1: records no run these answers belong to"),
    (["[1, 2]", json.dumps(ANSWER)], ", line 1: records no run"),
    ([json.dumps({"run": 5}), json.dumps(ANSWER)], ", line 1: records no run"),
    ([HEADER, '{"run": 0, "co', json.dumps(ANSWER)], ", line 2: not JSON (torn or edited)"),
    ([HEADER, "\udcff\udcfe", json.dumps(ANSWER)], ", line 2: not JSON"),
    ([HEADER, json.dumps({**ANSWER, "answer": "zz"})], ", line 2: the saved answer 'zz' is not an action the control "
                                                       "can execute in control state g0"),
    ([HEADER, json.dumps({**ANSWER, "answer": "c"})], ", line 2: the saved answer 'c' is not an action"),
    ([HEADER, json.dumps({**ANSWER, "answer": None})], ", line 2: not a saved answer"),
    ([HEADER, json.dumps({**ANSWER, "latency": "fast"})], ", line 2: not a saved answer"),
    ([HEADER, json.dumps({k: v for k, v in ANSWER.items() if k != "step"})], ", line 2: not a saved answer"),
    ([HEADER, json.dumps({**ANSWER, "phase": "test"})], ", line 2: this answer was given at"),
    ([HEADER, "7"], ", line 2: not a saved answer"),
])
def test_a_hostile_answers_jsonl_is_refused_naming_the_file_and_changes_nothing(tmp_path, lines, why):
    from tsc.people import AnswerError

    log = tmp_path / "answers.jsonl"
    log.write_bytes("\n".join(lines).encode("utf-8", "surrogateescape") + b"\n")
    before = listing(tmp_path)
    with pytest.raises(AnswerError) as err:
        asked_once(person(tmp_path))
    message = str(err.value)
    assert message.startswith(f"{log}") and why in message and "\n" not in message
    assert err.value.exit_code == 2
    assert listing(tmp_path) == before


@pytest.mark.parametrize("content, why", [(None, ": no such file"), ("folder", ": it is a folder, not a regular file"),
                                          (b"\xff\xfe\x00a\n", ": cannot be read as text"),
                                          (b"\n\n", " ran out of answers (add lines)")])
def test_a_hostile_answers_file_is_refused_naming_it_and_changes_nothing(tmp_path, content, why):
    from tsc.people import AnswerError

    given = tmp_path / "given.txt"
    if content == "folder":
        given.mkdir()
    elif content is not None:
        given.write_bytes(content)
    before = listing(tmp_path)
    with pytest.raises(AnswerError) as err:
        asked_once(person(tmp_path, given))
    assert str(err.value).startswith(f"oracle.answers={given}{why}") and "\n" not in str(err.value)
    assert listing(tmp_path) == before
