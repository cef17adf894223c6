"""Counter-based random numbers, one independent stream per environment.

A run's random draws must depend only on its own seed, never on which other runs
share its batch: that is what lets a sweep train hundreds of runs side by side and
still give every run exactly the numbers it gives alone. A shared
``torch.Generator`` cannot do that (the draws of run 3 would depend on how many
runs come before it), so each stream is a SplitMix64 hash of
``(key, counter)`` evaluated element-wise in int64 arithmetic.
"""

from __future__ import annotations

import torch

_GOLDEN = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed int64
_MIX1 = -4658895280553007687  # 0xBF58476D1CE4E5B9
_MIX2 = -7723592293110705685  # 0x94D049BB133111EB


def _shr(z: torch.Tensor, k: int) -> torch.Tensor:
    """Logical right shift of int64 (torch's ``>>`` is arithmetic)."""
    return (z >> k) & ((1 << (64 - k)) - 1)


def mix64(z: torch.Tensor) -> torch.Tensor:
    """SplitMix64's finaliser: a bijective, well-avalanching int64 hash."""
    z = (z ^ _shr(z, 30)) * _MIX1
    z = (z ^ _shr(z, 27)) * _MIX2
    return z ^ _shr(z, 31)


def derive_keys(seed: int | torch.Tensor, *salts: int | torch.Tensor) -> torch.Tensor:
    """Hash a seed and any number of integer salts (stream name, run, execution)."""
    z = mix64(torch.as_tensor(seed, dtype=torch.int64) * _GOLDEN + 0x5DEECE66D)
    for salt in salts:
        z = mix64(z + torch.as_tensor(salt, dtype=torch.int64) * _GOLDEN + 1)
    return z


def stream_id(name: str) -> int:
    """A stable integer for a stream name (Python's ``hash`` is salted per process)."""
    value = 0
    for ch in name.encode():
        value = (value * 131 + ch) % (1 << 61)
    return value


class CounterRNG:
    """Element-wise uniform draws from per-element keys.

    ``keys`` has the batch shape; every call to :meth:`uniform` advances one shared
    counter, so a batch that makes the same sequence of calls gives each element the
    same numbers whatever else is in the batch. Draws are hashed ``block`` counters
    at a time (one vectorised call instead of one per step).
    """

    def __init__(self, keys: torch.Tensor, block: int | None = None):
        self.fixed_block = block
        self.reseed(keys)

    def reseed(self, keys: torch.Tensor) -> None:
        self.keys = keys.to(torch.int64)
        # small batches amortise the hash over many draws; large ones stay in cache
        self.block = self.fixed_block or int(max(1, min(64, (1 << 16) // max(1, self.keys.numel()))))
        self.counter = 0
        self._cache = None
        self._start = 0  # the counter of the cache's first draw

    def uniform(self) -> torch.Tensor:
        """Floats in (0, 1], shape ``keys.shape``: the hash of (key, draw number)."""
        if self._cache is None or not self._start <= self.counter < self._start + self.block:
            self._start = self.counter
            counters = torch.arange(self.counter + 1, self.counter + 1 + self.block, dtype=torch.int64)
            z = self.keys.unsqueeze(0) + (counters * _GOLDEN).unsqueeze(-1)  # [block, *keys.shape]
            # one xorshift-multiply round: the keys are already SplitMix64 hashes
            z = (z ^ _shr(z, 31)) * _MIX2
            self._cache = (_shr(z, 40) + 1).to(torch.float32) * (1.0 / (1 << 24))
        u = self._cache[self.counter - self._start]
        self.counter += 1
        return u

    def advance(self, draws: int) -> int:
        """Hand the next ``draws`` draws to native code (tsc/csrc/fused.cpp hashes
        the same (key, draw number)); returns the count of draws made before them."""
        start = self.counter
        self.counter += draws
        return start

    def choice_from(self, enabled: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
        """A uniform pick from per-element lists: ``enabled[i, :counts[i]]``."""
        k = ((self.uniform() * counts).ceil().to(torch.long) - 1).clamp(min=0)  # u in (0, 1]: k in [0, count)
        return enabled.gather(-1, k.unsqueeze(-1)).squeeze(-1)

    def choice(self, mask: torch.Tensor) -> torch.Tensor:
        """A uniformly drawn index among the True entries of ``mask`` (last dim)."""
        counts = mask.sum(-1)
        u = self.uniform()
        k = torch.clamp((u * counts).ceil().long() - 1, min=0)
        return (mask.long().cumsum(-1) <= k.unsqueeze(-1)).sum(-1).clamp(max=mask.shape[-1] - 1)

    def categorical(self, probs: torch.Tensor) -> torch.Tensor:
        """An index drawn from ``probs`` (last dim, need not be normalised)."""
        cdf = probs.cumsum(-1)
        target = self.uniform().unsqueeze(-1) * cdf[..., -1:]
        return (cdf < target).sum(-1).clamp(max=probs.shape[-1] - 1)
