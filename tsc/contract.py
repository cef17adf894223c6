"""What a domain's hooks must return, checked where tsc reads it.

A domain's code (docs: domains.md) hands tsc tensors that both loops index with,
the native one without bounds checks: a float ``black_box_state`` or a ``[3, 2]``
answer table would crash the process there, or fail deep inside TorchRL. So every
hook's output is checked once, at the boundary where tsc takes it (the env's hooks
in :class:`tsc.envs.episodes.EpisodeEnv`, the control's view in
:class:`~tsc.envs.episodes.ControlStateTransform`, the trainer's ``oracle_tables``
before a loop is built), and a wrong one is a :class:`HookError`: one line that names
the hook and what it must return.
"""

from __future__ import annotations

from typing import Iterable

import torch

from tsc.core import TABLES, ConfigError

DOCS = "docs/domains.md, 'The hooks'"


class HookError(ConfigError):
    """A domain hook that is missing or returned what the hooks' contract does not allow (exit status 2)."""


def _shape(shape: Iterable[int]) -> str:
    return "[" + ", ".join(str(s) for s in shape) + "]"


def _tensor(dtype: torch.dtype, shape: Iterable[int]) -> str:
    name = str(dtype).removeprefix("torch.")
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name} tensor of shape {_shape(shape)}"


def _wanted(dtype: torch.dtype, shape: tuple[int, ...], below: int | None) -> str:
    return _tensor(dtype, shape) + (f" with values in [0, {below})" if below is not None else "")


def expect(hook: str, name: str, value, dtype: torch.dtype, shape: tuple[int, ...],
           below: int | None = None) -> torch.Tensor:
    """``value`` if it is a tensor of ``dtype`` and ``shape`` (and, with ``below``,
    of values in ``[0, below)``); else a :class:`HookError` naming ``hook`` and ``name``."""
    if not isinstance(value, torch.Tensor):
        got = type(value).__name__
    elif value.dtype != dtype or value.shape != shape:
        got = _tensor(value.dtype, value.shape)
    elif below is not None and value.numel():
        values = value.numpy(force=True)  # cheaper than torch's reductions on the few values of a step
        low, high = int(values.min()), int(values.max())
        if low >= 0 and high < below:
            return value
        got = f"values in [{low}, {high}]"
    else:
        return value
    raise HookError(f"{hook} returned {name} as {got}; it must be {_wanted(dtype, shape, below)} ({DOCS})")


def expect_keys(hook: str, out, keys: Iterable[str]) -> dict:
    """``out`` if it is a dict holding every one of ``keys``."""
    if not isinstance(out, dict):
        raise HookError(f"{hook} returned a {type(out).__name__}; it must return a dict of tensors ({DOCS})")
    missing = [key for key in keys if key not in out]
    if missing:
        raise HookError(f"{hook} returned no {', '.join(repr(k) for k in missing)} (it returned {sorted(out)}); "
                        f"it must return {sorted(keys)} ({DOCS})")
    return out


def require_hooks(obj, base: type, hooks: Iterable[str]) -> None:
    """A :class:`HookError` if ``obj``'s class leaves out one of ``base``'s ``hooks``."""
    missing = [name for name in hooks if getattr(type(obj), name) is getattr(base, name)]
    if missing:
        raise HookError(f"{type(obj).__name__} does not define the domain hook(s) {', '.join(missing)} "
                        f"(a subclass of {base.__name__} must; {DOCS})")


def check_oracle_tables(trainer) -> torch.Tensor:
    """The trainer's ``oracle_tables``, checked: a bool tensor ``[oracle,
    control_state, black_box_state, action]``, one table per oracle of
    :data:`~tsc.core.TABLES`, over the trainer's control states and actions (and its
    ``black_box_states``, where it declares them)."""
    tables = trainer.oracle_tables
    dims = [len(TABLES), trainer.num_states, getattr(trainer, "black_box_states", None), trainer.num_actions]
    fits = (isinstance(tables, torch.Tensor) and tables.dtype == torch.bool and tables.dim() == 4
            and all(d is None or s == d for s, d in zip(tables.shape, dims)))
    if not fits:
        got = _tensor(tables.dtype, tables.shape) if isinstance(tables, torch.Tensor) else type(tables).__name__
        shape = _shape("n" if d is None else d for d in dims)
        raise HookError(f"{type(trainer).__name__}.oracle_tables is {got}; it must be a bool tensor [oracle, "
                        f"control_state, black_box_state, action] of shape {shape}, one answer table per oracle of "
                        f"{list(TABLES)} (tsc.oracles.tables.restriction_answer_tables builds them; {DOCS})")
    return tables
