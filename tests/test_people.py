"""A person as the oracle, answered without a person: through stdin and a file."""

import json
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT
from tsc.config import register_configs
from tsc.experiment import ConfigError, run_experiment

register_configs()
SMALL = ["schedule.epochs=2", "schedule.max_length=3", "schedule.repeats=1", "schedule.test_executions=3",
         "schedule.test_steps=10", "num_seeds=1"]
HUMAN = ["scenario=combination_lock", "oracle=human", "heuristic=util", "heuristic.budget=10"]
ANSWERS = ["a", "b", "2", "a", "1", "b", "a", "b", "a", "a", "b", "b", "a", "b", "a", "a"]  # names or numbers


def _train(folder, *extra, stdin=""):
    return subprocess.run([sys.executable, "-m", "tsc.train", *HUMAN, *SMALL, "rollouts=all", f"hydra.run.dir={folder}",
                           *extra], cwd=ROOT, input=stdin, capture_output=True, text=True, timeout=300)


def _given(answers):
    return [{"1": "a", "2": "b"}.get(a, a) for a in answers]


def test_stdin_answers_are_the_ones_trained_on(tmp_path):
    proc = _train(tmp_path / "run", stdin="\n".join(ANSWERS * 3) + "\n")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "the fused loop cannot run oracle 'human'" in proc.stdout
    from tsc.rollouts import load_rollouts

    rollouts, names = load_rollouts(tmp_path / "run")
    train = rollouts["train"][0]
    asked = train["gate", "query"]
    assert 0 < int(asked.sum()) <= 6 * 10  # util asks, within the budget of each execution
    answered = [names["actions"][int(a)] for a in train["oracle", "action"][asked]]
    assert answered == _given(ANSWERS * 3)[: len(answered)]
    # the executed and the recorded (trained-on) action are the person's answer
    assert torch.equal(train["action"][asked], train["oracle", "action"][asked])
    assert torch.equal(train["next", "last_action"][asked], train["oracle", "action"][asked])
    assert (train["oracle", "latency"][asked] > 0).all() and (train["oracle", "latency"][~asked] == 0).all()
    saved = [json.loads(line) for line in (tmp_path / "run" / "answers.jsonl").read_text().splitlines()]
    assert [s["answer"] for s in saved] == answered and all(s["latency"] > 0 for s in saved)


def test_a_stopped_session_resumes_from_its_saved_answers(tmp_path):
    whole = tmp_path / "whole"
    assert _train(whole, stdin="\n".join(ANSWERS * 3) + "\n").returncode == 0
    asked = len((whole / "answers.jsonl").read_text().splitlines())
    (tmp_path / "first.txt").write_text("\n".join(ANSWERS[:5]) + "\n")
    stopped = _train(tmp_path / "run", f"oracle.answers={tmp_path / 'first.txt'}")
    assert stopped.returncode != 0 and "ran out of answers" in stopped.stderr
    assert len((tmp_path / "run" / "answers.jsonl").read_text().splitlines()) == 5
    (tmp_path / "rest.txt").write_text("\n".join((ANSWERS * 3)[5:]) + "\n")
    resumed = _train(tmp_path / "run", f"oracle.answers={tmp_path / 'rest.txt'}")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    saved = [json.loads(line)["answer"] for line in (tmp_path / "run" / "answers.jsonl").read_text().splitlines()]
    assert len(saved) == asked
    metrics = [json.loads((f / "metrics.json").read_text()) for f in (whole, tmp_path / "run")]
    assert metrics[0]["test/failure_pct_per_seed"] == metrics[1]["test/failure_pct_per_seed"]
    assert metrics[0]["train/queries_per_epoch"] == metrics[1]["train/queries_per_epoch"]


def test_a_person_is_not_asked_at_every_step(tmp_path):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["oracle=human", "heuristic=always", *SMALL])
    with pytest.raises(ConfigError, match="would ask a person at every step"):
        run_experiment(cfg, tmp_path)
    sweep = subprocess.run([sys.executable, "-m", "tsc.train", "-m", *HUMAN, "heuristic.beta=0.5,0.9", *SMALL,
                            "hydra/launcher=tsc_batched", f"hydra.sweep.dir={tmp_path}/sweep"], cwd=ROOT,
                           capture_output=True, text=True, input="")
    assert sweep.returncode != 0 and "runs one job at a time" in sweep.stderr
