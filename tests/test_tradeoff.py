"""``+experiment=tradeoff`` and the report's trade-off figure, on a tiny sweep."""

import json
import math

import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from tests.conftest import ROOT, TINY_OVERRIDES
from tests.test_sweeps import _sweep
from tsc.configstore import register_configs
from tsc.report import report
from tsc.stats import STUCK_PCT, wilson

register_configs()

# each grid of the preset narrowed to two values of its knob, and to one of its heuristics (fewer jobs to compose)
GRIDS = {"entropy": ("entropy", "heuristic.beta", (0.1, 0.5)), "util": ("util_test", "heuristic.beta", (0.9, 0.99)),
         "rl": ("rl", "heuristic.query_cost", (0, 25)), "budget": ("always_test", "heuristic.budget", (1, 3))}
GATES = {"entropy": "Entropy Train", "util_test": "Util Train+Test", "rl": "RL Train", "always_test": "Always Train+Test"}
KNOBS = {"heuristic.beta": "beta", "heuristic.query_cost": "query_cost", "heuristic.budget": "budget"}


def test_the_preset_adds_each_gates_knob_sweep_to_the_baselines():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+experiment=tradeoff"], return_hydra_config=True)
    grids = cfg.hydra.sweeper.grids
    assert set(grids) == {"baselines", *GRIDS}
    assert grids.baselines.heuristic == "none,always,always_test"
    for name, (heuristic, knob, _) in GRIDS.items():
        train = heuristic.removesuffix("_test")
        assert grids[name].heuristic == f"{train},{train}_test", "in training, and in training and test"
        assert len(str(grids[name][knob]).split(",")) >= 5, f"{name}: from few to many queries"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tradeoff")
    narrowed = [f"hydra.sweeper.grids.{name}={{heuristic:{h},{knob}:'{','.join(map(str, values))}'}}"  # merged
                for name, (h, knob, values) in GRIDS.items()]
    proc = _sweep("+experiment=tradeoff", "scenario=combination_lock", *narrowed, f"hydra.sweep.dir={folder / 'sweep'}",
                  *TINY_OVERRIDES)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report(folder / "sweep", folder / "report")
    return folder


def _the_sweep_runs_every_grid_once_on_the_scenario_of_the_command_line(sweep):
    jobs = [json.loads(p.read_text()) for p in (sweep / "sweep").glob("*/metrics.json")]
    assert len(jobs) == 3 + 4 * 2  # the baselines, and each gate at two values
    assert {m["config"]["scenario"] for m in jobs} == {"combination_lock"}
    assert {m["config"]["oracle"] for m in jobs} == {"teacher"}


def _the_trade_off_csv_holds_each_jobs_numbers(sweep):
    points = pd.read_csv(sweep / "report" / "tradeoff.csv", keep_default_na=False)
    assert (sweep / "report" / "tradeoff.png").stat().st_size > 0
    jobs = {p.parent.name: json.loads(p.read_text()) for p in (sweep / "sweep").glob("*/metrics.json")}
    assert sorted(points.job) == sorted(jobs), "one row per job"
    assert sorted(points[points.knob == ""].gate) == ["Always Train", "Always Train+Test", "No Oracle"]
    for heuristic, knob, values in GRIDS.values():
        curve = points[(points.gate == GATES[heuristic]) & (points.knob == KNOBS[knob])]
        assert sorted(curve.value.astype(float)) == sorted(map(float, values)), (heuristic, curve)
    for row in points.itertuples():
        m, c = jobs[row.job], jobs[row.job]["config"]
        assert row.gate.endswith("+Test") == c["at_test"]
        if row.knob:
            assert float(row.value) == c.get(row.knob, 0.0), row.job  # a run without a query cost records none
        assert row.seeds == 2 == len(m["test/failure_pct_per_seed"])
        for column, key in (("train_queries", "train/queries_per_200_steps"), ("test_queries", "test/queries_per_200_steps"),
                            ("failure", "test/failure_pct")):
            mean = row.failure_mean if column == "failure" else getattr(row, column)
            assert math.isclose(float(mean), m[key], abs_tol=1e-9), (row.job, column)
            assert math.isclose(float(getattr(row, f"{column}_std")), m[f"{key}_std"], abs_tol=1e-9), (row.job, column)
        # the lock is judged by its seeds stuck, with the 95 % Wilson interval
        k = sum(f > STUCK_PCT for f in m["test/failure_pct_per_seed"])
        lo, hi = wilson(k, 2)
        assert (int(row.stuck), float(row.stuck_pct)) == (k, 50.0 * k), row.job
        assert math.isclose(float(row.stuck_low), 100 * lo) and math.isclose(float(row.stuck_high), 100 * hi)


def _the_tables_name_each_swept_job_by_its_knob(sweep):
    table = pd.read_csv(sweep / "report" / "table1.csv", index_col=0)
    assert len(table.columns) == len(set(table.columns)) == 3 + 4 * 2
    assert {"No Oracle", "Always Train", "Util Train+Test (β 0.99)", "RL Train (query cost 25)",
            "Always Train+Test (budget 3)"} <= set(table.columns)


def test_a_tiny_trade_off_sweep_and_its_report(sweep):
    """One test over the one sweep (pytest-xdist would run a module fixture once per
    worker): the jobs, the figure's data, and the tables' column names."""
    _the_sweep_runs_every_grid_once_on_the_scenario_of_the_command_line(sweep)
    _the_trade_off_csv_holds_each_jobs_numbers(sweep)
    _the_tables_name_each_swept_job_by_its_knob(sweep)
