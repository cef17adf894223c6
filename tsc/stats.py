"""Statistics over a configuration's seeds."""

from __future__ import annotations

import math
from typing import Any

STUCK_PCT = 50.0  # a seed whose test failure is above this is stuck (the lock's sink: 98.5 %)


def seed_mean(values: list[float]) -> float:
    return sum(values) / len(values)


def seed_std(values: list[float]) -> float:
    """The spread reported beside every mean: the sample standard deviation
    (n - 1), as the paper's ±; 0 for a single seed."""
    if len(values) < 2:
        return 0.0
    mean = seed_mean(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def seed_summary(key: str, values: list[float]) -> dict[str, float | list[float]]:
    """A metric with a value per seed as ``metrics.json`` keeps it: ``key`` (the
    mean), ``<key>_std`` and ``<key>_per_seed``."""
    return {key: seed_mean(values), f"{key}_std": seed_std(values), f"{key}_per_seed": values}


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a proportion (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def scalars(metrics: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """A job's metrics that are single numbers, by their ``metrics.json`` names
    (nested counts such as ``test/outcomes`` as ``test/outcomes/landed``); per-seed
    and per-epoch lists, the ``config``, the ``job`` and private entries (``_gifs``) left out."""
    out: dict[str, float] = {}
    for key, value in metrics.items():
        if key.startswith("_") or key in ("config", "job"):
            continue
        if isinstance(value, dict):
            out.update(scalars(value, f"{prefix}{key}/"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[f"{prefix}{key}"] = float(value)
    return out
