"""Query heuristics (the paper's §IV; docs: model.md): when the control asks the oracle.

Each heuristic is a TensorDictModule that writes its wish to query under
``("gate", "wants")`` and the quantity it decided on (information gain, confidence,
Q-values). :class:`QueryGate` holds one module per heuristic present in a batch and
a per-run heuristic index, so runs with different heuristics, thresholds and
``at_test`` settings share one batched computation; it applies ``at_test`` and the
per-execution query budget and writes the decision to ``("gate", "query")``.
:class:`ActionSelector` then writes the executed ``action``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tsc.core import HEURISTICS


class NeverQuery(TensorDictModuleBase):
    """``none`` (No Oracle) and ``random``: never ask."""

    in_keys = [("learner", "action")]
    out_keys = [("gate", "wants")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("gate", "wants"), torch.zeros(td.batch_size, dtype=torch.bool))
        return td


class AlwaysQuery(TensorDictModuleBase):
    """``always``: ask at every step."""

    in_keys = [("learner", "action")]
    out_keys = [("gate", "wants")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(("gate", "wants"), torch.ones(td.batch_size, dtype=torch.bool))
        return td


class QueryGate(TensorDictModuleBase):
    """Per-run dispatch over heuristic modules, plus ``at_test`` and the budget.

    ``kind[r]`` indexes :data:`HEURISTICS`; ``at_test[r]`` lets run ``r`` query
    during test; ``budget[r]`` caps queries per execution (``-1``: unlimited).
    """

    in_keys = [("learner", "action")]
    out_keys = [("gate", "query")]

    def __init__(self, modules: dict[str, TensorDictModuleBase], kind: torch.Tensor, at_test: torch.Tensor, budget: torch.Tensor):
        super().__init__()
        self.heuristics = torch.nn.ModuleDict(modules)
        self.kind = kind.long()
        self.at_test = at_test.bool()
        self.budget = budget.long()
        self.begin(1, testing=False)

    def begin(self, copies: int, testing: bool) -> None:
        """A new execution of ``copies`` copies per run: budgets restart."""
        self.used = torch.zeros(len(self.kind) * copies, dtype=torch.long)
        self.kind_copy = self.kind.repeat_interleave(copies)
        self.allowed_copy = self.at_test.repeat_interleave(copies) | (not testing)
        self.budget_copy = self.budget.repeat_interleave(copies)
        for module in self.heuristics.values():
            if hasattr(module, "begin"):
                module.begin(copies, testing)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        wants = torch.zeros(td.batch_size, dtype=torch.bool)
        for name, module in self.heuristics.items():
            module(td)
            wants = torch.where(self.kind_copy == HEURISTICS.index(name), td["gate", "wants"], wants)
        within = (self.budget_copy < 0) | (self.used < self.budget_copy)
        query = wants & self.allowed_copy & within
        self.used = self.used + query.long()
        td.set(("gate", "wants"), wants)
        td.set(("gate", "query"), query)
        return td


class ActionSelector(TensorDictModuleBase):
    """The executed action: the oracle's answer on a query (unless the control
    declines it, ``("oracle", "followed")``), else the learned one; runs flagged
    ``uniform`` (the Random baseline) take a uniform enabled action."""

    in_keys = [("learner", "action"), ("oracle", "action"), ("gate", "query"), "action_mask"]
    out_keys = ["action"]

    def __init__(self, uniform: torch.Tensor, rng):
        super().__init__()
        self.uniform = uniform.bool()
        self.rng = rng
        self.set_copies(1)

    def set_copies(self, copies: int) -> None:
        self.uniform_copy = self.uniform.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        followed = td.get(("oracle", "followed"), None)  # a panel's control may decline an answer
        query = td["gate", "query"] if followed is None else td["gate", "query"] & followed
        action = torch.where(query, td["oracle", "action"], td["learner", "action"])
        uniform = self.rng.choice(td["action_mask"])
        action = torch.where(self.uniform_copy, uniform, action)
        td.set("action", action)
        return td


def entropy_bits(p: torch.Tensor) -> torch.Tensor:
    return -(p * torch.log2(p.clamp_min(1e-30))).sum(-1)


class ThresholdGate(TensorDictModuleBase):
    """A gate deciding on a per-run threshold ``beta`` (entropy, util)."""

    def __init__(self, beta: torch.Tensor):
        super().__init__()
        self.beta = beta.float()
        self.begin(1, False)

    def begin(self, copies: int, testing: bool) -> None:
        self.beta_copy = self.beta.repeat_interleave(copies)


class EntropyGate(ThresholdGate):
    """``entropy``: query iff IG(s) = H(s) - H(s|q) > beta (paper §IV-A, log base 2).

    H(s) is the entropy of the learner's action distribution. H(s|q) = Σ_o p(s,o)
    H(a|o) over every answer o of the alphabet, with p(s,o) the network's softmax
    estimate: an answer the control can execute fixes its action (H = 0), one it
    cannot leaves it a uniform draw from its enabled set (H = log2 |en_C(s)|).
    """

    in_keys = [("learner", "probs"), ("learner", "output"), "action_mask"]
    out_keys = [("gate", "wants"), ("gate", "info_gain")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        mask = td["action_mask"]
        h_now = entropy_bits(td["learner", "probs"])
        h_unexecutable = torch.log2(mask.sum(-1).float())
        h_query = (td["learner", "output"] * (~mask)).sum(-1) * h_unexecutable
        gain = h_now - h_query
        td.set(("gate", "info_gain"), gain)
        td.set(("gate", "wants"), gain > self.beta_copy)
        return td


class UtilityGate(ThresholdGate):
    """``util``: keep the learned action iff its probability > beta, else query.

    A run flagged ``weighted`` (``heuristic.weighted``) asks instead when the expected
    cost of the learned action being wrong, ``Σ_{b≠a} p(b)·w(b)`` with ``w`` the
    learner's ``action_weights`` (``[A]``; None: all 1), is at least ``1 - beta``: an
    action whose miss costs 10 times as much makes the control ask at a tenth of the
    doubt. The sum runs over the actions in order, as the native loop's does.
    """

    in_keys = [("learner", "probs"), ("learner", "action")]
    out_keys = [("gate", "wants"), ("gate", "confidence")]

    def __init__(self, beta: torch.Tensor, weighted: torch.Tensor | None = None, action_weights: torch.Tensor | None = None):
        self.weighted = torch.zeros(len(beta), dtype=torch.bool) if weighted is None else weighted.bool()
        self.action_weights = action_weights
        super().__init__(beta)

    def begin(self, copies: int, testing: bool) -> None:
        super().begin(copies, testing)
        self.weighted_copy = self.weighted.repeat_interleave(copies)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        probs, learned = td["learner", "probs"], td["learner", "action"]
        confidence = probs.gather(-1, learned.unsqueeze(-1)).squeeze(-1)
        wants = confidence <= self.beta_copy
        if bool(self.weighted_copy.any()):
            risk = torch.zeros_like(confidence)
            for a in range(probs.shape[-1]):
                cost = probs[..., a] if self.action_weights is None else probs[..., a] * self.action_weights[a]
                risk = risk + torch.where(learned == a, torch.zeros_like(cost), cost)
            wants = torch.where(self.weighted_copy, risk >= 1.0 - self.beta_copy, wants)
        td.set(("gate", "confidence"), confidence)
        td.set(("gate", "wants"), wants)
        return td
