"""Hydra's ConfigStore: every schema a config group's YAML files extend.

The train schema, the logger schema and each built-in plug-in's schema — a domain's scenario schema
(``schema/scenario/<kind>``), a learner's (``schema/learner/<name>``), a gate's
(``schema/heuristic/<name>``) and an oracle's (``schema/oracle/<name>``) — are
stored in their own ``schema`` group, out of the option lists of the groups they
type. :func:`register_plugin` stores a learner, gate or oracle named by module path
as an option of its group itself, so ``heuristic=my_package.my_gate`` composes like a
built-in one.
"""

from __future__ import annotations

from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from tsc.config import LoggerConfig, TrainConfig, short_dirname
from tsc.domains import builtin_domains
from tsc.gates import builtin_gates, gate_for
from tsc.learners import builtin_learners, learner_for
from tsc.oracles import builtin_oracles, oracle_for

PLUGINS = {"learner": learner_for, "heuristic": gate_for, "oracle": oracle_for}  # the groups named by module path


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


def register_plugin(group: str, plugin) -> None:
    """A learner, gate or oracle from outside tsc (``<group>=<module path>``) as an
    option of its group: its schema with its name filled in."""
    ConfigStore.instance().store(group=group, name=plugin.name, node=plugin.schema(name=plugin.name))


def register_config_dir(folder: str) -> set[str]:
    """A config folder of the user's (``--config-dir``): its modules become importable
    (a ``kind: my_domain`` or ``learner: my_learner`` module beside its YAML files, also
    in a sweep's worker processes), and the schema of every domain and learner its
    scenario and learner files name is stored as ``schema/scenario/<kind>`` or
    ``schema/learner/<name>``, so their files type-check at composition as the
    built-in ones do (``defaults: [/schema/scenario/<kind>@_here_, _self_]``).
    Returns the module paths its files name: the user's, so trusted."""
    import os
    import sys

    import yaml

    from tsc.domains import BUILTIN as DOMAINS
    from tsc.domains import domain_for
    from tsc.learners import BUILTIN as LEARNERS
    from tsc.scenarios import ScenarioError, check_scenario_file

    root = str(Path(folder).resolve())
    if root not in sys.path:
        sys.path.insert(0, root)
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
        _find_our_plugins()  # a namespace package recomputes its path when sys.path changes
    from tsc.gates import BUILTIN as GATES
    from tsc.oracles import BUILTIN as ORACLES

    cs, named = ConfigStore.instance(), set()
    for group, key, builtin in (("scenario", "kind", DOMAINS), ("learner", "name", LEARNERS),
                                ("heuristic", "name", GATES), ("oracle", "name", ORACLES)):
        for path in sorted(Path(root, group).glob("*.yaml")):
            try:
                check_scenario_file(path)  # read safely: no equal keys, no alias bomb
            except ScenarioError:
                continue  # refused with its own line when a command names it
            name = (yaml.safe_load(path.read_text()) or {}).get(key)
            if not isinstance(name, str) or name in builtin:
                continue
            named.add(name)
            plugin = domain_for(name) if group == "scenario" else PLUGINS[group](name)
            cs.store(group=f"schema/{group}", name=name, node=plugin.schema)
    return named


def named_modules(overrides: list[str], group: str) -> list[str]:
    """The plug-ins of ``group`` (learner, heuristic, oracle) named by module path in
    command-line overrides (``learner=my_package.my_learner``, or a sweep
    ``heuristic=util,my_package.my_gate``)."""
    names = []
    for arg in overrides:
        key, _, value = arg.partition("=")
        if key.lstrip("+~") == group:
            names += [name for name in value.split(",") if "." in name]
    return names


def register_named(overrides: list[str]) -> None:
    """Register every learner, gate and oracle the overrides name by module path."""
    for group, find in PLUGINS.items():
        for name in named_modules(overrides, group):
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
