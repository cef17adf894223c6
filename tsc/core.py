"""The vocabulary every layer of tsc shares: names, limits and the per-run results.

This module imports nothing of tsc's but :mod:`tsc.rng`. The limits the native
engine also knows (``tsc/csrc/fused.cpp``) are defined here once: ``setup.py``
compiles them into the native module (as macros read from this file), the module
exports the values it was built with, and :mod:`tsc.native` refuses a module whose
values differ (a test checks it too). Which gates, oracles and random streams the
native module implements it declares itself (:func:`tsc.native.claims`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from tsc.rng import derive_keys, stream_id

# -- names --------------------------------------------------------------------
# The answer tables a domain gives its oracles (what each kind of knowledge answers),
# in the order of the tables' first dimension (tsc.oracles.tables).
TABLES = ("teacher", "expert", "adversary")
# The random streams every execution draws from; gates and oracles add their own
# (tsc.plugins.Plugin.streams). A stream is keyed by its name, never by its position.
STREAMS = ("learner", "env", "oracle", "random")

# -- limits (compiled into the native engine) ---------------------------------
NATIVE_ABI = 7  # the native module's calling convention (not its gates or oracles: it declares those)
MAX_MEMBERS = 4  # oracles in a panel
MAX_HORIZON = 32  # steps a followed answer is judged over
MAX_ACTIONS = 16  # the control's actions the native loops handle
MAX_HIDDEN = 64  # the largest learner hidden size the native loops handle


class ConfigError(ValueError):
    """A config value outside what the experiment accepts (exit status 2)."""


class AnswerError(RuntimeError):
    """A person's run that cannot go on: the answers stopped, or do not belong to it.
    The message is one line saying what and how to go on; ``exit_code`` is the exit
    status for it (2: bad or missing input)."""

    exit_code = 2


class AnswersInterrupted(AnswerError):
    """The person stopped the run (Ctrl-C)."""

    exit_code = 130


@dataclass
class RunResult:
    train_failure_pct_per_epoch: list[float] = field(default_factory=list)
    train_queries_per_epoch: list[float] = field(default_factory=list)
    train_steps_per_epoch: list[float] = field(default_factory=list)
    test_failure_pct: float = 0.0
    test_queries_per_execution: float = 0.0
    test_queries_per_200_steps: float = 0.0
    test_total_reward: float = 0.0
    test_outcomes: dict[str, int] = field(default_factory=dict)
    train_trust_per_epoch: list[list[float]] = field(default_factory=list)  # per epoch, each member's trust


@dataclass
class Execution:
    """What one execution of every copy produced (flat over runs x copies)."""

    failures: torch.Tensor
    queries: torch.Tensor
    steps: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor  # the episode ended by itself (not by the step limit)
    landed: torch.Tensor  # ... and the lander came to rest (Lunar Lander)


def trust_means(trust: torch.Tensor) -> torch.Tensor:
    """A panel member's trust: the mean of its Beta(1 + successes, 1 + failures),
    ``trust[..., member, (successes, failures)] -> [..., member]``."""
    return (trust[..., 0].double() + 1) / (trust[..., 0].double() + trust[..., 1].double() + 2)


def stream(seeds: torch.Tensor, name: str, copies: int = 1) -> torch.Tensor:
    """Per-copy keys for a named stream: depend on the run's seed and copy index only."""
    copy = torch.arange(copies).repeat(len(seeds))
    return derive_keys(seeds.repeat_interleave(copies), stream_id(name), copy)


def stream_ids(phase: str, names) -> list[int]:
    """The ids of the streams ``names``, in order, in ``phase``."""
    return [stream_id(f"{phase}/{name}") for name in names]
