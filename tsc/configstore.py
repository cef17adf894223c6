"""Hydra's ConfigStore: every schema a config group's YAML files extend; and how
Hydra reads config files.

The train schema, the logger schema and each built-in plug-in's schema — a domain's scenario schema
(``schema/scenario/<kind>``), a learner's (``schema/learner/<name>``), a gate's
(``schema/heuristic/<name>``) and an oracle's (``schema/oracle/<name>``) — are
stored in their own ``schema`` group, out of the option lists of the groups they
type. :func:`register_plugin` stores a learner, gate or oracle named by module path
as an option of its group itself, so ``heuristic=my_package.my_gate`` composes like a
built-in one.

Every YAML file Hydra reads, whichever override or search path chose it, goes
through :func:`checked_load_config` (Hydra's file source for ``file://``):
through tsc's YAML guard first (:func:`tsc.scenarios.checked_yaml`: no FIFO, no alias
bomb, no equal keys, no Python objects), and only the files a command chooses are read.
"""

from __future__ import annotations

import copy
import functools
import os
import sys
from pathlib import Path
from typing import Any

import yaml

from hydra._internal.core_plugins.file_config_source import FileConfigSource
from hydra.core.config_store import ConfigStore
from hydra.plugins.config_source import ConfigLoadError, ConfigResult, ConfigSource
from omegaconf import OmegaConf
from omegaconf._utils import get_yaml_loader

from tsc.config import LoggerConfig, TrainConfig, config_dir, short_dirname
from tsc.core import ConfigError
from tsc.domains import BUILTIN as DOMAINS
from tsc.domains import builtin_domains, domain_for
from tsc.gates import BUILTIN as GATES
from tsc.gates import builtin_gates, gate_for
from tsc.learners import BUILTIN as LEARNERS
from tsc.learners import builtin_learners, learner_for
from tsc.oracles import BUILTIN as ORACLES
from tsc.oracles import builtin_oracles, oracle_for
from tsc.scenarios import checked_yaml, read_yaml

PLUGINS = {"learner": learner_for, "heuristic": gate_for, "oracle": oracle_for}  # the groups named by module path
BUILTIN = {"scenario": DOMAINS, "learner": LEARNERS, "heuristic": GATES, "oracle": ORACLES}


def register_configs() -> None:
    OmegaConf.register_new_resolver("tsc_dirname", short_dirname, replace=True)
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    for domain in builtin_domains():
        cs.store(group="schema/scenario", name=domain.kind, node=domain.schema)
    for group, plugins in (("learner", builtin_learners()), ("heuristic", builtin_gates()),
                           ("oracle", builtin_oracles())):
        for plugin in plugins:
            cs.store(group=f"schema/{group}", name=plugin.name, node=plugin.schema)
    cs.store(group="schema", name="logger", node=LoggerConfig)
    _find_our_plugins()
    read_files_checked()


def register_plugin(group: str, plugin) -> None:
    """A learner, gate or oracle from outside tsc (``<group>=<module path>``) as an
    option of its group: its schema with its name filled in."""
    ConfigStore.instance().store(group=group, name=plugin.name, node=plugin.schema(name=plugin.name))


def checked_load_config(self: FileConfigSource, config_path: str) -> ConfigResult:
    """Hydra's ``FileConfigSource.load_config``, reading each file through :func:`checked_yaml`.

    A scenario, learner, gate or oracle file that names a plug-in of its own
    (``kind: my_domain``, ``name: my_package.my_learner``) has that schema stored as
    ``schema/<group>/<name>`` as it is read, before Hydra reads its defaults
    (``defaults: [/schema/scenario/<kind>@_here_, _self_]``): so its fields type-check
    at composition as the built-in ones do, and only a file that is chosen imports its
    module. Every file Hydra reads is one the user pointed it at (tsc's, a
    ``--config-dir``, a ``hydra.searchpath``): a run folder never names one."""
    full_path = os.path.realpath(os.path.join(self.path, self._normalize_file_name(config_path)))
    if not os.path.exists(full_path):
        raise ConfigLoadError(f"Config not found : {full_path}")
    group = config_path.split("/", 1)[0] if "/" in config_path else ""
    text = checked_yaml(full_path, "scenario file" if group == "scenario" else "config file")
    cfg = OmegaConf.create(copy.deepcopy(_parsed(text)) or {})  # OmegaConf.load's, parsed once per text
    _store_schema(group, OmegaConf.to_container(cfg, resolve=False))
    return ConfigResult(config=cfg, path=f"{self.scheme()}://{self.path}", provider=self.provider,
                        header=ConfigSource._get_header_dict(text[:512]))


@functools.lru_cache(maxsize=256)
def _parsed(text: str) -> Any:
    """A YAML text as ``OmegaConf.load`` parses it (with OmegaConf's loader), once per
    process: a sweep composes the same files for each job, and the parse, in Python,
    is most of a file's reading. (checked_yaml still reads and checks the file each time.)"""
    return yaml.load(text, Loader=get_yaml_loader())


def _store_schema(group: str, raw: dict) -> None:
    """The schema a scenario, learner, heuristic or oracle file names, when it is not a
    built-in one."""
    key = "kind" if group == "scenario" else "name" if group in PLUGINS else None
    name = raw.get(key) if key and isinstance(raw, dict) else None
    if not isinstance(name, str) or name in BUILTIN[group] or "${" in name:
        return
    plugin = domain_for(name) if group == "scenario" else PLUGINS[group](name)
    ConfigStore.instance().store(group=f"schema/{group}", name=name, node=plugin.schema)


def read_files_checked() -> None:
    """Hydra's file source reads through :func:`checked_load_config`: the method is
    replaced on the class in Hydra's registry of sources. Hydra scans its plug-ins
    again whenever its state is restored (a launcher's worker, a test), executing their
    modules anew, so the class there may be a new one: each entry point calls this
    before it composes."""
    from hydra._internal.sources_registry import SourcesRegistry
    from hydra.core.plugins import Plugins

    Plugins.instance()  # the sources registered (Hydra's and the plug-ins')
    for source in {FileConfigSource, SourcesRegistry.instance().types.get("file", FileConfigSource)}:
        source.load_config = checked_load_config


def compose_train(overrides: list[str], folders: list[str] = ()):
    """tsc's ``config`` composed as ``tsc-train <overrides>`` composes it, with the
    user's config ``folders`` (absolute paths) on Hydra's search path, in a Hydra
    state of its own (a Hydra app's or a notebook's is kept as it was): the config,
    without Hydra's node, and the scenario option chosen."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.initialize import get_gh_backup, restore_gh_from_backup
    from omegaconf import open_dict

    searchpath = [f"hydra.searchpath=[{','.join(repr('file://' + d) for d in folders)}]"] if folders else []
    backup = get_gh_backup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            cfg = compose(config_name="config", overrides=[*searchpath, *overrides], return_hydra_config=True)
    finally:
        restore_gh_from_backup(backup)
    choice = cfg.hydra.runtime.choices.get("scenario")
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choice


def register_config_dir(folder: str) -> None:
    """A config folder of the user's (``--config-dir``): it must exist and name no
    option that tsc has built in (Hydra would take tsc's silently); its modules become
    importable (a ``kind: my_domain`` or ``learner=my_learner`` module beside its YAML
    files, also in a sweep's worker processes). Its files are read only when a command
    chooses them (:func:`checked_load_config`)."""
    root = Path(folder).resolve()
    if not root.is_dir():
        raise ConfigError(f"--config-dir {folder}: no such folder")
    check_no_clash(root)
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH")) if p)
        _find_our_plugins()  # a namespace package recomputes its path when sys.path changes


def check_no_clash(root: Path) -> None:
    """Refuse a user's config file with the name of one of tsc's options of its group."""
    ours = Path(config_dir())
    for group in sorted(p for p in ours.iterdir() if p.is_dir()):
        for path in sorted((root / group.name).glob("*.yaml")):
            if (group / path.name).is_file():
                raise ConfigError(f"{path} has the name of tsc's own {group.name} '{path.stem}', which Hydra would "
                                  f"choose instead of yours: rename your file (and {group.name}={path.stem} with it)")


def vouched_kinds(folders: list[str], scenarios: list[str]) -> set[str]:
    """The domain kinds that the user's config folders vouch for: the ``kind`` of each
    of their files ``scenario/<name>.yaml`` for the ``scenarios`` asked about (only
    these files are read)."""
    kinds = set()
    for folder in folders:
        register_config_dir(folder)
        for name in scenarios:
            path = Path(folder) / "scenario" / f"{name}.yaml"
            if "/" not in name and path.is_file():
                kind = read_yaml(path, "scenario file").get("kind")
                kinds |= {kind} if isinstance(kind, str) else set()
    return kinds


def named_modules(overrides: list[str], group: str, folders: list[str] = ()) -> list[str]:
    """The plug-ins of ``group`` (learner, heuristic, oracle) named as modules in
    command-line overrides (``learner=my_package.my_learner``, a sweep
    ``heuristic=util,my_package.my_gate``, or a module ``learner=my_learner`` in a
    ``--config-dir``): every name that is neither built in nor a file
    ``<group>/<name>.yaml`` of ``folders`` or tsc's."""
    names, folders = [], [*folders, config_dir()]
    for arg in overrides:
        key, _, value = arg.partition("=")
        if key.lstrip("+~") == group:
            names += [name for name in value.split(",") if name and name not in BUILTIN[group]
                      and not any((Path(f) / group / f"{name}.yaml").is_file() for f in folders)]
    return names


def register_named(overrides: list[str], folders: list[str] = ()) -> None:
    """Register every learner, gate and oracle the overrides name as a module."""
    for group, find in PLUGINS.items():
        for name in named_modules(overrides, group, folders):
            register_plugin(group, find(name))


def _find_our_plugins() -> None:
    """Hydra finds launchers by listing the ``hydra_plugins`` namespace package, and
    an editable install's namespace lists nothing outside the checkout (setuptools'
    import hook finds modules but cannot list them): add our plugins' folder to it so
    ``hydra/launcher=tsc_batched`` works from any folder."""
    import hydra_plugins
    import hydra_plugins.tsc_launcher as ours

    folder = str(Path(ours.__file__).resolve().parent.parent)
    if folder not in list(hydra_plugins.__path__):
        hydra_plugins.__path__.append(folder)
