"""Statistics over a configuration's seeds."""

from __future__ import annotations

import math


def seed_mean(values: list[float]) -> float:
    return sum(values) / len(values)


def seed_std(values: list[float]) -> float:
    """The spread over seeds reported beside every mean (population std)."""
    mean = seed_mean(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
