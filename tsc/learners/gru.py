"""``learner=gru``: a recurrent network (a GRU cell and a linear head) per run over
what the control sees and its last action's outcome (:mod:`tsc.learners.network`);
its hidden state resets at every execution."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from tsc.core import ConfigError
from tsc.learners.network import NetworkConfig, NetworkPlugin


@dataclass
class GRUConfig(NetworkConfig):
    """``hidden_size``: the GRU's state."""

    name: str = "gru"
    hidden_size: int = 32


class GRUNetwork(nn.Module):
    def __init__(self, inputs: int, hidden: int, actions: int):
        super().__init__()
        self.cell = nn.GRUCell(inputs, hidden)
        self.head = nn.Linear(hidden, actions)

    def forward(self, x: torch.Tensor, hidden: torch.Tensor | None):
        hidden = self.cell(x, hidden)
        return self.head(hidden), hidden


class GRULearner(NetworkPlugin):
    name = "gru"
    schema = GRUConfig

    def check(self, cfg: GRUConfig) -> None:
        super().check(cfg)
        if cfg.hidden_size < 1:
            raise ConfigError(f"learner.hidden_size={cfg.hidden_size} must be >= 1")

    def network(self, cfg: GRUConfig, inputs: int, actions: int) -> nn.Module:
        return GRUNetwork(inputs, cfg.hidden_size, actions)


LEARNER = GRULearner()
