"""The native engine's module (``tsc/csrc/fused.cpp``, built at install), behind a
guarded import: without a C++ compiler the install still succeeds, :func:`available`
says so once, and every run uses the Python engines (the same numbers).

The module is built with the limits of :mod:`tsc.core` (``setup.py`` passes them as
macros) and exports the values it was built with; a module built from another
version of tsc is refused here, never half-used.
"""

from __future__ import annotations

import logging

import torch

from tsc import core

log = logging.getLogger("tsc")


def expected_constants() -> dict[str, int]:
    """What the native module must have been built with: :mod:`tsc.core`'s limits,
    the heuristics' and the streams' indices."""
    return {"ABI_VERSION": core.NATIVE_ABI, "MAX_MEMBERS": core.MAX_MEMBERS, "MAX_HORIZON": core.MAX_HORIZON,
            "MAX_ACTIONS": core.MAX_ACTIONS, "MAX_HIDDEN": core.MAX_HIDDEN,
            **{f"HEURISTIC_{name.upper()}": i for i, name in enumerate(core.HEURISTICS)},
            **{f"STREAM_{name.upper()}": i for i, name in enumerate(core.STREAMS)},
            "NUM_STREAMS": len(core.STREAMS)}


def _load():
    try:
        from tsc import _fused
    except ImportError as err:  # built without a compiler
        return None, f"the native module tsc._fused is not built ({err}); install a C++ compiler and reinstall (pip install -e .)"
    built = getattr(_fused, "constants", lambda: {})()
    if built != expected_constants():
        return None, "the native module tsc._fused was built from another version of tsc; rebuild it: pip install -e ."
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


def addr(t: torch.Tensor) -> int:
    """A tensor's buffer address, for the native calls (which never allocate what Python reads)."""
    assert t.is_contiguous(), "native engine buffers must be contiguous"
    return t.data_ptr()
