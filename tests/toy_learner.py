"""A learner of one's own, outside tsc (the docs' "Adding a learner" example): a
softmax policy linear in what the control sees, trained by plain SGD with the
paper's rule. Named on the command line by its module path:

    python -m tsc.train learner=tests.toy_learner scenario=strategy
"""

from dataclasses import dataclass

from torch import nn

from tsc.learners.network import FeedForward, NetworkConfig, NetworkPlugin


@dataclass
class LinearConfig(NetworkConfig):
    name: str = "tests.toy_learner"
    optimizer: str = "sgd"
    lr: float = 0.5


class LinearLearner(NetworkPlugin):
    name = "tests.toy_learner"
    schema = LinearConfig

    def network(self, cfg: LinearConfig, inputs: int, actions: int) -> nn.Module:
        return FeedForward(nn.Linear(inputs, actions))


LEARNER = LinearLearner()
