"""Learners as plug-ins: the control's learning agent, chosen by ``learner=<name>``.

The paper's learner "can be replaced by any other learning agent that can process
the states and actions of the system and output a recommendation for the next
action". In tsc a learner is a module of its own, found by name like a domain:

- built in (:data:`BUILTIN`): ``iosti`` (the paper's LSTM over the one-hot
  (last action, control state), the default, with its engines ``fused``,
  ``forward`` and ``autograd``), ``mlp`` and ``gru`` (torch networks over the
  domain's observation: the one-hot control state for automata, the
  gymnasium domains' feature vector, ``EpisodeEnv.features``);
- your own: any importable module that defines ``LEARNER``, an instance of
  :class:`LearnerPlugin`, named on the command line (``learner=my_package.my_learner``).

The contract (the docs' "Adding a learner" page says it at length). A learner
:class:`Learner` is batched over the runs of a batch, each run with its own
parameters, seed and optimiser, so that a run computes what it computes alone.
Each step it reads, for every copy, what the control sees (``observation_key``:
``control_state`` or ``features``), the last action, whether that step failed,
the enabled-action mask and whether this is an execution's first step; it returns
the sampling probabilities over the enabled actions, its output over all actions
and the sampled action, which the loop writes to ``("learner", "probs")``,
``("learner", "output")`` and ``("learner", "action")``. After the step it is
updated online by the paper's rule (:meth:`Learner.learn`): a success trains the
executed action's negative log-likelihood, a failure the other enabled actions'.
:meth:`Learner.run_state` and :meth:`Learner.load_run_state` give checkpoints its
learned state.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from tsc.core import ConfigError
from tsc.plugins import find_plugin, typed_config
from tsc.rng import CounterRNG, derive_keys

BUILTIN = {
    "iosti": "tsc.learners.iosti",
    "mlp": "tsc.learners.mlp",
    "gru": "tsc.learners.gru",
}


@dataclass(frozen=True)
class LearnerLayout:
    """What a batch's learner is built for: the runs' ``seeds``, the control's
    ``num_actions``; per run, its control states (``num_states``, a discrete view of
    what the control sees; None where the domain has none) starting at ``offsets``
    in the batch's numbering (a mixed batch of use cases numbers their states one
    after another); ``observation_size``: the length of the domain's feature
    vector (None: the control sees only its discrete state); ``action_names``: the
    control's actions by name (what ``action_weights`` are keyed by)."""

    seeds: list[int]
    num_actions: int
    num_states: list[int] | None = None
    offsets: list[int] | None = None
    observation_size: int | None = None
    action_names: list[str] | None = None

    @property
    def num_runs(self) -> int:
        return len(self.seeds)


class Learner(nn.Module):
    """A batch's learner: ``R`` runs, each driving ``C`` copies (one in training).

    Subclasses implement :meth:`forward`, :meth:`learn`, :meth:`run_state` and
    :meth:`load_run_state`; :meth:`act` samples from a renormalised output with the
    learner's counter stream, which the loop reseeds per run and execution (so a
    run's draws never depend on the rest of its batch)."""

    observation_key = "control_state"  # what the control sees: "control_state" or "features"

    def __init__(self, layout: LearnerLayout):
        super().__init__()
        self.layout = layout
        self.num_runs = layout.num_runs
        self.num_actions = layout.num_actions
        self.rng = CounterRNG(derive_keys(torch.tensor(layout.seeds, dtype=torch.int64)))
        self.copies = 1
        self.train_mode = True

    def begin(self, copies: int, keys: torch.Tensor | None = None, train: bool = True) -> None:
        """A new execution of ``copies`` copies per run: recurrent state reset."""
        self.copies, self.train_mode = copies, train
        if keys is not None:
            self.rng.reseed(keys)

    def forward(self, observation: torch.Tensor, last_action: torch.Tensor, failure: torch.Tensor,
                action_mask: torch.Tensor, is_init: torch.Tensor):
        """(sampling probabilities over enabled actions, output over all actions,
        sampled action), flat ``[R·C, ...]``."""
        raise NotImplementedError

    def learn(self, chosen: torch.Tensor, action_mask: torch.Tensor, failure: torch.Tensor,
              active: torch.Tensor) -> None:
        """One online update per run after the step just taken: ``chosen`` is the
        recorded action (the oracle's answer when the control followed one it can
        execute), ``failure`` whether the step failed, ``active`` (per run) whether
        the run learns at all (the Random baseline does not)."""
        raise NotImplementedError

    def run_state(self, runs: slice) -> dict[str, torch.Tensor]:
        """The learned state of the runs ``runs`` of the batch (their leading
        dimension), as a job alone would hold it."""
        raise NotImplementedError

    def load_run_state(self, state: dict[str, torch.Tensor]) -> None:
        """Load :meth:`run_state`'s output into this learner (of the same job)."""
        raise NotImplementedError

    def recurrent_state(self) -> dict[str, torch.Tensor]:
        """Each copy's recurrent state by name, ``[R·C, ...]`` each (empty: the
        learner has none): what :func:`tsc.make_policy` keeps in the tensordict."""
        return {}

    def set_recurrent_state(self, state: dict[str, torch.Tensor]) -> None:
        """Continue from ``state`` (:meth:`recurrent_state`'s form; zeros: an
        execution's start)."""

    def recurrent_shapes(self) -> dict[str, tuple[int, ...]]:
        """One copy's recurrent state shapes, by name."""
        return {name: tuple(value.shape[1:]) for name, value in self.recurrent_state().items()}

    def learned_tensors(self) -> list[torch.Tensor]:
        """Every tensor the learner learns, each with a leading run dimension
        (checked for NaN after training)."""
        return list(self.run_state(slice(0, self.num_runs)).values())

    def act(self, output: torch.Tensor, action_mask: torch.Tensor):
        """Renormalise the output over the enabled actions and sample one:
        (sampling probabilities, the output, the action), flat ``[R·C, ...]``."""
        flat = output.reshape(-1, self.num_actions)
        masked = flat * action_mask.reshape(-1, self.num_actions)
        probs = masked / masked.sum(-1, keepdim=True)
        return probs, flat, self.rng.categorical(probs)


def loss_weights(chosen: torch.Tensor, mask: torch.Tensor, failures: torch.Tensor, window: int,
                 action_weights: torch.Tensor | None = None) -> torch.Tensor:
    """Weights of each action's NLL in the paper's loss with lookahead ``L``.

    ``(L+1-k)/(L+1)`` on the chosen action and ``k/(L+1)`` on every other enabled
    action, ``k`` the failures among the last ``L+1 = window`` steps: with L = 0 a
    success reinforces the chosen action and a failure the alternatives.
    ``action_weights`` (``[A]``, from :func:`action_weight_vector`): each action's
    weight as the right answer, multiplied in (None: the paper's loss, all 1).
    """
    chosen_1h = nn.functional.one_hot(chosen, mask.shape[-1]).to(torch.float32)
    others = mask.to(torch.float32) * (1 - chosen_1h)
    k = failures.to(torch.float32).unsqueeze(-1)
    weights = (window - k) / window * chosen_1h + k / window * others
    return weights if action_weights is None else weights * action_weights


def action_weight_vector(weights: Mapping[str, float] | None, layout: LearnerLayout) -> torch.Tensor | None:
    """A learner's ``action_weights`` config (action name -> weight of that action as
    the right answer: what a mistake that withholds it costs) as an ``[A]`` float
    vector in action order, the actions not named at 1; None when none is named (the
    paper's loss). Raises :class:`~tsc.core.ConfigError` for a name the domain does
    not have or a weight that is not a finite number > 0."""
    if weights is None or (isinstance(weights, Mapping) and not weights):
        return None
    if not isinstance(weights, Mapping):
        raise ConfigError(f"learner.action_weights={weights!r} must be a map of action names to weights, e.g. "
                          f"learner.action_weights='{{restrict: 10}}'")
    names = list(layout.action_names or [str(a) for a in range(layout.num_actions)])
    vector = torch.ones(layout.num_actions)
    for name, value in dict(weights).items():
        if str(name) not in names:
            raise ConfigError(f"learner.action_weights names the action '{name}', which this domain does not have; "
                              f"its actions are {names}")
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"learner.action_weights.{name}={value} must be a finite number > 0")
        vector[names.index(str(name))] = float(value)
    return vector


class LearnerPlugin:
    """A kind of learner: its ``name``, its config ``schema`` (a dataclass with a
    ``name`` field, the YAML's fields), and :meth:`make`. ``discrete``: it reads the
    discrete control state (it needs a domain that has one)."""

    name: str
    schema: type
    discrete: bool = False

    def check(self, cfg: Any) -> None:
        """Refuse values the learner cannot take (raise :class:`~tsc.core.ConfigError`)."""

    def make(self, cfg: Any, layout: LearnerLayout) -> Learner:
        raise NotImplementedError

    def wants_native(self, cfg: Any) -> bool:
        """Whether the native loops may run this learner (only the fused Iosti learner)."""
        return False

    def memory(self, cfg: Any, inputs: int, actions: int) -> int:
        """Bytes one run's learned state takes, about (its parameters with their
        gradients and optimiser state), for ``inputs`` input rows or features and
        ``actions`` actions: what a job is refused by before anything is allocated
        (0: unknown)."""
        return 0


def learner_for(name: str | None, trusted: Collection[str] | None = None) -> LearnerPlugin:
    """The learner plug-in named ``name``: a built-in name or a module path.

    ``trusted``: for a name read from a stored config (a checkpoint, a run folder),
    which a shared folder can write: the module paths the user named; any other
    module is refused, never imported (importing runs its code)."""
    return find_plugin("learner", name or "iosti", BUILTIN, "LEARNER", LearnerPlugin, trusted)


def builtin_learners() -> list[LearnerPlugin]:
    return [learner_for(name) for name in BUILTIN]


def config_of(cfg) -> Any:
    """A train config's learner config as its plug-in's schema (the default
    learner's when none was composed; a plain mapping, as a config saved without
    Hydra holds it, is typed by its ``name``)."""
    return typed_config(cfg.learner, lambda name: learner_for(name).schema, "iosti")
