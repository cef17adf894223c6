"""A sweep's job configs as Hydra composes them, most derived from a few compositions.

Hydra composes every job from scratch (``load_sweep_config``: about 0.3 s a job, most
of it OmegaConf building and copying the same nodes again). Jobs whose overrides
differ only in a few values differ only under those values' top-level keys, so:

- The jobs are grouped by *shape*, the keys of their overrides in order. In a shape
  group, each top-level key whose overrides vary (``heuristic``, or ``heuristic`` with
  ``heuristic.beta``) is a *factor*.
- Its first job, the *base*, is composed by Hydra, and so is one *probe* per other
  value of each factor: the base's overrides with that factor's value.
- A probe must differ from its base only under its factor's keys, and in Hydra's
  per-job fields (``hydra.overrides.task``, ``hydra.job.override_dirname``, and the
  choices of the groups it changes). Then every job of the group is its base with each
  factor's keys taken from the probe of its value, and Hydra's per-job fields computed
  by Hydra's own functions: the config Hydra composes for it.
- A job whose group cannot be derived is composed by Hydra alone. That happens when
  a probe differs elsewhere (an option in the ``_global_`` package, one that sets
  Hydra's config), when two factors change the same group choice, when a factor deletes
  a key, or when Hydra's folder, logging or environment settings read a key of the task
  (they are resolved without the task's keys).

A job's stored files are rendered from its parts: ``config.yaml`` joins its base's and
probes' YAML blocks, one per top-level key, in the base's order (a block mapping's
lines are each key's lines); ``hydra.yaml`` joins the base's blocks of Hydra's config
with the job's ``overrides``, ``job`` and ``runtime`` blocks. ``tests/test_launcher.py``
checks every job's files against Hydra's own composition and ``run_job``.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

import yaml
from hydra._internal.config_loader_impl import get_overrides_dirname
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf, open_dict, read_write
from omegaconf._utils import get_omega_conf_dumper

PER_JOB = ("overrides", "job", "runtime")  # the blocks of a job's hydra.yaml rendered for each job
_TOP = re.compile(r"[.\[]")


def to_yaml(container: Any) -> str:
    """What ``OmegaConf.to_yaml`` writes for a config, from its container."""
    return yaml.dump(container, default_flow_style=False, allow_unicode=True, sort_keys=False,
                     Dumper=get_omega_conf_dumper())


def container(cfg: DictConfig) -> Any:
    return OmegaConf.to_container(cfg, resolve=False, enum_to_str=True)


def _blocks(mapping: dict) -> dict[str, str]:
    """Each key's YAML lines in a top-level block mapping."""
    return {key: to_yaml({key: value}) for key, value in mapping.items()}


def _nested_blocks(mapping: dict, parent: str) -> dict[str, str]:
    """Each key's YAML lines in the block mapping under ``parent``."""
    header = f"{parent}:\n"
    return {key: to_yaml({parent: {key: value}})[len(header):] for key, value in mapping.items()}


def same(a: Any, b: Any) -> bool:
    """Equal as YAML writes them: keys in the same order, values of the same types."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


@dataclass
class Base:
    """A job composed by Hydra, and what its derived siblings take from it."""

    root: DictConfig  # its config: with the task's keys for a job composed alone, ``{hydra: ...}`` when derived
    keys: list[str]  # the task's top-level keys, in order
    blocks: dict[tuple[str, int], str]  # config.yaml's lines per (key, probe); probe 0: the base itself
    hydra_blocks: dict[str, str]  # hydra.yaml's lines per key of Hydra's config but PER_JOB
    choices: dict[str, str]  # the group choices its probes change, with the base's values
    config: Optional[DictConfig] = None  # a job composed alone: its whole config (for callbacks, JobReturn)

    def set_job(self, job: "Job") -> DictConfig:
        """Its root with the job's per-job fields (as Hydra's composition, the launcher
        and ``run_job`` set them)."""
        hydra = self.root.hydra
        with read_write(hydra), open_dict(hydra):
            hydra.overrides.task = list(job.task_overrides)
            hydra.job.override_dirname = job.override_dirname
            for group, value in {**self.choices, **job.choices}.items():
                hydra.runtime.choices[group] = value
            hydra.job.id = job.idx
            hydra.job.num = job.idx
            # run_job's; missing (???) while the folder itself is resolved, as in Hydra's composition
            hydra.runtime.output_dir = os.path.abspath(job.output_dir) if job.output_dir is not None else "???"
        return self.root

    def files(self, job: "Job") -> dict[str, str]:
        """The job's ``.hydra`` files, as ``run_job`` writes them (after ``set_job``)."""
        hydra = self.root.hydra
        config = "".join(self.blocks[key, job.parts.get(key, 0)] for key in self.keys) or "{}\n"
        lines = [self.hydra_blocks[key] if key in self.hydra_blocks else
                 _nested_blocks({key: container(hydra[key])}, "hydra")[key] for key in hydra]
        return {"config.yaml": config, "hydra.yaml": "hydra:\n" + "".join(lines),
                "overrides.yaml": to_yaml(list(job.task_overrides))}


@dataclass
class Job:
    idx: int
    overrides: list[str]  # as the sweeper gave them
    base: int = 0  # which of the plan's bases it derives from
    parts: dict[str, int] = field(default_factory=dict)  # top-level key -> probe its node comes from
    choices: dict[str, str] = field(default_factory=dict)
    task_overrides: list[str] = field(default_factory=list)
    override_dirname: str = ""
    output_dir: Optional[str] = None
    cfg: Any = None  # what the task trains (tsc: its TrainConfig)
    error: Optional[BaseException] = None


Compose = Callable[[Sequence[Sequence[str]]], list]  # jobs' overrides -> what `composed` gives for each, in order


class Planner:
    """Composes a sweep's jobs (``plan``) for a launcher.

    ``train_config(task, choices)``: the task's own config of a composed job (its
    config without ``hydra``), e.g. tsc's TrainConfig, or raises; the derived jobs'
    are made of their base's and probes' with ``dataclasses.replace``, so it must be
    a dataclass whose fields are the config's top-level keys. ``compose_many``, if
    set, composes a derived group's base and probes at once (in worker processes,
    say); jobs composed alone are composed here."""

    def __init__(self, config_loader, master: DictConfig, train_config: Callable, derive: bool = True):
        self.loader = config_loader
        self.master = master
        self.train_config = train_config
        self.derive = derive  # False: every job composed alone, whole (for callbacks that read each job's config)
        self.compose_many: Compose | None = None
        self.parser = OverridesParser.create(config_loader=config_loader)
        self._parsed: dict[str, Override] = {}
        self.bases: list[Base] = []

    def compose(self, overrides: Sequence[str], idx: int) -> DictConfig:
        """Hydra's composition of one job (as every launcher does it)."""
        config = self.loader.load_sweep_config(self.master, list(overrides))
        with open_dict(config):
            config.hydra.job.id = idx
            config.hydra.job.num = idx
        return config

    def parse(self, line: str) -> Override:
        if line not in self._parsed:
            self._parsed[line] = self.parser.parse_overrides([line])[0]
        return self._parsed[line]

    def plan(self, jobs: list[Job]) -> None:
        """Composes each job (those without an error yet): its config, folder and
        per-job fields; a job that cannot be composed gets its error."""
        shapes: dict[tuple, list[Job]] = {}
        for job in jobs:
            if job.error is None:
                shapes.setdefault(tuple(self.parse(line).get_key_element() for line in job.overrides), []).append(job)
        for group in shapes.values():
            if not (self.derive and self._derive(group)):
                for job in group:
                    self._alone(job)

    # -- a job composed alone ---------------------------------------------------

    def _alone(self, job: Job) -> None:
        try:
            config = self.compose(job.overrides, job.idx)
            self.bases.append(self._base(container(config), root=config, whole=config))
            job.base, job.parts, job.choices = len(self.bases) - 1, {}, {}
            job.task_overrides = list(config.hydra.overrides.task)
            job.override_dirname = config.hydra.job.override_dirname
            self._output_dir(job)
            job.cfg = self._train_config(config, keep=True)
        except Exception as err:  # noqa: BLE001 - this job fails alone, with Hydra's or the task's message
            job.error = err

    @staticmethod
    def _base(tree: dict, root: DictConfig, whole: Optional[DictConfig] = None) -> Base:
        task = {k: v for k, v in tree.items() if k != "hydra"}
        blocks = {(key, 0): text for key, text in _blocks(task).items()}
        static = {k: v for k, v in _nested_blocks(tree["hydra"], "hydra").items() if k not in PER_JOB}
        return Base(root, list(task), blocks, static, {}, config=whole)

    def _train_config(self, config: DictConfig, keep: bool = False):
        """The task's config of a composed job; its ``hydra`` node is dropped (a copy
        is made where the composed config is ``kept``)."""
        choices = dict(config.hydra.runtime.choices)
        task = config.copy() if keep else config
        with read_write(task), open_dict(task):
            del task["hydra"]
        return self.train_config(task, choices)

    def _output_dir(self, job: Job) -> None:
        """Its folder, as ``run_job`` resolves it (``hydra.sweep.dir``/``subdir``), made
        absolute as ``hydra.runtime.output_dir`` (a job may change into it)."""
        from hydra.core.hydra_config import HydraConfig

        job.output_dir = None
        root = self.bases[job.base].set_job(job)
        HydraConfig.instance().cfg = root  # the hydra: resolver reads the job's config, as in run_job
        job.output_dir = os.path.abspath(os.path.join(str(OmegaConf.select(root, "hydra.sweep.dir")),
                                                      str(OmegaConf.select(root, "hydra.sweep.subdir"))))

    # -- jobs derived from a base and probes ------------------------------------

    def _factors(self, group: list[Job]) -> dict[str, list[int]] | None:
        """The top-level keys the group's overrides vary, each with its overrides'
        positions; None where a varying override deletes, or names a package."""
        first = [self.parse(line) for line in group[0].overrides]
        factors: dict[str, list[int]] = {}
        for pos, override in enumerate(first):
            if len({job.overrides[pos] for job in group}) == 1:
                continue
            if override.is_delete() or override.package is not None:
                return None
            key = override.key_or_group
            top = key.split("/")[0] if self.loader.repository.group_exists(key) else _TOP.split(key)[0]
            factors.setdefault(top, []).append(pos)
        return factors

    def _derive(self, group: list[Job]) -> bool:
        factors = self._factors(group)
        if factors is None:
            return False
        first = group[0]
        probes = _probes(group, factors)
        results = self._compose_all([first.overrides, *(overrides for _, _, overrides in probes)], first.idx)
        if any(isinstance(result, BaseException) for result in results):
            return False  # each job is composed alone, and fails with its own message
        (tree, base_cfg, root), probed = results[0], results[1:]
        base = self._base(tree, root)
        made = _take_probes(base, tree, probes, probed)
        if made is None or not all(hasattr(base_cfg, top) for top in factors):
            return False
        dirname = root.hydra.job.config.override_dirname
        for job in group:  # Hydra's per-job fields, as its composition sets them
            app = [o for o in map(self.parse, job.overrides) if not o.is_hydra_override()]
            job.task_overrides = [o.input_line for o in app]
            job.override_dirname = get_overrides_dirname(overrides=app, exclude_keys=list(dirname.exclude_keys),
                                                         item_sep=dirname.item_sep, kv_sep=dirname.kv_sep)
        if not self._settles(base, first):
            return False
        for job in group:
            self._combine(job, factors, made, base_cfg)
        return True

    def _combine(self, job: Job, factors: dict[str, list[int]], made: dict, base_cfg) -> None:
        """A derived job: its base with each factor's key from the probe of its value."""
        job.base, fields = len(self.bases) - 1, {}
        for top, positions in factors.items():
            probe = made.get((top, tuple(job.overrides[p] for p in positions)))
            if probe is not None:
                n, changes, cfg = probe
                job.parts[top] = n
                job.choices.update(changes)
                fields[top] = getattr(cfg, top)
        try:
            job.cfg = dataclasses.replace(base_cfg, **fields) if fields else base_cfg
            self._output_dir(job)
        except Exception as err:  # noqa: BLE001 - the task's check of the combination (__post_init__), or its folder
            job.error = err

    def _settles(self, base: Base, first: Job) -> bool:
        """Adds a derived group's base if what ``run_job`` resolves (the folder, the
        logging, the environment) reads only Hydra's config: its derived root has no
        task keys, so a setting that reads one fails here."""
        self.bases.append(base)
        first.base = len(self.bases) - 1
        try:
            self._output_dir(first)
            base.set_job(first)
            _resolve_settings(base.root)
        except Exception:  # noqa: BLE001 - its jobs are composed alone
            self.bases.pop()
            return False
        return True

    def _compose_all(self, overrides: list[list[str]], idx: int) -> list:
        if self.compose_many is not None:
            return self.compose_many(overrides)
        return [composed(self, o, idx) for o in overrides]


def composed(planner: Planner, overrides: Sequence[str], idx: int):
    """A composed job as (its container, its task config, its ``{hydra: ...}`` root);
    or the exception."""
    try:
        config = planner.compose(overrides, idx)
        root = OmegaConf.masked_copy(config, "hydra")  # without the task's keys: a setting that reads one fails
        OmegaConf.copy_cache(from_config=config, to_config=root)  # the same ${now:} as the sweep's
        tree = container(config)
        return tree, planner._train_config(config), root
    except Exception as err:  # noqa: BLE001 - the jobs of this value are composed alone
        return err


def _probes(group: list[Job], factors: dict[str, list[int]]) -> list[tuple[str, tuple, list[str]]]:
    """(factor, value, overrides) of each probe: the first job's overrides with each
    other value of each factor."""
    first, probes = group[0], []
    for top, positions in factors.items():
        values = {tuple(job.overrides[p] for p in positions) for job in group}
        values.discard(tuple(first.overrides[p] for p in positions))
        for value in sorted(values):
            overrides = list(first.overrides)
            for p, line in zip(positions, value):
                overrides[p] = line
            probes.append((top, value, overrides))
    return probes


def _take_probes(base: Base, base_tree: dict, probes: list, results: list) -> dict | None:
    """Each probe's (number, group choices it changes, task config), by (factor, value),
    its factor's YAML block added to the base; None if a probe is not local to its
    factor, or two factors change the same group choice."""
    made, owner = {}, {}  # owner: group choice -> the factor that changes it
    for n, ((top, value, _), (tree, cfg, _)) in enumerate(zip(probes, results), start=1):
        changes = _local(base_tree, tree, top)
        if changes is None or any(owner.setdefault(g, top) != top for g in changes):
            return None
        made[top, value] = (n, changes, cfg)
        base.blocks[top, n] = _blocks({top: tree[top]})[top]
        for g in changes:
            base.choices.setdefault(g, base_tree["hydra"]["runtime"]["choices"][g])
    return made


def _per_job_free(hydra: dict) -> dict:
    """Hydra's config without the fields a probe may change."""
    rest = dict(hydra)
    rest["overrides"] = {k: v for k, v in hydra["overrides"].items() if k != "task"}
    rest["job"] = {k: v for k, v in hydra["job"].items() if k != "override_dirname"}
    rest["runtime"] = {k: v for k, v in hydra["runtime"].items() if k != "choices"}
    return rest


def _local(base: dict, probe_tree: dict, top: str) -> dict[str, str] | None:
    """The group choices a probe changes, if it differs from its base only under its
    factor's key and in Hydra's per-job fields; else None."""
    if list(base) != list(probe_tree):
        return None
    if not all(same(base[k], probe_tree[k]) for k in base if k not in (top, "hydra")):
        return None
    if not same(_per_job_free(base["hydra"]), _per_job_free(probe_tree["hydra"])):
        return None
    before, after = base["hydra"]["runtime"]["choices"], probe_tree["hydra"]["runtime"]["choices"]
    if list(before) != list(after):
        return None
    return {g: v for g, v in after.items() if v != before[g]}


def _resolve_settings(root: DictConfig) -> None:
    """Resolves what ``run_job`` reads besides the folder: logging and environment."""
    from hydra.core.hydra_config import HydraConfig

    HydraConfig.instance().cfg = root
    hydra = root.hydra
    for node in (hydra.job_logging, hydra.hydra_logging, hydra.job.env_set, hydra.verbose):
        if OmegaConf.is_config(node):
            OmegaConf.to_container(node, resolve=True)
