"""The real entry point in a subprocess, with a tiny schedule."""

import json
import subprocess
import sys

from tests.conftest import ROOT, TINY_OVERRIDES


def _train(*args, cwd):
    return subprocess.run([sys.executable, "-m", "tsc.train", *args, *TINY_OVERRIDES, "num_seeds=2"],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


def test_single_run_writes_metrics_and_csv_logs(tmp_path):
    proc = _train("scenario=cases", "heuristic=util", "logger=csv", f"hydra.run.dir={tmp_path}/run", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["config"]["heuristic"] == "util" and len(metrics["test/failure_pct_per_seed"]) == 2
    assert "[tsc] cases oracle=teacher heuristic=util" in proc.stdout
    assert "[tsc] cases oracle=teacher heuristic=util" in (tmp_path / "run" / "train.log").read_text()
    assert list((tmp_path / "run").rglob("*.csv")), "the CSV logger wrote nothing"
    assert not list((tmp_path / "run").glob(".metrics.json.*")), "a temporary file was left behind"


def test_two_job_multirun_gives_one_folder_per_job(tmp_path):
    proc = _train("-m", "scenario=cases,strategy", "heuristic=none", f"hydra.sweep.dir={tmp_path}/sweep", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    jobs = sorted(p.parent.name for p in (tmp_path / "sweep").glob("*/metrics.json"))
    assert len(jobs) == 2
    assert jobs[0].startswith("0_heuristic=none,") and "scenario=cases" in jobs[0]
    assert jobs[1].startswith("1_heuristic=none,") and "scenario=strategy" in jobs[1]


def test_a_bad_value_fails_with_its_message_and_writes_nothing(tmp_path):
    proc = _train("scenario=cases", "num_threads=0", f"hydra.run.dir={tmp_path}/run", cwd=ROOT)
    assert proc.returncode == 2
    assert "num_threads=0 must be >= 1" in proc.stdout + proc.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_unknown_scenario_fails_clearly(tmp_path):
    proc = _train("scenario=lunr", f"hydra.run.dir={tmp_path}/run", cwd=ROOT)
    assert proc.returncode != 0
    assert "Could not find 'scenario/lunr'" in proc.stderr and "Available options" in proc.stderr


def test_a_gate_outside_tsc_margin_and_the_lazy_oracle_run_from_the_command_line(tmp_path):
    """``heuristic=tests.toy_gate`` (a module no tsc file names), ``heuristic=margin``
    and ``oracle=lazy`` run as a sweep on the basic launcher: each job its folder, its
    field recorded, and a batch the native module does not claim said in one line."""
    proc = _train("-m", "scenario=cases", "heuristic=tests.toy_gate,margin", "oracle=teacher,lazy",
                  "hydra/launcher=basic", f"hydra.sweep.dir={tmp_path}/sweep", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    jobs = {(m["config"]["heuristic"], m["config"]["oracle"]): m
            for m in (json.loads(p.read_text()) for p in (tmp_path / "sweep").glob("*/metrics.json"))}
    assert set(jobs) == {(g, o) for g in ("tests.toy_gate", "margin") for o in ("teacher", "lazy")}
    assert jobs["tests.toy_gate", "teacher"]["config"]["p"] == 1.0 and jobs["margin", "lazy"]["config"]["p_silent"] == 0.5
    log = proc.stdout + proc.stderr
    assert "cannot run heuristic=tests.toy_gate (not in the native module)" in log
    assert "cannot run oracle=lazy (not in the native module)" in log or "native module is not built" in log


def test_a_gate_field_out_of_its_range_is_one_line(tmp_path):
    proc = _train("scenario=cases", "heuristic=tests.toy_gate", "heuristic.p=2", f"hydra.run.dir={tmp_path}/run",
                  cwd=ROOT)
    assert proc.returncode == 2
    assert "heuristic.p=2.0 is outside [0, 1]" in proc.stdout + proc.stderr


def test_help_is_in_the_scripts_own_name_and_lists_the_logger_group():
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "--help"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0
    assert proc.stdout.startswith("tsc-train: trains a control") and "powered by Hydra" not in proc.stdout
    assert "logger: csv, mlflow, none, tensorboard, wandb" in proc.stdout
