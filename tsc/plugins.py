"""What every kind of plug-in shares: found by name, fields declared once.

tsc's objects of study are plug-ins: a domain (:mod:`tsc.domains`), a learner
(:mod:`tsc.learners`), a gate (:mod:`tsc.gates`, the ``heuristic`` config group) and
an oracle (:mod:`tsc.oracles`). Each kind has a registry of built-in modules, and a
config may name any importable module instead; :func:`find_plugin` imports a module
only when the name is built in or the user named it (a name read from a stored config
must be among the ``trusted`` ones).

A gate's or an oracle's schema (a dataclass: its YAML's fields) declares every field
once, with :func:`per_run` or :func:`setting`: its default, a one-line description,
its range or choices. The per-run fields (those that may differ between the runs of a
batch) are read from there by everything else: the run table the engines read
(:class:`tsc.runs.RunTable`), the range checks, the run's description in
``metrics.json``, the report's knob and the native engine's inputs; no field name is
typed a second time.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any, Callable

from tsc.core import ConfigError

KINDS = ("float", "int", "bool", "choice", "choices")  # a list of choices: "choices"


def _field(default: Any, help: str, kind: str | None, low, high, low_open: bool, high_open: bool,
           choices, probe, batch: bool):
    metadata = {"help": help, "kind": kind, "low": low, "high": high, "low_open": low_open,
                "high_open": high_open, "choices": tuple(choices) if choices else None, "probe": probe,
                "per_run": not batch}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def per_run(default: Any, help: str, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False, choices: Collection[str] | None = None,
            probe: dict | None = None, kind: str | None = None):
    """A schema field whose value may differ between the runs of one batch.

    ``low``/``high`` bound a number (``*_open``: the bound itself is refused);
    ``choices``: the values a string (or each string of a list) may take; ``probe``:
    how the generated tests show that the field matters: ``{"values": (a, b)}``,
    two values that must give different numbers, and optionally ``"with"``, other
    fields' values that make it matter (e.g. ``{"decline": True}``)."""
    return _field(default, help, kind, low, high, low_open, high_open, choices, probe, batch=False)


def setting(default: Any, help: str, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False, choices: Collection[str] | None = None,
            kind: str | None = None):
    """A schema field that every run of a batch shares (jobs that differ in it train
    in separate batches, unless it has its default value)."""
    return _field(default, help, kind, low, high, low_open, high_open, choices, None, batch=True)


@dataclass(frozen=True)
class Field:
    """One declared field of a gate's or an oracle's schema (from its metadata)."""

    name: str
    kind: str  # one of KINDS
    default: Any
    help: str
    per_run: bool
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    probe: dict | None = None

    @property
    def dtype(self) -> str:
        """How a run table holds it: float32, int64 or bool (a choice: its index)."""
        return {"float": "float32", "int": "int64", "bool": "bool", "choice": "int64"}.get(self.kind, "none")

    def check(self, value: Any, where: str) -> None:
        """Refuse a value outside the declared range or choices, naming the field."""
        if self.kind in ("float", "int"):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not ok or not math.isfinite(value):
                raise ConfigError(f"{where}={value!r} must be a finite number")
            below = self.low is not None and (value < self.low or (self.low_open and value == self.low))
            above = self.high is not None and (value > self.high or (self.high_open and value == self.high))
            if below or above:
                raise ConfigError(f"{where}={value} is outside {self.range_text()}")
        elif self.kind in ("choice", "choices") and self.choices is not None:
            for v in (value if self.kind == "choices" else [value]):
                if v not in self.choices:
                    raise ConfigError(f"{where}={value!r}: '{v}' is not one of {list(self.choices)}")

    def range_text(self) -> str:
        """The accepted values, as the error messages and the docs say them."""
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"{'(' if self.low_open or self.low is None else '['}{low}, {high}{')' if self.high_open or self.high is None else ']'}"

    def encode(self, value: Any) -> float | int | bool:
        """The value as a run table's number (a choice as its index)."""
        return self.choices.index(value) if self.kind == "choice" else value


def _kind_of(f: dataclasses.Field) -> str:
    declared = f.metadata.get("kind")
    if declared:
        return declared
    if f.metadata.get("choices"):
        return "choices" if isinstance(f.default_factory() if f.default is dataclasses.MISSING else f.default, list) \
            else "choice"
    hint = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    for kind in ("bool", "int", "float"):
        if hint == kind:
            return kind
    return "other"


def fields_of(schema: type) -> tuple[Field, ...]:
    """The declared fields of a schema (those made with :func:`per_run` or :func:`setting`)."""
    out = []
    for f in dataclasses.fields(schema):
        if "per_run" not in f.metadata:
            continue
        m = f.metadata
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        out.append(Field(f.name, _kind_of(f), default, m["help"], m["per_run"], m["low"], m["high"],
                         m["low_open"], m["high_open"], m["choices"], m["probe"]))
    return tuple(out)


class Plugin:
    """A declared gate or oracle: its ``name``, its config ``schema`` (a dataclass
    whose fields are declared with :func:`per_run` and :func:`setting`), a
    ``version`` (bumped when its semantics change, so that a native build of another
    version is not used for it), ``native``: whether tsc's native engine is expected to
    implement it (its built-in C++ copy; the generated tests fail where the native
    module does not claim it), ``label``: how the report names it, and
    ``probe_context``: the settings under which its fields matter in the generated
    tests (a gate that asks often enough for ``at_test`` and ``budget`` to tell). A module that
    draws random numbers keeps them in its ``streams`` (name -> CounterRNG), which
    the loop reseeds from the run's seed, the phase and the copy."""

    group: str  # the config group: "heuristic" or "oracle"
    name: str
    schema: type
    version: int = 1
    native: bool = False
    label: str = ""
    probe_context: dict[str, Any] = {}  # fields the generated tests set in every probe of this plug-in (below its fields')

    @property
    def fields(self) -> tuple[Field, ...]:
        return fields_of(self.schema)

    @property
    def run_fields(self) -> tuple[Field, ...]:
        """The fields that may differ between the runs of a batch."""
        return tuple(f for f in self.fields if f.per_run)

    def check(self, cfg: Any) -> None:
        """Refuse values outside the declared ranges; a plug-in adds its own cross-field checks."""
        for f in self.fields:
            f.check(getattr(cfg, f.name), f"{self.group}.{f.name}")

    def batch_key(self, cfg: Any) -> dict[str, Any]:
        """The batch-level settings a job's runs cannot share a batch across: those
        that differ from their defaults."""
        return {f.name: getattr(cfg, f.name) for f in self.fields if not f.per_run and getattr(cfg, f.name) != f.default}

    def describe(self, cfg: Any) -> dict[str, Any]:
        """The per-run settings, as a run's ``metrics.json`` records them."""
        return {f.name: getattr(cfg, f.name) for f in self.run_fields}


def find_plugin(kind: str, name: str, builtin: dict[str, str], attribute: str, cls: type,
                trusted: Collection[str] | None = None, error: Callable[[str], Exception] = ConfigError,
                option: str | None = None, example: str | None = None) -> Any:
    """The plug-in of ``kind`` (e.g. "learner") named ``name``: a built-in name (a key of
    ``builtin``, the value its module) or a module path, whose module defines
    ``attribute`` (e.g. ``LEARNER``), an instance of ``cls``.

    ``trusted``: for a name read from a stored config (a checkpoint, a run folder),
    which a shared folder can write: the module paths the user named; any other module
    is refused, never imported (importing runs its code). ``option``: how the user
    names one they trust (default ``<kind>=<name>``); ``example``: how a config names
    one of theirs (default ``<kind>=my_package.my_<kind>``)."""
    option = option or f"add {kind}={name}"
    example = example or f"{kind}=my_package.my_{kind}"
    if trusted is not None and name not in builtin and name not in trusted:
        raise error(f"the stored config names {kind} '{name}', not a built-in one {sorted(builtin)}: tsc imports a "
                    f"{kind} module only when you name it; if you trust it, {option}")
    path = builtin.get(name, name)
    try:
        module = importlib.import_module(path)
    except ImportError as err:
        if name not in builtin and err.name and path.startswith(err.name):
            raise error(f"unknown {kind} '{name}': choose one of {sorted(builtin)} or name an importable module that "
                        f"defines {attribute} (e.g. {example})") from None
        raise
    plugin = getattr(module, attribute, None)
    if not isinstance(plugin, cls):
        raise error(f"{kind} '{name}': module {path} defines no {attribute} (an instance of "
                    f"{cls.__module__}.{cls.__qualname__})")
    return plugin


def typed_config(value: Any, schema_of: Callable[[str], type], default: str) -> Any:
    """A plug-in's config as its schema's dataclass: None gives the ``default``
    plug-in's; a mapping (a config made without Hydra, a DictConfig) is typed by its
    ``name``, each value checked against the schema's types (an unknown key refused)."""
    if value is None:
        return schema_of(default)()
    if isinstance(value, Mapping):
        from omegaconf import OmegaConf

        schema = schema_of(value.get("name") or default)
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), dict(value)))
    return value
