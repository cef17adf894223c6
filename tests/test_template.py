"""A domain written from the docs alone: the template (examples/my_domain.py) copied
into a folder outside the checkout under another name trains, sweeps through the
batched launcher and reports there, and a typo in its scenario file fails at
composition."""

import json
import subprocess
import sys

from tests.conftest import ROOT

SCENARIO = """defaults: [/schema/scenario/car_domain@_here_, _self_]
kind: car_domain
driver_p: 0.2
episode_steps: 12
test_episodes: 2
"""


def _tsc(*args, cwd):
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_the_domain_template_trains_sweeps_and_reports_outside_the_checkout(tmp_path):
    mine = tmp_path / "configs"
    (mine / "scenario").mkdir(parents=True)
    source = (ROOT / "examples" / "my_domain.py").read_text().replace("my_domain", "car_domain")
    (mine / "car_domain.py").write_text(source)
    (mine / "scenario" / "car.yaml").write_text(SCENARIO)
    common = ["--config-dir", str(mine), "scenario=car", "schedule.epochs=2", "num_seeds=2", "progress=false"]
    done = _tsc("tsc.train", *common, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["config"]["kind"] == "car_domain" and len(metrics["test/failure_pct_per_seed"]) == 2

    sweep = _tsc("tsc.train", "-m", *common, "heuristic=none,always_test", "hydra/launcher=tsc_batched",
                 f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    report = _tsc("tsc.report", str(tmp_path / "sweep"), "--config-dir", str(mine), cwd=tmp_path)
    assert report.returncode == 0, report.stderr[-2000:]
    (table_file,) = (tmp_path / "sweep").glob("car_domain*.md")  # the domain's report, named by its Report
    table = table_file.read_text()
    assert "No Oracle" in table and "Always Train+Test" in table

    (mine / "scenario" / "typo.yaml").write_text(SCENARIO.replace("driver_p:", "driver_pq:"))
    typo = _tsc("tsc.train", "--config-dir", str(mine), "scenario=typo", f"hydra.run.dir={tmp_path / 'typo'}",
                cwd=tmp_path)
    assert typo.returncode != 0 and "driver_pq" in typo.stderr + typo.stdout
    assert not (tmp_path / "typo" / "metrics.json").exists()
