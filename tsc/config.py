"""Typed configuration schemas (registered in Hydra's ConfigStore by
:func:`tsc.configstore.register_configs`).

Every YAML file of a group extends its schema (``defaults: [<schema>, _self_]``),
so a misspelt field or a wrong type fails when Hydra composes the config, with
Hydra's own message, before any work starts. Values are checked once more by
:func:`tsc.experiment.validate` (ranges, names), which also serves runs made
without Hydra. A scenario's schema is its domain's; a learner's, a gate's (the
``heuristic`` group) and an oracle's are their plug-ins' (:mod:`tsc.learners`,
:mod:`tsc.gates`, :mod:`tsc.oracles`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import MISSING


@dataclass
class Schedule:
    """The paper's schedule: epochs of executions of length 1..max_length, each
    ``repeats`` times; test: ``test_executions`` executions of ``test_steps`` steps.
    (Lunar Lander: one episode per epoch; its scenario sets episode and test sizes.)"""

    epochs: int = 40
    max_length: int = 19
    repeats: int = 4
    test_executions: int = 100
    test_steps: int = 200

    def lengths(self) -> list[int]:
        return [n for n in range(1, self.max_length + 1) for _ in range(self.repeats)]


DEFAULTS = {"learner": "iosti", "heuristic": "none", "oracle": "teacher"}  # a TrainConfig's plug-ins when None


@dataclass
class TrainConfig:
    scenario: Any = MISSING
    oracle: Any = None  # the oracle plug-in's config (tsc.oracles); None: the teacher
    heuristic: Any = None  # the gate plug-in's config (tsc.gates); None: heuristic=none (No Oracle)
    learner: Any = None  # the learner plug-in's config (tsc.learners); None: the default, learner=iosti
    schedule: Schedule = field(default_factory=Schedule)
    seed: int = 0
    num_seeds: int = 5
    logger: str = "none"
    progress: bool = True
    num_threads: int = 1
    env_workers: int = 1  # processes stepping a gymnasium domain's copies (highway, Lunar); 1: the training process
    output_dir: Optional[str] = None
    force: bool = False
    rollouts: str = "none"  # none | test | all: save rollouts as memory-mapped TensorDicts
    checkpoint: bool = True  # write checkpoint.pt: every seed's learner and gate, for tsc.evaluate and tsc.play
    loop: str = "auto"  # auto: the fastest engine that can run the batch (tsc.engines); general: the TorchRL loop


def config_dir() -> str:
    """The Hydra config folder: ``tsc/conf`` in an installed wheel, the top-level
    ``conf/`` of a source checkout (and of an editable install)."""
    package = Path(__file__).resolve().parent
    for folder in (package / "conf", package.parent / "conf"):
        if (folder / "config.yaml").is_file():
            return str(folder)
    raise FileNotFoundError(f"tsc's Hydra configs are missing: neither {package / 'conf'} nor {package.parent / 'conf'} "
                            "holds config.yaml; reinstall tsc (pip install tsc, or pip install -e . in a checkout)")


MAX_DIRNAME = 120


def short_dirname(name: str) -> str:
    """A job folder name from Hydra's ``override_dirname`` that the file system takes:
    names over 120 characters (a list of bin edges, say) keep their first 100
    characters and gain a hash of the whole, so distinct jobs keep distinct folders
    and a re-run finds the same one."""
    if len(name) <= MAX_DIRNAME:
        return name
    digest = hashlib.sha1(name.encode()).hexdigest()[:12]
    return f"{name[:100]}~{digest}"
