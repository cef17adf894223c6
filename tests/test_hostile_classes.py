"""The classes of issue #29, each closed at one boundary, checked where the hostile
folder (``test_hostile_entry_points.py``) does not say enough: what ``tsc.files``
does with links, FIFOs and a full disk; what a report makes of a stored name; the YAML
guard on every path Hydra reads by; Ctrl-C; the unclear messages; a learner module in
a config folder; the docs' fixes."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.conftest import ROOT, TINY_OVERRIDES
from tests.hostile import BASES, CASES_YAML, bomb, train_in_process
from tests.test_hostile_entry_points import deadline, listing
from tests.test_hostile_files import GOOD_JOB
from tsc import files
from tsc.files import FileError


def one_line(capsys) -> str:
    captured = capsys.readouterr()
    out = (captured.out + captured.err).strip()
    assert "Traceback" not in out, out
    assert len(out.splitlines()) == 1, out
    return out


def fail_writes_to(monkeypatch, name: str, after: int = 0) -> None:
    """The disk is full for the file ``name`` (or its temporary file): ``os.write``
    and ``os.fsync`` on it fail with ENOSPC once ``after`` bytes are written."""
    written = {"bytes": 0}
    real_write, real_fsync = os.write, os.fsync

    def target(fd) -> bool:
        try:
            return Path(os.readlink(f"/proc/self/fd/{fd}")).name.lstrip(".").startswith(name)
        except OSError:
            return False

    def write(fd, data):
        if target(fd):
            room = max(after - written["bytes"], 0)
            if room == 0:
                raise OSError(errno.ENOSPC, "No space left on device")
            data = bytes(data)[:room]
            written["bytes"] += len(data)
        return real_write(fd, data)

    def fsync(fd):
        if target(fd):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(os, "write", write)
    monkeypatch.setattr(os, "fsync", fsync)


# --- no write follows a link, no file is left half-written (items 3, 4, 9) ----------

def test_a_write_never_follows_a_link_nor_replaces_what_is_not_a_file(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("victim\n")
    (tmp_path / "link").symlink_to(victim)
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "folder").mkdir()
    for name, what in (("link", "a symbolic link"), ("fifo", "a FIFO"), ("folder", "a folder")):
        with pytest.raises(FileError, match=f"{name} is {what}: tsc writes only regular files"):
            files.write_atomic(tmp_path / name, "new\n")
        with deadline(10), pytest.raises(FileError, match=f"{name} is {what}, not a regular file"):
            files.append_record(tmp_path / name, "new\n")
    assert victim.read_text() == "victim\n"
    with pytest.raises(FileError, match=r"(link is a symbolic link|fifo is a FIFO): tsc writes into no folder that"):
        files.check_folder(tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "run")
    files.check_folder(tmp_path / "alias")  # the folder named may be a link; what is inside it may not


def test_a_full_disk_leaves_the_file_as_it_was_and_says_so_in_one_line(tmp_path, monkeypatch):
    path = tmp_path / "table1.md"
    path.write_text("the old table\n")
    fail_writes_to(monkeypatch, "table1.md")
    with pytest.raises(FileError) as err:
        files.write_atomic(path, "a new table\n" * 1000)
    assert str(err.value) == f"cannot write {path}: the disk is full; free some space and run again"
    assert path.read_text() == "the old table\n" and [p.name for p in tmp_path.iterdir()] == ["table1.md"]


def test_an_append_on_a_full_disk_leaves_no_torn_record(tmp_path, monkeypatch):
    log = tmp_path / "answers.jsonl"
    files.append_record(log, '{"answer": "a"}\n')
    fail_writes_to(monkeypatch, "answers.jsonl", after=5)  # the next record gets 5 bytes in, then the disk is full
    with pytest.raises(FileError, match="cannot append to .*answers.jsonl: the disk is full"):
        files.append_record(log, '{"answer": "b"}\n' * 1000)
    assert log.read_text() == '{"answer": "a"}\n'


def test_a_person_s_answer_on_a_full_disk_stops_the_run_in_one_line_and_whole(tmp_path, monkeypatch):
    from tests.test_hostile_files import asked_once, person
    from tsc.core import AnswerError

    given = tmp_path / "given.txt"
    given.write_text("a\na\n")
    oracle = person(tmp_path, given)
    asked_once(oracle)
    before = (tmp_path / "answers.jsonl").read_text()
    fail_writes_to(monkeypatch, "answers.jsonl", after=3)
    with pytest.raises(AnswerError, match="the disk is full; .*to resume, run the same command"):
        asked_once(oracle)
    assert (tmp_path / "answers.jsonl").read_text() == before


def test_a_checkpoint_and_a_report_on_a_full_disk_are_one_line_and_no_file(tmp_path, monkeypatch, capsys):
    from tsc import checkpoint, report

    fail_writes_to(monkeypatch, "checkpoint.pt")
    with pytest.raises(FileError, match="the disk is full"):
        checkpoint.save(tmp_path / "checkpoint.pt", {"learner": {"w": torch.zeros(1, 3)}}, {}, "cases", None, [])
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "sweep" / "0").mkdir(parents=True)
    (tmp_path / "sweep" / "0" / "metrics.json").write_text(json.dumps(GOOD_JOB))
    fail_writes_to(monkeypatch, "table1.md")
    assert report.main([str(tmp_path / "sweep")]) == 2
    assert "table1.md: the disk is full" in one_line(capsys)
    assert not (tmp_path / "sweep" / "table1.md").exists()


def test_hydra_s_own_files_on_a_full_disk_stop_the_run_in_one_line(tmp_path, monkeypatch, capsys):
    fail_writes_to(monkeypatch, "config.yaml")
    code = train_in_process([*BASES["automata"], f"hydra.run.dir={tmp_path / 'run'}"])
    assert code == 2
    assert one_line(capsys) == (f"[tsc] cannot write {tmp_path / 'run' / '.hydra' / 'config.yaml'}: the disk is full; "
                                "free some space and run again")
    assert not (tmp_path / "run" / ".hydra" / "config.yaml").exists()


@pytest.fixture
def full_tmpfs(tmp_path):
    """A 1 MiB tmpfs with 64 KiB free (where the machine lets this process mount one)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (the simulated full disks above still run)")
    try:
        (mount / "filler").write_bytes(b"x" * (1024 * 1024 - 65536))  # room for .hydra/ and the log, not a checkpoint
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_real_full_disk_gives_one_line_and_no_torn_file(full_tmpfs, tmp_path):
    run = [sys.executable, "-m", "tsc.train", *BASES["lunar"], "checkpoint=true"]
    proc = subprocess.run([*run, f"hydra.run.dir={full_tmpfs / 'run'}"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    out = (proc.stdout + proc.stderr).strip().splitlines()
    assert proc.returncode == 2 and len(out) == 1 and "checkpoint.pt: the disk is full" in out[0], out
    assert not (full_tmpfs / "run" / "checkpoint.pt").exists() and not (full_tmpfs / "run" / "metrics.json").exists()


# --- every string from a stored file that goes into a report is escaped (item 3) ------

def test_a_stored_name_cannot_start_a_line_or_break_a_table_in_a_report(tmp_path):
    from tsc.report import report

    names = {"scenario": "x\n| injected | line |", "oracle": "<script>alert(1)</script>", "heuristic": "util"}
    (tmp_path / "0").mkdir()
    (tmp_path / "0" / "metrics.json").write_text(json.dumps({**GOOD_JOB, "config": {**GOOD_JOB["config"], **names}}))
    report(tmp_path)
    for name in ("table1.md", "table1_stuck.md", "table1.csv", "table1.tex", "jobs.csv", "ours_vs_paper.md"):
        text = (tmp_path / name).read_text()
        assert not any(line.startswith("| injected") for line in text.splitlines()), name
        assert "<script>" not in text or not name.endswith(".md"), name  # markup only where it is read as markup
    md = (tmp_path / "table1.md").read_text().splitlines()
    assert len(md) == 3 and len({line.count("|") - line.count("\\|") for line in md}) == 1, md
    assert "x\\\\n\\| injected \\| line \\|/&lt;script&gt;" in md[2]


def test_a_stored_name_is_drawn_as_it_is_not_as_math(tmp_path):
    from tsc.report import report

    job = {**GOOD_JOB, "test/total_reward": 1.0, "test/total_reward_std": 0.0, "test/total_reward_per_seed": [1.0],
           "config": {**GOOD_JOB["config"], "kind": "lunar", "scenario": "lunar", "heuristic": "$\\frac{$"}}
    (tmp_path / "0").mkdir()
    (tmp_path / "0" / "metrics.json").write_text(json.dumps(job))
    assert tmp_path / "table2.png" in report(tmp_path)


# --- the YAML guard is in the one loader every path uses (items 5, 7) ---------------

@pytest.fixture
def hostile_conf(tmp_path):
    conf = tmp_path / "mine"
    for group in ("scenario", "oracle", "experiment"):
        (conf / group).mkdir(parents=True)
        (conf / group / "bomb.yaml").write_text(bomb())
    (conf / "scenario" / "mine.yaml").write_text(CASES_YAML.replace("name: cases", "name: mine"))
    return conf


@pytest.mark.parametrize("choice", ["scenario= bomb", "scenario=glob(bo*)", "scenario=choice(bomb,mine)",
                                    "oracle=bomb", "+experiment=bomb"])
@pytest.mark.parametrize("search", ["--config-dir", "quoted"])
def test_the_yaml_guard_holds_on_every_path_and_a_sweep_writes_nothing(hostile_conf, tmp_path, capsys, choice, search):
    where = ["--config-dir", str(hostile_conf)] if search == "--config-dir" else [
        f"hydra.searchpath=['file://{hostile_conf}']"]
    before = listing(tmp_path)
    with deadline(60):
        code = train_in_process(["-m", *where, choice, f"hydra.sweep.dir={tmp_path / 'sweep'}", *TINY_OVERRIDES])
    assert code == 2 and "bomb.yaml': its aliases (*name) expand to more than 1,000,000 values" in one_line(capsys)
    assert listing(tmp_path) == before


def test_a_checkpoint_s_config_folders_are_never_read(hostile_folder, tmp_path, capsys):
    from tests.hostile import clone
    from tsc import evaluate

    clone(hostile_folder / "cases" / "stored_config_dir_bomb", tmp_path / "run")
    reads = []
    original = files.read_bytes
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(files, "read_bytes", lambda path: reads.append(str(path)) or original(path))
        with deadline(60):
            assert evaluate.main([str(tmp_path / "run")]) == 0
    assert reads and not [path for path in reads if path.startswith(str(hostile_folder))]


def test_only_the_chosen_scenario_file_of_a_config_folder_is_read(hostile_conf, tmp_path, monkeypatch):
    from tsc import scenarios

    (hostile_conf / "scenario" / "big.yaml").write_text("actions: [" + ", ".join(["a"] * 1_000_000) + "]\n")
    (hostile_conf / "scenario" / "object.yaml").write_text("a: !!python/object/apply:os.system [touch marker]\n")
    os.mkfifo(hostile_conf / "scenario" / "fifo.yaml")
    read = []
    original = scenarios.read_text
    monkeypatch.setattr(scenarios, "read_text", lambda path: read.append(Path(path).name) or original(path))
    with deadline(60):
        assert train_in_process(["--config-dir", str(hostile_conf), "scenario=mine", "num_seeds=1", "progress=false",
                                 f"hydra.run.dir={tmp_path / 'run'}", *TINY_OVERRIDES]) == 0
    assert "mine.yaml" in read and not {"big.yaml", "object.yaml", "fifo.yaml", "bomb.yaml"} & set(read)


# --- one error boundary per entry point: Ctrl-C, odd messages (items 12, 18, 21, 22) --

def _as_from_a_terminal() -> None:
    """Ctrl-C's default disposition in the child: a process inherits an ignored SIGINT
    (a test's in-process launcher worker may have left it so in this pytest worker), and
    Python then never turns it into KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_in_a_training_run_is_one_line_and_exit_130(tmp_path):
    inherited = signal.getsignal(signal.SIGINT)
    proc = subprocess.Popen([sys.executable, "-m", "tsc.train", "scenario=cases", "loop=general", "num_seeds=1",
                             "schedule.epochs=10000000", "progress=false", f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_as_from_a_terminal,
                            env=dict(os.environ, PYTHONFAULTHANDLER="1"))  # SIGABRT: every thread's stack to stderr
    started = time.monotonic()
    while not (tmp_path / "run" / ".hydra" / "config.yaml").exists() and time.monotonic() - started < 120:
        time.sleep(0.1)  # .hydra/ is written just before the training starts
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)  # where it is, from the fault handler
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        pytest.fail(f"the run went on after Ctrl-C (this test's process had SIGINT as {inherited}): {err[-4000:]}")
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "[tsc] interrupted (Ctrl-C)", err[-2000:]
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_a_person_s_test_with_no_answers_on_stdin_ends_in_one_line(hostile_folder, monkeypatch, capsys):
    import io

    from tsc import evaluate

    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    code = evaluate.main([str(hostile_folder / "base" / "automata"), "oracle=human", "heuristic.at_test=true",
                          "heuristic.budget=1", "--name", "person"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("tsc.evaluate: the answers on stdin ran out")


def test_play_refuses_a_key_it_does_not_read_before_it_flies(hostile_folder, tmp_path, monkeypatch, capsys):
    from tsc import play

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    (tmp_path / "keys.txt").write_text("up\n\nup jump\n")
    before = listing(hostile_folder / "base" / "lunar")
    assert play.main([str(hostile_folder / "base" / "lunar"), "--keys", str(tmp_path / "keys.txt")]) == 2
    assert one_line(capsys) == (f"tsc.play: --keys {tmp_path / 'keys.txt'}, line 3: 'jump' is not a key tsc.play reads; "
                                "use up, w, left, a, right, d (or none: a blank line)")
    assert listing(hostile_folder / "base" / "lunar") == before


@pytest.mark.parametrize("entry, args, said", [
    ("report", ["{run}", "--config-dir", "/nonexistent"], "tsc.report: --config-dir /nonexistent: no such folder"),
    ("report", ["{run}", "--out", "{run}/metrics.json"], "metrics.json is a file, not a folder: name a folder"),
    ("evaluate", ["{run}", "--config-dir", "/nonexistent"], "tsc.evaluate: --config-dir /nonexistent: no such folder"),
])
def test_a_folder_that_is_not_one_is_one_line(hostile_folder, tmp_path, capsys, entry, args, said):
    from tests.hostile import clone
    from tsc import evaluate, report

    clone(hostile_folder / "base" / "automata", tmp_path / "run")
    before = listing(tmp_path)
    assert {"report": report, "evaluate": evaluate}[entry].main([a.replace("{run}", str(tmp_path / "run"))
                                                                 for a in args]) == 2
    assert said in one_line(capsys)
    assert listing(tmp_path) == before


@pytest.mark.parametrize("entry", ["evaluate", "report", "play"])
def test_a_read_only_folder_is_one_line(hostile_folder, tmp_path, monkeypatch, capsys, entry):
    from tests.hostile import clone
    from tsc import evaluate, play, report

    clone(hostile_folder / "base" / "lunar", tmp_path / "run")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(files.tempfile, "mkstemp", read_only)  # as root, a chmod would not stop a write
    monkeypatch.setattr(files.Path, "mkdir", read_only)
    args = {"evaluate": [], "report": [], "play": ["--pilot", "heuristic", "--max-steps", "2"]}[entry]
    code = {"evaluate": evaluate, "report": report, "play": play}[entry].main([str(tmp_path / "run"), *args])
    assert code == 2 and "the file system is read-only; choose a folder you can write" in one_line(capsys)


@pytest.mark.parametrize("answers, said", [("/dev/zero", "it is a character device, not a regular file"),
                                           ("fifo", "it is a FIFO, not a regular file"),
                                           ("folder", "it is a folder, not a regular file")])
def test_an_answers_setting_that_names_no_file_says_what_it_names(tmp_path, capsys, answers, said):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "folder").mkdir()
    path = answers if answers.startswith("/") else str(tmp_path / answers)
    code = train_in_process(["scenario=combination_lock", "oracle=human", "heuristic=util", f"oracle.answers={path}",
                             f"hydra.run.dir={tmp_path / 'run'}", *TINY_OVERRIDES])
    assert code == 2 and one_line(capsys) == f"[tsc] oracle.answers={path}: {said}; name a file of answers, one per line"


def test_a_huge_bad_answer_is_not_echoed_in_full(tmp_path, capsys):
    from tests.test_hostile_files import asked_once, person

    (tmp_path / "given.txt").write_text("x" * 20_000_000 + "\na\n")
    asked_once(person(tmp_path, tmp_path / "given.txt"))
    err = capsys.readouterr().err
    assert "'xxxxx" in err and "(20,000,002 characters)" in err and len(err) < 1000


def test_a_non_ascii_value_is_one_line_saying_to_quote_it(tmp_path, capsys):
    assert train_in_process(["oracle.name=é", f"hydra.run.dir={tmp_path / 'run'}"]) == 2
    assert one_line(capsys) == ("[tsc] cannot read the override 'oracle.name=é': Hydra reads an unquoted value of "
                                "letters, digits and -_./: only; quote any other value (key='value')")


def test_an_answers_log_that_is_a_fifo_is_refused_without_blocking(tmp_path):
    from tests.test_hostile_files import asked_once, person
    from tsc.core import AnswerError

    os.mkfifo(tmp_path / "answers.jsonl")
    with deadline(10), pytest.raises(AnswerError, match="answers.jsonl is a FIFO, not a regular file"):
        asked_once(person(tmp_path))


# --- a config folder's scenario with a built-in's name; learner modules (items 20, 24) -

def test_a_config_folder_file_with_a_built_in_s_name_is_refused(tmp_path, capsys):
    (tmp_path / "mine" / "scenario").mkdir(parents=True)
    (tmp_path / "mine" / "scenario" / "cases.yaml").write_text(CASES_YAML.replace("e5: {a: e3}", "e5: {a: e3, b: e1}"))
    assert train_in_process(["--config-dir", str(tmp_path / "mine"), "scenario=cases",
                             f"hydra.run.dir={tmp_path / 'run'}", *TINY_OVERRIDES]) == 2
    assert one_line(capsys) == (f"[tsc] {tmp_path / 'mine' / 'scenario' / 'cases.yaml'} has the name of tsc's own "
                                "scenario 'cases', which Hydra would choose instead of yours: rename your file (and "
                                "scenario=cases with it)")


def test_a_learner_module_in_a_config_folder_trains_and_evaluates_with_options_anywhere(tmp_path, capsys):
    from tsc import evaluate

    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "tinygru.py").write_text((ROOT / "tests" / "toy_learner.py").read_text().replace(
        "tests.toy_learner", "tinygru"))
    run = tmp_path / "run"
    assert train_in_process(["--config-dir", str(tmp_path / "mine"), "learner=tinygru", "scenario=cases", "num_seeds=1",
                             "progress=false", f"hydra.run.dir={run}", *TINY_OVERRIDES]) == 0, capsys.readouterr()
    trained = json.loads((run / "metrics.json").read_text())["test/failure_pct_per_seed"]
    capsys.readouterr()
    assert evaluate.main([str(run), "--name", "again", "learner=tinygru", "--config-dir", str(tmp_path / "mine")]) == 0
    assert json.loads((run / "evaluation_again.json").read_text())["test/failure_pct_per_seed"] == trained


# --- the docs (item 26) and a custom domain's comparison with the paper --------------

def test_the_docs_name_the_sweep_folder_and_define_the_adversary():
    domains = (ROOT / "docs" / "domains.md").read_text()
    assert "python -m tsc.report outputs/multirun/<time>" in domains and "report multirun/" not in domains
    assert "the actions the teacher does not give" in domains


def test_ours_vs_paper_of_a_domain_of_one_s_own_compares_nothing(tmp_path):
    from tsc.report import report

    job = {**GOOD_JOB, "config": {**GOOD_JOB["config"], "kind": "tests.toy_domain", "scenario": "pattern"}}
    (tmp_path / "0").mkdir()
    (tmp_path / "0" / "metrics.json").write_text(json.dumps(job))
    report(tmp_path, trusted=["tests.toy_domain"])
    versus = (tmp_path / "ours_vs_paper.md").read_text()
    assert "nothing to compare with" in versus and "Columns are the paper's" not in versus


@pytest.mark.parametrize("job_log", ["tsc", "stdout", "disabled"])
def test_train_log_is_tsc_s_whole_lines_and_hydra_s_other_job_logs_still_run(tmp_path, job_log):
    run = tmp_path / "run"
    assert train_in_process([f"hydra/job_logging={job_log}", *BASES["automata"], f"hydra.run.dir={run}"]) == 0
    if job_log == "tsc":
        lines = (run / "train.log").read_text().splitlines()
        assert lines and all(line.startswith("[") and "][tsc][INFO] - [tsc] " in line for line in lines), lines
    else:
        assert not (run / "train.log").exists()
