"""A person as the oracle, answered without a person: through stdin and a file."""

import json
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT
from tsc.configstore import register_configs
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
    assert "the fused loop cannot run oracle=human" in proc.stdout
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
    header, *saved = [json.loads(line) for line in (tmp_path / "run" / "answers.jsonl").read_text().splitlines()]
    run = header["run"]  # what the answers belong to: the seeds, what the person sees, what decides the questions
    assert run["seeds"] == [0] and run["sees"] == "all" and run["heuristic"] == "util" and run["budget"] == 10
    assert run["learner"]["name"] == "iosti" and run["gate"]["beta"] == 0.95
    assert [s["answer"] for s in saved] == answered and all(s["latency"] > 0 for s in saved)


def test_a_stopped_session_resumes_from_its_saved_answers(tmp_path):
    whole = tmp_path / "whole"
    assert _train(whole, stdin="\n".join(ANSWERS * 3) + "\n").returncode == 0
    asked = len((whole / "answers.jsonl").read_text().splitlines())
    (tmp_path / "first.txt").write_text("\n".join(ANSWERS[:5]) + "\n")
    stopped = _train(tmp_path / "run", f"oracle.answers={tmp_path / 'first.txt'}")
    assert stopped.returncode != 0 and "ran out of answers" in stopped.stdout + stopped.stderr
    assert len((tmp_path / "run" / "answers.jsonl").read_text().splitlines()) == 1 + 5  # the run, its answers
    (tmp_path / "rest.txt").write_text("\n".join((ANSWERS * 3)[5:]) + "\n")
    resumed = _train(tmp_path / "run", f"oracle.answers={tmp_path / 'rest.txt'}")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert len((tmp_path / "run" / "answers.jsonl").read_text().splitlines()) == asked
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
    assert sweep.returncode != 0 and "answers one job at a time" in sweep.stderr


# --- the person's oracle alone: where answers come from and what they must be -------

NAMES = {"actions": ["a", "b", "c"], "control_states": ["g0", "g1"], "black_box_states": ["s0", "s1"]}
RUN = {"scenario": "combination_lock", "heuristic": {"name": "util", "beta": 0.95, "budget": 10}}


def _person(folder, answers=None, seeds=(0,), run=RUN, sees="all"):
    from tsc.people import LOG, PersonOracle, PersonSettings

    return PersonOracle(torch.tensor([True]), list(seeds), NAMES,
                        PersonSettings(str(answers) if answers else None, folder / LOG, sees, run))


def _ask(person, mask=(True, True, False)):
    """One query in control state g0, where the control can execute ``mask``'s actions."""
    from tensordict import TensorDict

    td = TensorDict({"gate": {"query": torch.tensor([True])}, "control_state": torch.tensor([0]),
                     "action_mask": torch.tensor([mask]), "learner": {"probs": torch.tensor([[0.5, 0.5, 0.0]])},
                     "oracle": {"action": torch.tensor([-1])}, "black_box": {"state": torch.tensor([0])}},
                    batch_size=[1])
    return NAMES["actions"][int(person(td)["oracle", "action"][0])]


def _answered(folder, lines, asks=3):
    """A person's session answered from a file of ``lines``; returns the answers.jsonl it wrote."""
    (folder / "given.txt").write_text("\n".join(lines) + "\n")
    person = _person(folder, folder / "given.txt")
    for _ in range(asks):
        _ask(person)
    return folder / "answers.jsonl"


def test_saved_answers_record_their_run_and_another_run_is_refused(tmp_path):
    from tsc.people import AnswerError

    log = _answered(tmp_path, ["a", "b", "2"])
    assert json.loads(log.read_text().splitlines()[0]) == {"run": {"seeds": [0], "sees": "all", **RUN}}
    again = _person(tmp_path)  # the same run: replayed, nobody asked
    assert [_ask(again) for _ in range(3)] == ["a", "b", "b"]
    for other, differs in (({"seeds": (1,)}, "seeds is [0], this run's is [1]"), ({"sees": "control"}, "sees"),
                           ({"run": {**RUN, "heuristic": {**RUN["heuristic"], "beta": 0.5}}},
                            "heuristic.beta is 0.95, this run's is 0.5"),
                           ({"run": {**RUN, "scenario": "cases"}}, "scenario is 'combination_lock'")):
        with pytest.raises(AnswerError) as err:
            _person(tmp_path, **other)
        message = str(err.value)
        assert message.startswith(f"{log} holds the answers of another run: its {differs}") and "\n" not in message
        assert "use a new run folder (hydra.run.dir), or delete the file" in message
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[1:]) + "\n")  # an older tsc's file: no run recorded
    with pytest.raises(AnswerError, match=f"{log}, line 1: records no run these answers belong to"):
        _person(tmp_path)


def test_a_torn_last_line_is_dropped_with_a_warning_and_a_torn_middle_line_is_an_error(tmp_path, caplog):
    from tsc.people import AnswerError

    log = _answered(tmp_path, ["a", "b", "a"])
    whole = log.read_text()
    log.write_text(whole[:-20])  # a stop while the last answer was written
    (tmp_path / "more.txt").write_text("b\n")
    with caplog.at_level("WARNING", logger="tsc"):
        person = _person(tmp_path, tmp_path / "more.txt")
    (warning,) = [r.message for r in caplog.records]
    assert warning == f"[tsc] {log}: dropped its torn last line 4 (a stop while it was written; that question is asked again)"
    assert [_ask(person) for _ in range(3)] == ["a", "b", "b"]  # the torn answer is asked again
    assert len(log.read_text().splitlines()) == 4 and all(json.loads(line) for line in log.read_text().splitlines())
    lines = log.read_text().splitlines()
    log.write_text("\n".join([lines[0], lines[1][:-9], *lines[2:]]) + "\n")
    with pytest.raises(AnswerError, match=f"^{log}, line 2: not JSON \\(torn or edited\\); restore the line, or delete"):
        _person(tmp_path)


@pytest.mark.parametrize("entry, why", [({"answer": "zz"}, "the saved answer 'zz' is not an action the control can "
                                                           "execute in control state g0"),
                                        ({"answer": "c"}, "the saved answer 'c' is not an action"),
                                        ({"answer": 3}, "not a saved answer"), ({"latency": -1}, "not a saved answer"),
                                        ({"step": 7}, "this answer was given at")])
def test_a_replayed_answer_is_checked_as_a_typed_one(tmp_path, entry, why):
    from tsc.people import AnswerError

    log = _answered(tmp_path, ["a", "b", "a"])
    lines = log.read_text().splitlines()
    lines[2] = json.dumps({**json.loads(lines[2]), **entry})
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(AnswerError) as err:
        person = _person(tmp_path)
        for _ in range(3):
            _ask(person)
    assert str(err.value).startswith(f"{log}, line 3: {why}") and "\n" not in str(err.value)


def test_an_answers_file_line_the_control_cannot_execute_is_refused_as_at_the_terminal(tmp_path, capsys):
    log = _answered(tmp_path, ["c", "a", "zz", "3", "2", "b"], asks=3)
    assert [json.loads(line)["answer"] for line in log.read_text().splitlines()[1:]] == ["a", "b", "b"]
    refused = capsys.readouterr().err.splitlines()
    given = tmp_path / "given.txt"
    assert refused == [f"[tsc] oracle.answers={given}, line {n}: {a!r} is not an action the control can execute here; "
                       "answer one of a, b, 1, 2" for n, a in ((1, "c"), (3, "zz"), (4, "3"))]


def test_a_stopped_person_says_where_and_how_to_resume(tmp_path, monkeypatch):
    import io

    from tsc.people import AnswerError, AnswersInterrupted, Terminal

    log = _answered(tmp_path, ["a", "b"], asks=2)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))  # a pipe that ends: the saved answers, then nothing
    person = _person(tmp_path)
    assert [_ask(person) for _ in range(2)] == ["a", "b"]
    with pytest.raises(AnswerError) as err:
        _ask(person)
    assert err.value.exit_code == 2
    assert str(err.value) == (f"the answers on stdin ran out (answer in a terminal, or give more lines); stopped at "
                              f"train, execution 0, step 2 (query 3): 2 answers saved in {log}; to resume, run the "
                              f"same command with hydra.run.dir={tmp_path}")

    def interrupted(self, screen, choices):
        raise KeyboardInterrupt

    monkeypatch.setattr(Terminal, "ask", interrupted)
    person = _person(tmp_path)
    _ask(person), _ask(person)
    with pytest.raises(AnswersInterrupted) as err:
        _ask(person)
    assert err.value.exit_code == 130 and isinstance(err.value, AnswerError)
    assert str(err.value).startswith("interrupted (Ctrl-C); stopped at train, execution 0, step 2 (query 3): 2 answers")
    (tmp_path / "new").mkdir()
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(AnswerError, match=r"empty.txt ran out of answers \(add lines\); stopped at train, execution 0, "
                                          r"step 0 \(query 1\): 0 answers saved"):
        _ask(_person(tmp_path / "new", tmp_path / "empty.txt"))
