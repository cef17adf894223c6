"""Launchers, resume after a kill, and the report, on tiny sweeps."""

import json
import subprocess
import sys
import time

import pytest
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT, TINY_OVERRIDES
from tsc.configstore import register_configs, short_dirname
from tsc.report import ReportError, report

register_configs()


def _sweep(*args, timeout=600, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "tsc.train", "-m", *args, "logger=none", "num_seeds=2"],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _jobs(folder):
    return {p.parent.name: json.loads(p.read_text()) for p in folder.glob("*/metrics.json")}


def _results(metrics):
    return {k: v for k, v in metrics.items() if k.startswith(("test/", "train/"))}


def test_presets_compose():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for name, n_jobs in (("table1", 48), ("table2", 7), ("figure3", 6)):
            cfg = compose(config_name="config", overrides=[f"+experiment={name}"], return_hydra_config=True)
            params = cfg.hydra.sweeper.params
            count = 1
            for value in params.values():
                count *= len(str(value).split(","))
            assert count == n_jobs, name
            assert cfg.hydra.launcher._target_.endswith("BatchedLauncher")
        for launcher in ("joblib", "submitit_local", "slurm"):  # a preset's launcher is a command-line switch
            cfg = compose(config_name="config", overrides=["+experiment=table1", f"hydra/launcher={launcher}"],
                          return_hydra_config=True)
            assert "BatchedLauncher" not in cfg.hydra.launcher._target_
        cfg = compose(config_name="config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
        assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
        assert {"partition", "timeout_min", "cpus_per_task"} <= set(cfg.hydra.launcher)


@pytest.mark.parametrize("launcher", ["joblib", "submitit_local", "tsc_batched"])
def test_tiny_sweep_with_each_launcher(tmp_path, launcher):
    extra = ["hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
    proc = _sweep("scenario=cases", "heuristic=none,always", f"hydra/launcher={launcher}",
                  f"hydra.sweep.dir={tmp_path}", *extra, *TINY_OVERRIDES)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = _jobs(tmp_path)
    assert len(jobs) == 2 and {m["config"]["heuristic"] for m in jobs.values()} == {"none", "always"}
    if launcher == "tsc_batched":  # its two batches, in two worker processes, say how far they are
        assert proc.stdout.count("epoch 2/2") == 2, proc.stdout[-3000:]


def test_the_batched_launcher_is_found_from_outside_the_checkout(tmp_path):
    # an editable install's hydra_plugins namespace lists nothing outside the checkout
    proc = _sweep("+experiment=table1", "scenario=cases", "oracle=teacher", "heuristic=none,always", "hydra.sweep.dir=out",
                  *TINY_OVERRIDES, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(_jobs(tmp_path / "out")) == 2


def test_batched_launcher_sends_its_batches_to_submitit(tmp_path):
    proc = _sweep("scenario=cases,strategy", "heuristic=none,always", "hydra/launcher=tsc_batched",
                  "hydra.launcher.executor=submitit_local", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path}",
                  *TINY_OVERRIDES)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(_jobs(tmp_path)) == 4
    submitted = [p for p in (tmp_path / ".submitit").rglob("*_result.pkl")]
    assert len(submitted) == 2, "one submitit job per batch"
    alone = _sweep("scenario=cases,strategy", "heuristic=none,always", f"hydra.sweep.dir={tmp_path}/alone",
                   *TINY_OVERRIDES)
    assert alone.returncode == 0
    batched, alone = _jobs(tmp_path), _jobs(tmp_path / "alone")
    assert sorted(batched) == sorted(alone)
    for name, metrics in batched.items():
        assert _results(metrics) == _results(alone[name]), name


def test_batched_jobs_equal_jobs_alone(tmp_path):
    args = ["scenario=strategy,cases", "heuristic=util,rl_test", "oracle=teacher,expert", *TINY_OVERRIDES]
    assert _sweep(*args, "hydra/launcher=tsc_batched", "hydra.launcher.n_jobs=1", f"hydra.sweep.dir={tmp_path}/b").returncode == 0
    assert _sweep(*args, f"hydra.sweep.dir={tmp_path}/a").returncode == 0
    batched, alone = _jobs(tmp_path / "b"), _jobs(tmp_path / "a")
    assert len(batched) == 8
    assert sorted(batched) == sorted(alone)  # same job folders
    for name in batched:  # the same stored config as Hydra's own launcher writes (hydra.yaml: tests/test_launcher.py)
        for stored in ("config.yaml", "overrides.yaml"):
            assert (tmp_path / "b" / name / ".hydra" / stored).read_text() == \
                (tmp_path / "a" / name / ".hydra" / stored).read_text(), (name, stored)
        assert json.loads((tmp_path / "b" / name / "metrics.json").read_text())["job"] == \
            json.loads((tmp_path / "a" / name / "metrics.json").read_text())["job"]
    for name, metrics in batched.items():
        twin = alone[name]
        assert metrics["time/batched_runs"] == 16 and twin["time/batched_runs"] == 2  # both use cases in one batch
        for key in ("test/failure_pct_per_seed", "train/queries_per_epoch_per_seed", "train/failure_pct_per_epoch"):
            assert metrics[key] == twin[key], (name, key)


@pytest.mark.parametrize("workers", [1, 2])
def test_scenario_files_without_a_name_are_named_by_their_file_in_a_batch(tmp_path, workers):
    configs = tmp_path / "configs" / "scenario"
    configs.mkdir(parents=True)
    for case in ("cases", "strategy"):
        text = (ROOT / "conf" / "scenario" / f"{case}.yaml").read_text()
        (configs / f"my{case}.yaml").write_text(text.replace(f"name: {case}\n", ""))
    proc = _sweep("--config-dir", str(tmp_path / "configs"), "scenario=mycases,mystrategy", "hydra/launcher=tsc_batched",
                  f"hydra.launcher.n_jobs={workers}", f"hydra.sweep.dir={tmp_path}/out", *TINY_OVERRIDES)
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = {folder.split("scenario=")[1].split(",")[0]: m["config"]["scenario"]
             for folder, m in _jobs(tmp_path / "out").items()}
    assert names == {"mycases": "mycases", "mystrategy": "mystrategy"}


def test_chdir_with_a_relative_output_dir_locks_the_folder_it_writes(tmp_path):
    """With hydra.job.chdir=true a relative output_dir is written in the run folder:
    that folder is the one claimed and locked, not one beside the command."""
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "hydra.job.chdir=true", "output_dir=rel_out",
                           f"hydra.run.dir={tmp_path}/run", "logger=none", "num_seeds=1", *TINY_OVERRIDES],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "run" / "rel_out" / "metrics.json").is_file()
    assert (tmp_path / "run" / "rel_out" / ".tsc.lock").is_file()
    assert not (tmp_path / "rel_out").exists()


def test_long_overrides_get_short_distinct_job_folders(tmp_path):
    """Bin edges on the command line make override names longer than a file name may be."""
    edges = "{x:[-0.4,-0.1,0.1,0.4],y:[0.2,0.5,0.9,1.3],vx:[-0.5,-0.15,0.15,0.5],vy:[-0.8,-0.4,-0.15,0.1],angle:[-0.3,-0.1,0.1,0.3]}"
    proc = _sweep("scenario=lunar", "heuristic=none,always_test", f"scenario.edges={edges}", "scenario.episode_steps=5",
                  "scenario.test_episodes=1", "schedule.epochs=1", f"hydra.sweep.dir={tmp_path}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = _jobs(tmp_path)
    assert len(jobs) == 2 and all(len(name) <= 130 for name in jobs)
    assert {m["config"]["heuristic"] for m in jobs.values()} == {"none", "always"}
    assert all(m["config"]["edges"]["x"] == [-0.4, -0.1, 0.1, 0.4] for m in jobs.values())
    assert short_dirname("a" * 300) != short_dirname("a" * 299 + "b") and short_dirname("short") == "short"
    names = {p.name for p in report(tmp_path)}  # the Lunar report: Table II as tables and as a plot
    assert {"table2.md", "table2.png"} <= names and "table1.md" not in names
    md = (tmp_path / "table2.md").read_text()
    assert "No Oracle" in md and "Always Train+Test" in md and "Total reward" in md
    assert (tmp_path / "table2.png").stat().st_size > 10_000


def test_resume_after_a_kill_skips_complete_jobs(tmp_path):
    # the Python engine, so that the long job is still training when the sweep is killed
    args = ["scenario=cases", "heuristic=none", "schedule.epochs=1,4", f"hydra.sweep.dir={tmp_path}",
            "schedule.max_length=19", "schedule.test_executions=3", "schedule.test_steps=10", "learner.engine=forward"]
    proc = subprocess.Popen([sys.executable, "-m", "tsc.train", "-m", *args, "logger=none", "num_seeds=2"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while not _jobs(tmp_path) and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)  # the second job is now training
    proc.kill()
    proc.wait()
    first = _jobs(tmp_path)
    assert len(first) == 1, "expected the short job finished and the long one killed halfway"
    (name,) = first
    stamp = (tmp_path / name / "metrics.json").stat().st_mtime_ns
    again = _sweep(*args, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "skipping" in again.stdout
    assert (tmp_path / name / "metrics.json").stat().st_mtime_ns == stamp
    assert len(_jobs(tmp_path)) == 2


def test_report_on_a_tiny_sweep(tmp_path):
    proc = _sweep("scenario=cases,combination_lock", "oracle=teacher,expert", "heuristic=none,util_test,rl",
                  "hydra/launcher=tsc_batched", f"hydra.sweep.dir={tmp_path}", *TINY_OVERRIDES)
    assert proc.returncode == 0, proc.stderr[-2000:]
    written = report(tmp_path)
    names = {p.name for p in written}
    assert {"table1.md", "table1.csv", "table1.tex", "table1_stuck.md", "figure3.png", "ours_vs_paper.md"} <= names
    md = (tmp_path / "table1.md").read_text()
    for row in ("cases/teacher", "cases/expert", "combination_lock/teacher", "combination_lock/expert"):
        assert row in md
    assert "No Oracle" in md and "Util Train+Test" in md and "RL Train" in md  # columns say what ran
    versus = (tmp_path / "ours_vs_paper.md").read_text()
    assert "/ 98.3 ± 0.44 (" in versus  # the paper's value and spread beside ours, inside or outside ours
    jobs = {(m["config"]["scenario"], m["config"]["oracle"], m["config"]["heuristic"]): m for m in _jobs(tmp_path).values()}
    lock = jobs[("combination_lock", "teacher", "none")]["test/failure_pct_per_seed"]
    stuck = sum(f > 50 for f in lock)
    assert f"{stuck}/2 (" in (tmp_path / "table1_stuck.md").read_text()
    assert (tmp_path / "figure3.png").stat().st_size > 10_000


def test_report_errors(tmp_path):
    with pytest.raises(ReportError, match="no runs"):
        report(tmp_path)
    for i, epochs in enumerate((2, 3)):
        job = tmp_path / f"job{i}"
        job.mkdir()
        metrics = {"test/failure_pct": 1.0, "test/failure_pct_std": 0.0, "test/failure_pct_per_seed": [1.0],
                   "test/queries_per_execution": 0.0, "train/queries_per_epoch_per_seed": [[0.0]],
                   "config": {"scenario": "cases", "oracle": "teacher", "heuristic": "none", "at_test": False,
                              "num_seeds": 1, "schedule": {"epochs": epochs}}}
        (job / "metrics.json").write_text(json.dumps(metrics))
    with pytest.raises(ReportError, match="different schedules"):
        report(tmp_path)
    for job, heuristic in (("job0", "always"), ("job1", "none")):  # asked at every test step: its training is unused
        metrics = json.loads((tmp_path / job / "metrics.json").read_text())
        metrics["config"].update(heuristic=heuristic, at_test=job == "job0")
        (tmp_path / job / "metrics.json").write_text(json.dumps(metrics))
    report(tmp_path)
    assert "Always Train+Test" in (tmp_path / "table1.md").read_text()
    proc = subprocess.run([sys.executable, "-m", "tsc.report", str(tmp_path / "nowhere")], capture_output=True, text=True)
    assert proc.returncode == 2 and "is not a folder" in proc.stderr


def test_batches_are_balanced_by_work():
    """The batched launcher splits groups while a split shortens the busiest worker's
    share: 4 long jobs and 2 short ones (+experiment=highway_learned's shape) on 2
    workers end with each worker holding half the work."""
    from hydra_plugins.tsc_launcher.batched_launcher import _makespan, _split

    def work(group):
        return sum(w for _, w in group)

    long, short = [(i, 10) for i in range(4)], [(4, 3), (5, 3)]
    batches = _split([long, short], 2, work)
    assert sorted(sum(batches, [])) == long + short and _makespan(batches, 2, work) == 23
    assert [work(b) for b in batches] == sorted((work(b) for b in batches), reverse=True)  # largest first
    assert _split([[(0, 5), (1, 5)]], 2, work) == [[(0, 5)], [(1, 5)]]  # a batch per worker
    assert _split([[(0, 5), (1, 5)]], 1, work) == [[(0, 5), (1, 5)]]  # one worker: one batch
    assert _split([[(0, 9)], [(1, 1)]], 2, work) == [[(0, 9)], [(1, 1)]]  # a single job is never split
    table1 = [[(i, 1) for i in range(48)]]  # one group of equal jobs: two halves, no more
    assert [len(b) for b in _split(table1, 2, work)] == [24, 24]


def test_a_job_that_does_not_learn_weighs_less_and_table1_splits_even():
    """work_of counts the learner's backward sweeps of the runs that learn: a Random
    job (its runs do not learn) costs its steps only, about half a learning job in Table
    I (measured 0.63 s against 1.12-1.20 s); Table I's 48 jobs then split into two
    batches of equal work, the six Random jobs three and three."""
    import tsc
    from hydra_plugins.tsc_launcher.batched_launcher import _split
    from tsc.experiment import to_config, work_of

    def cost(scenario, heuristic, *overrides):
        return work_of(to_config(tsc.make_config(scenario, heuristic=heuristic, overrides=list(overrides))))

    learning, random = cost("strategy", "none"), cost("strategy", "random")
    assert 0.4 < random / learning < 0.6
    assert cost("strategy", "always") == learning  # the gate's queries do not change the estimate
    # truncated gradients sweep one step back: less than the history's sweeps, more than no learning
    assert random < cost("strategy", "none", "learner.grad_mode=truncated") < learning
    assert cost("strategy", "none", "num_seeds=10") == 2 * learning

    heuristics = ["none", "random", "always", "always_test", "entropy_test", "util_test", "rl", "rl_test"]
    jobs = [(h, cost(s, h)) for s in ("cases", "strategy", "combination_lock") for _ in ("teacher", "expert")
            for h in heuristics]
    batches = _split([jobs], 2, lambda group: sum(w for _, w in group))
    assert [sum(w for _, w in b) for b in batches] == [sum(w for _, w in jobs) / 2] * 2
    assert [sum(h == "random" for h, _ in b) for b in batches] == [3, 3]
