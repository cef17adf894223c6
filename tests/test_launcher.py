"""The batched launcher as a Hydra plugin: each job's config as Hydra composes it,
Hydra's own launcher test suites, and any other app's jobs run one at a time."""

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import run_job
from hydra.test_utils.launcher_common_tests import IntegrationTestSuite, LauncherTestSuite
from hydra.types import HydraContext, RunMode
from hydra.version import VersionBase
from hydra._internal.callbacks import Callbacks

from hydra_plugins.tsc_launcher._jobs import Job, Planner
from hydra_plugins.tsc_launcher.batched_launcher import _train_config
from tests.conftest import ROOT, TINY_OVERRIDES
from tsc.configstore import register_configs
from tsc.experiment import job_of

register_configs()


def _sweep_jobs(params: dict[str, str], fixed: list[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of ``params`` and the fixed overrides."""
    values = [[f"{k}={v}" for v in vs.split(",")] for k, vs in params.items()]
    return [list(job) + fixed for job in itertools.product(*values)]


SWEEPS = {
    # groups and a value of a group's node together (heuristic, heuristic.beta), a top-level value, a preset
    "preset": ({"heuristic": "util,entropy", "heuristic.beta": "0.5,0.9", "num_seeds": "1,2"},
               ["+experiment=table1", "scenario=cases"], "{tmp}"),
    # tsc's default subfolders (the job's number), ${now:} in the sweep folder
    "default folders": ({"scenario": "cases,strategy", "oracle": "teacher,expert"}, ["schedule.epochs=3"],
                        "{tmp}/${{now:%H-%M-%S}}"),
    # an option in the _global_ package: each job composed alone
    "global option": ({"+highway_learned": "none,util"}, ["+experiment=highway_learned"], "{tmp}"),
}


@pytest.mark.usefixtures("hydra_restore_singletons")
@pytest.mark.parametrize("sweep", SWEEPS)
def test_each_jobs_config_is_what_hydra_composes(tmp_path, sweep):
    """Every job's stored files (.hydra/config.yaml, hydra.yaml, overrides.yaml), folder,
    TrainConfig and metrics.json's job, from the launcher's plan, against Hydra's own
    composition (load_sweep_config) and run_job of the same job."""
    params, fixed, folder = SWEEPS[sweep]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), job_name="train", version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        master = loader.load_configuration(config_name="config", run_mode=RunMode.MULTIRUN,
                                           overrides=[*fixed, f"hydra.sweep.dir={folder.format(tmp=tmp_path)}"])
        HydraConfig.instance().set_config(master)
        str(master.hydra.sweep.dir)  # as the sweeper does first: ${now:} is fixed for the sweep
        jobs = [Job(i, o) for i, o in enumerate(_sweep_jobs(params, fixed))]
        planner = Planner(loader, master, _train_config)
        planner.plan(jobs)
        alone = [job for job in jobs if planner.bases[job.base].config is not None]
        assert len(alone) == (len(jobs) if sweep == "global option" else 0)
        context = HydraContext(config_loader=loader, callbacks=Callbacks(master))  # tsc.preflight writes .hydra/
        for job in jobs:
            assert job.error is None, job.error
            config = loader.load_sweep_config(master, job.overrides)
            config.hydra.job.id = config.hydra.job.num = job.idx
            ret = run_job(hydra_context=context, task_function=lambda cfg: None, config=config,
                          job_dir_key="hydra.sweep.dir", job_subdir_key="hydra.sweep.subdir", configure_logging=False)
            written = Path(ret.hydra_cfg.hydra.runtime.output_dir)
            assert written.is_relative_to(tmp_path) and Path(job.output_dir).resolve() == written
            base = planner.bases[job.base]
            base.set_job(job)
            hydras = {name: (written / ".hydra" / name).read_text() for name in ("config.yaml", "hydra.yaml", "overrides.yaml")}
            assert base.files(job) == hydras, job.overrides
            theirs = _train_config(ret.cfg, dict(ret.hydra_cfg.hydra.runtime.choices))
            assert job.cfg == theirs and job_of(job.cfg) == job_of(theirs)


# Hydra's own launcher suites, as its launcher plugins run them: any app (here Hydra's
# test apps, which know nothing of tsc) chooses hydra/launcher=tsc_batched, and its jobs
# run one at a time as the basic launcher runs them.
@pytest.fixture
def hydras_defaults():
    """Hydra's suites expect a fresh process's version base (their apps name none);
    tsc's own tests set 1.3 in this process (``@hydra.main(version_base="1.3")`` sets it
    when ``tsc.train`` is imported), restored after."""
    from hydra.core.singleton import Singleton

    before = Singleton._instances.pop(VersionBase, None)  # VersionBase() alone would return it: a singleton
    yield
    if before is not None:
        VersionBase.set_instance(before)


@pytest.mark.usefixtures("hydras_defaults")
@pytest.mark.parametrize("launcher_name, overrides", [("tsc_batched", [])])
class TestBatchedLauncher(LauncherTestSuite):
    pass


@pytest.mark.usefixtures("hydras_defaults")
@pytest.mark.parametrize("task_launcher_cfg, extra_flags", [
    ({"defaults": [{"override hydra/launcher": "tsc_batched"}, {"override hydra/hydra_logging": "hydra_debug"},
                   {"override hydra/job_logging": "disabled"}]}, ["-m"])])
class TestBatchedLauncherIntegration(IntegrationTestSuite):
    pass


# -- a sweep's outcome: one line, an exit code ----------------------------------------------

def _train(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, "-m", "tsc.train", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _last_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def _metrics(folder: Path) -> list[Path]:
    return sorted(folder.glob("*/metrics.json"))


@pytest.mark.parametrize("launcher", ["basic", "joblib", "tsc_batched"])
def test_a_sweeps_failed_jobs_are_named_in_one_line(tmp_path, launcher):
    proc = _train("-m", "scenario=cases", "heuristic=util", "heuristic.beta=0.5,7", f"hydra/launcher={launcher}",
                  f"hydra.sweep.dir={tmp_path}", "num_seeds=1", *TINY_OVERRIDES)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and "Error executing job" not in proc.stderr, proc.stderr[-3000:]
    line = _last_line(proc.stderr)
    assert line.startswith("[tsc] 1 of 2 jobs failed: #1 (") and "heuristic.beta=7" in line, line
    assert line.endswith(": heuristic.beta=7.0 is outside [0, 1]"), line
    (done,) = _metrics(tmp_path)  # the good job wrote its results
    assert json.loads(done.read_text())["config"]["beta"] == 0.5


def test_a_batch_refuses_a_person_and_keeps_progress_off(tmp_path):
    """A person cannot answer inside a batch (their job fails alone); ``progress=false``
    silences the batches' progress lines; ``n_jobs`` above the cores is clamped; with
    ``hydra.job.chdir=true`` and a relative sweep folder each job still writes its own."""
    proc = _train("-m", "scenario=cases", "heuristic=util", "oracle=teacher,human", "heuristic.beta=0.5,0.7",
                  "progress=false", "hydra/launcher=tsc_batched", "hydra.launcher.n_jobs=100000",
                  "hydra.sweep.dir=sweep", "hydra.job.chdir=true", "num_seeds=1", *TINY_OVERRIDES, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    line = _last_line(proc.stderr)
    assert line.startswith("[tsc] 2 of 4 jobs failed: #2 (") and "; #3 (" in line, line
    assert line.count("a person answers one job at a time") == 2, line
    assert len(_metrics(tmp_path / "sweep")) == 2
    assert "epoch 2/2" not in proc.stdout + proc.stderr
    assert "hydra.launcher.n_jobs=100000: this machine has" in proc.stdout + proc.stderr


def _dup_keys(tmp_path: Path) -> list[str]:
    (tmp_path / "mine" / "scenario").mkdir(parents=True)
    (tmp_path / "mine" / "scenario" / "dup.yaml").write_text(
        (ROOT / "conf" / "scenario" / "cases.yaml").read_text().replace("name: cases\n", "name: a\nname: b\n"))
    return ["--config-dir", str(tmp_path / "mine"), "scenario=glob(du*)"]


@pytest.mark.parametrize("case, message", [
    ("a folder under /proc", "[tsc] cannot write the run folder /proc/tsc_sweep"),
    ("equal keys in a globbed scenario", "[tsc] scenario file "),  # every chosen file read first, the sweep refused
    ("no workers", "[tsc] hydra.launcher.n_jobs=0: give the number of batches to run at once"),
    ("one output_dir for every job", "[tsc] output_dir=elsewhere: a sweep writes each job into its own folder"),
])
def test_batched_sweep_errors_are_one_line(tmp_path, case, message):
    args = {"a folder under /proc": ["hydra.sweep.dir=/proc/tsc_sweep"],
            "equal keys in a globbed scenario": _dup_keys(tmp_path),
            "no workers": ["hydra.launcher.n_jobs=0"],
            "one output_dir for every job": ["output_dir=elsewhere"]}[case]
    proc = _train("-m", f"hydra.sweep.dir={tmp_path}/s", *args, "heuristic=none,always", "hydra/launcher=tsc_batched",
                  "num_seeds=1", *TINY_OVERRIDES, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert _last_line(proc.stderr).startswith(message), proc.stderr[-3000:]
    if case == "equal keys in a globbed scenario":
        assert "'name' is given twice" in proc.stderr
    assert not _metrics(tmp_path / "s")


# -- lost workers, a killed launcher ----------------------------------------------------------

SLOW = ["learner.engine=forward", "schedule.max_length=19", "schedule.repeats=4", "num_seeds=2"]  # seconds per epoch


def _batches(proc, count: int) -> dict[int, int]:
    """The worker pid of each job, from the launcher's lines, as the batches start."""
    workers: dict[int, int] = {}
    deadline = time.time() + 300
    while len(workers) < count and time.time() < deadline:
        line = proc.stdout.readline()
        match = re.search(r"batch \d+/\d+: \d+ jobs \(#(\d+)\), .* on worker (\d+)", line)
        if match:
            workers[int(match[1])] = int(match[2])
    return workers


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_lost_worker_loses_only_its_own_batch(tmp_path):
    """SIGKILL of the worker training one batch: the other batch still finishes and
    keeps its results, and the lost job is named."""
    proc = subprocess.Popen([sys.executable, "-m", "tsc.train", "-m", "scenario=cases", "heuristic=none",
                             "schedule.epochs=3,400", "hydra/launcher=tsc_batched", "hydra.launcher.n_jobs=2",
                             f"hydra.sweep.dir={tmp_path}", *SLOW, "schedule.test_executions=3",
                             "schedule.test_steps=10"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = _batches(proc, 2)
    os.kill(workers[1], signal.SIGKILL)  # the long job's, while the short one still trains
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1, stderr[-3000:]
    line = _last_line(stderr)
    assert line.startswith("[tsc] 1 of 2 jobs failed: #1 (") and f"lost: its worker process (pid {workers[1]}) ended, " \
        "killed by signal 9" in line, stderr[-3000:]
    (done,) = _metrics(tmp_path)
    assert json.loads(done.read_text())["config"]["schedule"]["epochs"] == 3


def test_workers_end_with_the_launcher_and_a_busy_folder_is_refused(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "tsc.train", "-m", "scenario=cases", "heuristic=none,always",
                             "schedule.epochs=400", "hydra/launcher=tsc_batched", "hydra.launcher.n_jobs=2",
                             f"hydra.sweep.dir={tmp_path}", *SLOW, *TINY_OVERRIDES[3:]],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        workers = _batches(proc, 2)
        assert len(workers) == 2
        second = _train("-m", "scenario=cases", "heuristic=none,always", "hydra/launcher=tsc_batched",
                        f"hydra.sweep.dir={tmp_path}", *TINY_OVERRIDES)
        assert second.returncode == 2 and "Traceback" not in second.stderr, second.stderr[-3000:]
        assert _last_line(second.stderr) == f"[tsc] another tsc run is writing into {tmp_path}: wait for it, " \
            "or use another folder"
    finally:
        proc.kill()
        proc.wait()
    deadline = time.time() + 30
    while any(map(_alive, workers.values())) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(map(_alive, workers.values())), "the workers outlived their launcher"
