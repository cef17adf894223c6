"""Every entry point (train, evaluate, report, play) on every hostile file of the
shared hostile folder (``tests/hostile.py``, built once by the ``hostile_folder``
fixture): each ends in time, with exit status 0 or one line and a non-zero status,
never a traceback; a refusal writes nothing; no file outside the run folder changes,
no module a run folder names is imported, nothing an interpolation would read is said.
The entry points run in this process (``main(argv)``, Hydra's command line for train)."""

import signal
from contextlib import contextmanager

import pytest

from tests import hostile
from tests.hostile import CASES, ENTRY_POINTS, MARKER, SECRET


class Hung(BaseException):
    """An entry point that did not end in time (a BaseException: no boundary takes it for a fault)."""


@contextmanager
def deadline(seconds: int):
    def hung(signum, frame):
        raise Hung(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def listing(folder):
    """Every path below ``folder`` (links not followed) with its modification time and size."""
    return {str(p.relative_to(folder)): (p.lstat().st_mtime_ns, p.lstat().st_size) for p in sorted(folder.rglob("*"))}


def run_entry(entry: str, args: list[str]) -> int:
    if entry == "train":
        return hostile.train_in_process(args)
    from tsc import evaluate, play, report

    try:
        return {"evaluate": evaluate, "report": report, "play": play}[entry].main(args)
    except SystemExit as stop:
        return stop.code


@pytest.mark.parametrize("entry", ENTRY_POINTS)
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_every_entry_point_on_every_hostile_file(hostile_folder, tmp_path, capsys, monkeypatch, case, entry):
    folder = tmp_path / case.name
    hostile.clone(hostile_folder / "cases" / case.name, folder)
    outside = hostile_folder / "outside"
    monkeypatch.syspath_prepend(str(hostile_folder / "modules"))  # importable, as the current folder is to python -m
    monkeypatch.setenv("TSC_SECRET", SECRET)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.chdir(tmp_path)
    before, outside_before = listing(folder), listing(outside)
    capsys.readouterr()
    with deadline(120):
        code = run_entry(entry, hostile.arguments(case, entry, folder))
    captured = capsys.readouterr()
    out = captured.out + captured.err
    lines = out.strip().splitlines()
    assert "Traceback" not in out, out
    if entry in case.refused:
        assert code != 0 and len(lines) == 1 and case.refused[entry] in lines[0], out
    elif entry in case.ok:
        assert code == 0, out
    else:
        assert code == 0 or len(lines) == 1, out
    if code != 0:
        assert listing(folder) == before, "a refusal wrote into the run folder"
    imported = (outside / MARKER).exists()
    (outside / MARKER).unlink(missing_ok=True)  # the other cases start clean
    assert not imported, "a module the run folder names was imported"
    assert listing(outside) == outside_before, "a write escaped the run folder"
    assert all(word not in out for word in case.unsaid), out
