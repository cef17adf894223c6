"""Live logging through TorchRL's loggers: each epoch's scalars while the job trains,
the composed config as hyper-parameters, the test's and the domain's metrics, a run
per job in a batch, and each backend's own record read back (csv files, wandb's
offline run, MLflow's store, TensorBoard's events)."""

from __future__ import annotations

import glob
import importlib.util
import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tsc.config import LoggerConfig, Schedule, TrainConfig
from tsc.gates.none import NoneConfig
from tsc.gates.util import UtilConfig
from tsc.experiment import ConfigError, run_batch, run_experiment
from tsc.trainer import Trainer
from tests.conftest import ROOT, TINY, TINY_OVERRIDES

EPOCHS = 3


def config(backend: str = "csv", scenario: str = "cases", **logger) -> TrainConfig:
    raw = yaml.safe_load((ROOT / "conf" / "scenario" / f"{scenario}.yaml").read_text())
    raw.pop("defaults", None)
    return TrainConfig(scenario={**raw, "name": scenario}, heuristic=UtilConfig(beta=0.9),
                       schedule=Schedule(**{**TINY, "epochs": EPOCHS}), num_seeds=2, progress=False,
                       checkpoint=False, logger=LoggerConfig(backend=backend, **logger))


def csv_rows(folder: Path, name: str) -> list[tuple[int, float]]:
    path = folder / "tsc" / "scalars" / f"{name}.csv"
    if not path.is_file():
        return []
    return [(int(step), float(value)) for step, value in (line.split(",") for line in path.read_text().splitlines())]


def test_each_epoch_is_logged_as_it_ends_not_after_training(tmp_path, monkeypatch):
    seen = []  # at each epoch's end, the curve the logger already holds
    end_epoch = Trainer.end_epoch

    def spy(self, results, *counts):
        seen.append(len(csv_rows(tmp_path, "train/failure_pct")))
        end_epoch(self, results, *counts)

    monkeypatch.setattr(Trainer, "end_epoch", spy)
    metrics = run_experiment(config("csv"), tmp_path)
    assert seen == list(range(EPOCHS)), "an epoch's scalars were not logged when it ended"
    curve = csv_rows(tmp_path, "train/failure_pct")
    assert curve == list(enumerate(metrics["train/failure_pct_per_epoch"]))
    assert csv_rows(tmp_path, "train/queries") == list(enumerate(metrics["train/queries_per_epoch"]))
    assert csv_rows(tmp_path, "test/failure_pct") == [(EPOCHS, metrics["test/failure_pct"])]
    hparams = (tmp_path / "tsc" / "texts" / "hparams0.txt").read_text()
    assert "heuristic.beta: 0.9" in hparams and "schedule.epochs: 3" in hparams and "seed: 0" in hparams


@pytest.mark.parametrize("scenario,keys", [
    ("lunar", ["test/outcomes/landed", "test/outcomes/crashed", "test/total_reward"]),
    pytest.param("highway", ["test/crashes_per_100_episodes", "test/lane_changes_per_100_steps",
                             "test/restricted_per_100_steps"],
                 marks=pytest.mark.skipif(importlib.util.find_spec("highway_env") is None,
                                          reason="highway-env is not installed")),
])
def test_the_domains_metrics_are_logged(tmp_path, scenario, keys):
    cfg = config("csv", scenario)
    cfg.scenario.update(episode_steps=5, test_episodes=2)
    cfg.num_seeds = 1
    metrics = run_experiment(cfg, tmp_path)
    for key in keys:
        value = metrics[key] if "/outcomes/" not in key else metrics["test/outcomes"][key.rsplit("/", 1)[1]]
        assert csv_rows(tmp_path, key) == [(EPOCHS, value)], key


def test_a_batch_gives_each_job_its_own_logged_run(tmp_path):
    """The batched launcher: two jobs trained side by side, each logged into its own folder."""
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "-m", "hydra/launcher=tsc_batched",
                           "hydra.launcher.n_jobs=1", "scenario=cases", "heuristic=util,none", "logger=csv",
                           "num_seeds=2", "progress=false", f"hydra.sweep.dir={tmp_path}", *TINY_OVERRIDES],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    folders = sorted(p.parent for p in tmp_path.glob("*/metrics.json"))
    assert len(folders) == 2
    curves = []
    for folder in folders:
        metrics = json.loads((folder / "metrics.json").read_text())
        assert metrics["time/batched_runs"] == 4  # one batch
        curves.append(csv_rows(folder, "train/queries"))
        assert curves[-1] == list(enumerate(metrics["train/queries_per_epoch"]))
    assert curves[0] != curves[1]  # util queries, none does not: each folder holds its own job's curve


def wandb_records(folder: Path):
    """The records of the offline run in ``folder`` (wandb's transaction log: blocks of
    32 KiB holding records, each with a 7-byte header: checksum, length, type)."""
    from wandb.proto import wandb_internal_pb2

    (path,) = glob.glob(str(folder / "wandb" / "offline-run-*" / "run-*.wandb"))
    data, pos, parts, block = Path(path).read_bytes(), 7, b"", 32768
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        left = block - pos % block
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7]) if left >= 7 else (0, 0, 0)
        if length == 0 and kind == 0:  # a block's padding
            pos += left
            continue
        parts, pos = parts + data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind in (1, 4):  # a full record, or a record's last piece
            record = wandb_internal_pb2.Record()
            record.ParseFromString(parts)
            parts = b""
            yield record


def key_of(item) -> str:
    """A wandb record item's key (one with a ``/`` is kept as its parts)."""
    return item.key or "/".join(item.nested_key)


@pytest.mark.skipif(importlib.util.find_spec("wandb") is None, reason="wandb is not installed")
def test_wandb_offline_run_has_the_config_and_per_epoch_curves(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    metrics = run_experiment(config("wandb", project="tsc-tests", group="sweep-7", name="util-0.9"), tmp_path)
    records = list(wandb_records(tmp_path))
    (run,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    assert (run.display_name, run.project, run.run_group) == ("util-0.9", "tsc-tests", "sweep-7")
    config_items = {key_of(u): json.loads(u.value_json) for r in records if r.WhichOneof("record_type") == "config"
                    for u in r.config.update}
    assert config_items["heuristic"]["beta"] == 0.9 and config_items["schedule"]["epochs"] == EPOCHS
    assert config_items["logger"]["project"] == "tsc-tests" and config_items["objective"] == "test/failure_pct"
    rows = [{key_of(i): json.loads(i.value_json) for i in r.history.item} for r in records
            if r.WhichOneof("record_type") == "history"]
    curve = [(row["train/step"], row["train/failure_pct"]) for row in rows if "train/failure_pct" in row]
    assert curve == list(enumerate(metrics["train/failure_pct_per_epoch"]))
    (test,) = [row for row in rows if "test/failure_pct" in row]
    assert test["test/failure_pct"] == metrics["test/failure_pct"] and test["test/step"] == EPOCHS


@pytest.mark.skipif(importlib.util.find_spec("mlflow") is None, reason="mlflow is not installed")
def test_mlflow_logs_each_job_of_a_batch_as_its_own_run(tmp_path, monkeypatch):
    import mlflow

    store = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)
    cfgs = [config("mlflow", group="g"), config("mlflow", group="g")]
    cfgs[1].heuristic = NoneConfig()
    for cfg, name in zip(cfgs, ("util", "none")):
        cfg.output_dir, cfg.logger.name = str(tmp_path / name), name
    results = dict(zip(("util", "none"), run_batch(cfgs, progress=False)))
    client = mlflow.MlflowClient(tracking_uri=store)
    runs = client.search_runs([client.get_experiment_by_name("tsc").experiment_id])
    assert sorted(r.info.run_name for r in runs) == ["none", "util"]
    for run in runs:
        metrics = results[run.info.run_name]
        assert run.info.status == "FINISHED" and run.data.tags["group"] == "g"
        assert run.data.params["heuristic.name"] == run.info.run_name
        history = client.get_metric_history(run.info.run_id, "train/queries")
        assert [(m.step, m.value) for m in history] == list(enumerate(metrics["train/queries_per_epoch"]))
        assert run.data.metrics["test/failure_pct"] == metrics["test/failure_pct"]


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="tensorboard is not installed")
def test_tensorboard_events_hold_the_curves_and_the_config(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    metrics = run_experiment(config("tensorboard"), tmp_path)
    events = EventAccumulator(str(tmp_path / "tsc")).Reload()
    curve = events.Scalars("train/failure_pct")
    assert [e.step for e in curve] == list(range(EPOCHS))
    assert [e.value for e in curve] == pytest.approx(metrics["train/failure_pct_per_epoch"])  # float32
    (session,) = [p for p in (tmp_path / "tsc").iterdir() if p.is_dir()]  # add_hparams writes its own run
    content = EventAccumulator(str(session)).Reload().PluginTagToContent("hparams")["_hparams_/session_start_info"]
    hparams = plugin_data_pb2.HParamsPluginData.FromString(content).session_start_info.hparams
    assert hparams["heuristic.beta"].number_value == 0.9 and hparams["scenario.name"].string_value == "cases"


def test_an_unknown_or_missing_logger_is_refused_before_training(tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match=r"logger.backend='neptune' is unknown; choose one of \['none', 'csv'"):
        run_experiment(config("neptune"), tmp_path / "a")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mlflow" else real(name, *a))
    with pytest.raises(ConfigError, match=r"logger=mlflow needs the mlflow package: pip install mlflow"):
        run_experiment(config("mlflow"), tmp_path / "b")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
