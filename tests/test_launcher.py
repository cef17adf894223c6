"""The batched launcher as a Hydra plugin: each job's config as Hydra composes it,
Hydra's own launcher test suites, and any other app's jobs run one at a time."""

import itertools
from pathlib import Path

import pytest
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import run_job
from hydra.test_utils.launcher_common_tests import IntegrationTestSuite, LauncherTestSuite
from hydra.types import HydraContext, RunMode
from hydra._internal.callbacks import Callbacks

from hydra_plugins.tsc_launcher._jobs import Job, Planner
from hydra_plugins.tsc_launcher.batched_launcher import _train_config
from tests.conftest import ROOT
from tsc.configstore import register_configs
from tsc.experiment import job_of

register_configs()


def _sweep_jobs(params: dict[str, str], fixed: list[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of ``params`` and the fixed overrides."""
    values = [[f"{k}={v}" for v in vs.split(",")] for k, vs in params.items()]
    return [list(job) + fixed for job in itertools.product(*values)]


SWEEPS = {
    # groups and a value of a group's node together (heuristic, heuristic.beta), a top-level value, a preset
    "preset": ({"heuristic": "util,none", "heuristic.beta": "0.5,0.9", "num_seeds": "1,2"},
               ["+experiment=table1", "scenario=cases"], "{tmp}"),
    # tsc's default subfolders (the job's number), ${now:} in the sweep folder
    "default folders": ({"scenario": "cases,strategy", "oracle": "teacher,expert"}, ["schedule.epochs=3"],
                        "{tmp}/${{now:%H-%M-%S}}"),
    # an option in the _global_ package: each job composed alone
    "global option": ({"+highway_learned": "none,util"}, ["+experiment=highway_learned"], "{tmp}"),
}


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
        context = HydraContext(config_loader=loader, callbacks=Callbacks())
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
@pytest.mark.parametrize("launcher_name, overrides", [("tsc_batched", [])])
class TestBatchedLauncher(LauncherTestSuite):
    pass


@pytest.mark.parametrize("task_launcher_cfg, extra_flags", [
    ({"defaults": [{"override hydra/launcher": "tsc_batched"}, {"override hydra/hydra_logging": "hydra_debug"},
                   {"override hydra/job_logging": "disabled"}]}, ["-m"])])
class TestBatchedLauncherIntegration(IntegrationTestSuite):
    pass
