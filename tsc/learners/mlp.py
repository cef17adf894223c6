"""``learner=mlp``: a feed-forward network (TorchRL's ``MLP``) per run over what
the control sees and its last action's outcome (:mod:`tsc.learners.network`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from torch import nn

from tsc.core import ConfigError
from tsc.learners.network import FeedForward, NetworkConfig, NetworkPlugin

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


@dataclass
class MLPConfig(NetworkConfig):
    """``hidden_sizes``: the hidden layers' widths; ``activation``: tanh, relu or elu."""

    name: str = "mlp"
    hidden_sizes: List[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"


class MLPLearner(NetworkPlugin):
    name = "mlp"
    schema = MLPConfig

    def check(self, cfg: MLPConfig) -> None:
        super().check(cfg)
        if cfg.activation not in ACTIVATIONS:
            raise ConfigError(f"learner.activation='{cfg.activation}' is unknown; choose one of {list(ACTIVATIONS)}")
        if any(size < 1 for size in cfg.hidden_sizes):
            raise ConfigError(f"learner.hidden_sizes={list(cfg.hidden_sizes)}: every layer needs >= 1 unit")

    def network(self, cfg: MLPConfig, inputs: int, actions: int) -> nn.Module:
        from torchrl.modules import MLP

        return FeedForward(MLP(in_features=inputs, out_features=actions, num_cells=list(cfg.hidden_sizes),
                               activation_class=ACTIVATIONS[cfg.activation]))


LEARNER = MLPLearner()
