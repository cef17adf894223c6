"""The native engine's module (``tsc/csrc/fused.cpp``, built at install), behind a
guarded import: without a C++ compiler the install still succeeds, :func:`available`
says so once, and every run uses the Python engines (the same numbers).

The module is built with the limits of :mod:`tsc.core` (``setup.py`` passes them as
macros) and exports the values it was built with; a module built with other limits,
or for another calling convention (``NATIVE_ABI``), is refused here, never half-used.
Which gates, oracles, per-run fields and random streams it implements the module
declares itself (:func:`claims`): a module built from an older ``fused.cpp`` serves
what it declares, and a batch with anything else runs on the general loop.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from tsc import core

log = logging.getLogger("tsc")
SOURCE = Path(__file__).resolve().parent / "csrc" / "fused.cpp"


def expected_constants() -> dict[str, int]:
    """What the native module must have been built with: :mod:`tsc.core`'s limits
    and calling convention."""
    return {"ABI_VERSION": core.NATIVE_ABI, "MAX_MEMBERS": core.MAX_MEMBERS, "MAX_HORIZON": core.MAX_HORIZON,
            "MAX_ACTIONS": core.MAX_ACTIONS, "MAX_HIDDEN": core.MAX_HIDDEN}


def source_hash(text: bytes) -> str:
    """The hash ``setup.py`` compiles into the module from ``fused.cpp``'s text."""
    return hashlib.sha256(text).hexdigest()[:16]


def _load():
    try:
        from tsc import _fused
    except ImportError as err:  # built without a compiler
        return None, f"the native module tsc._fused is not built ({err}); install a C++ compiler and reinstall (pip install -e .)"
    built = getattr(_fused, "constants", lambda: {})()
    if built != expected_constants():
        return None, ("the native module tsc._fused was built with other limits or another calling convention; "
                      "rebuild it: pip install -e .")
    return _fused, None


module, MISSING = _load()
_warned = False


def available() -> bool:
    """Whether the native module is importable and current; warns once per process if not."""
    global _warned
    if module is None and not _warned:
        log.warning(f"[tsc] learner.engine=fused: {MISSING}; using learner.engine=forward instead")
        _warned = True
    return module is not None


def stale() -> bool | None:
    """Whether the module was built from another ``fused.cpp`` than this checkout's
    (None: no source here to compare with, as in a wheel, or no module)."""
    if module is None or not SOURCE.is_file():
        return None
    return module.source_hash() != source_hash(SOURCE.read_bytes())


@dataclass(frozen=True)
class Claim:
    """What the native module implements of one gate or oracle: its ``id`` (what the
    native code is passed for a run), the ``version`` of its semantics, and its per-run
    ``fields`` (name -> "float", "int", "bool", or the list of the choices it takes)."""

    id: int
    version: int
    fields: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Claims:
    gates: dict[str, Claim]
    oracles: dict[str, Claim]
    streams: tuple[str, ...]  # the streams it draws from, in the order it reads their ids

    def of(self, group: str) -> dict[str, Claim]:
        return self.gates if group == "heuristic" else self.oracles


_claims: Claims | None = None


def claims() -> Claims:
    """What the native module implements (empty without one)."""
    global _claims
    if _claims is None:
        raw = module.claims() if module is not None else {"gates": {}, "oracles": {}, "streams": []}
        parse = lambda group: {name: Claim(c["id"], c["version"], dict(c["fields"])) for name, c in raw[group].items()}
        _claims = Claims(parse("gates"), parse("oracles"), tuple(raw["streams"]))
    return _claims


def unclaimed(plugin, cfg, group: str) -> str | None:
    """Why the native module cannot run a run's gate or oracle ``plugin`` with config
    ``cfg`` (None: it can): not implemented, another version, or a per-run field (or a
    field's value) it does not implement."""
    claim = claims().of(group).get(plugin.name)
    if claim is None:
        return f"{group}={plugin.name} (not in the native module)"
    if claim.version != plugin.version:
        return f"{group}={plugin.name} (the native module implements version {claim.version}, tsc's is {plugin.version})"
    for f in plugin.run_fields:
        kind = claim.fields.get(f.name)
        if kind is None:
            return f"{group}.{f.name} (a field of {plugin.name} the native module does not implement)"
        if isinstance(kind, (list, tuple)):
            value = getattr(cfg, f.name)
            for v in (value if isinstance(value, (list, tuple)) else [value]):
                if v not in kind:
                    return f"{group}.{f.name}={v} (the native module implements {list(kind)})"
    for f in plugin.fields:  # a batch-level choice the native code implements only some values of
        kind = claim.fields.get(f.name)
        if not f.per_run and isinstance(kind, (list, tuple)) and getattr(cfg, f.name) not in kind:
            return f"{group}.{f.name}={getattr(cfg, f.name)} (the native module implements {list(kind)})"
    return None


def encode_fields(table, group: str) -> dict[str, torch.Tensor]:
    """Every per-run field the native module reads for ``group`` (the union over its
    claims), as the arrays it reads (``<group>.<field>``: float32, int64, or uint8 for a
    bool; a choice as its index in the claim's list), 0 for the runs that do not use it."""
    kinds: dict[str, Any] = {}
    for claim in claims().of(group).values():
        kinds.update(claim.fields)
    out = {}
    for name, kind in kinds.items():
        if isinstance(kind, (list, tuple)):  # a choice: its index in the native list
            values = [kind.index(getattr(r.config(group), name)) if hasattr(r.config(group), name)
                      and isinstance(getattr(r.config(group), name), str) else 0 for r in table.runs]
            out[f"{group}.{name}"] = torch.tensor(values, dtype=torch.int64)
            continue
        dtype = {"float": "float32", "int": "int64", "bool": "bool"}[kind]
        tensor = table.values(group, name, dtype) if table.field(group, name) is not None else \
            torch.zeros(len(table.runs), dtype=getattr(torch, dtype))
        out[f"{group}.{name}"] = tensor.to(torch.uint8) if kind == "bool" else tensor.to(getattr(torch, dtype))
    return out


def addr(t: torch.Tensor) -> int:
    """A tensor's buffer address, for the native calls (which never allocate what Python reads)."""
    assert t.is_contiguous(), "native engine buffers must be contiguous"
    return t.data_ptr()
