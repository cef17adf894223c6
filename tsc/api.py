"""tsc from your own TorchRL code: :func:`make_env`, :func:`make_policy` and
:func:`make_config`, from the names the command line takes.

``make_env("lunar", oracle="expert", num_envs=4)`` is the env a training steps: the
domain's env with TorchRL's ``InitTracker``, the control's view and the oracle's
answer injected into every observation (``("oracle", "action")``), keeping TorchRL's
env contract (partial resets, ``set_seed``). ``make_policy("lunar", heuristic="util")``
is the control: the learner, the gate, the oracle's own module and the action
selector as one ``TensorDictModuleBase`` whose recurrent state lives in the
tensordict, as TorchRL's recurrent modules keep it (read from ``("learner",
"recurrent_state_h")``, written to ``("next", "learner", "recurrent_state_h")``,
restarted where ``is_init``), so a ``Collector`` drives it. Given a trained run's
folder (``run=``), the policy acts with what that run learned.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tsc.config import TrainConfig
from tsc.core import ConfigError
from tsc.rng import derive_keys, stream_id

__all__ = ["SharedControlEnv", "SharedControlPolicy", "make_config", "make_env", "make_policy"]

PHASES = ("test", "train")


def make_config(scenario: str | None = None, oracle: str | None = None, heuristic: str | None = None,
                learner: str | None = None, overrides: Sequence[str] = (),
                config_dirs: Sequence[str] = ()) -> TrainConfig:
    """The validated config that ``tsc-train scenario=<scenario> oracle=<oracle>
    heuristic=<heuristic> learner=<learner> <overrides>`` composes. A bad name or value
    raises :class:`~tsc.core.ConfigError` saying what is wrong.

    Args:
        scenario: a scenario file's name (``conf/scenario``, or one of ``config_dirs``); None: the default's.
        oracle: an oracle option (``teacher``, ``expert``, ``lazy``, ... or a module path); None: the default's.
        heuristic: a gate option (``util``, ``util_test``, ... or a module path); None: the default's.
        learner: a learner option (``iosti``, ``gru``, ``mlp`` or a module path); None: the default's.
        overrides: the command line's overrides, e.g. ``["heuristic.beta=0.5", "num_seeds=10"]``.
        config_dirs: config folders of your own, searched as ``--config-dir`` searches them.
    """
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from tsc.boundary import one_line
    from tsc.configstore import compose_train, register_config_dir, register_configs, register_named
    from tsc.experiment import to_config, validate

    chosen = {"scenario": scenario, "oracle": oracle, "heuristic": heuristic, "learner": learner}
    args = [*(f"{group}={name}" for group, name in chosen.items() if name is not None), *overrides]
    folders = [str(Path(d).resolve()) for d in config_dirs]
    register_configs()
    for folder in folders:
        register_config_dir(folder)
    register_named(args, folders)
    try:
        composed, choice = compose_train(args, folders)
        cfg = to_config(composed, scenario_file=choice)
    except (HydraException, OmegaConfBaseException) as err:
        raise ConfigError(one_line(err)) from None
    validate(cfg)
    return cfg


def _trainer(cfg: TrainConfig, seeds: list[int]):
    """A trainer of ``cfg`` for the runs ``seeds``, on the general loop."""
    from tsc.experiment import domain_of, scenario_of
    from tsc.runs import RunSpec

    runs = [RunSpec(seed, cfg.heuristic, cfg.oracle) for seed in seeds]
    return domain_of(cfg).make_trainer([scenario_of(cfg)] * len(runs), runs, cfg, loop="general")


class SharedControlEnv(TransformedEnv):
    """A domain's env with its transforms (:func:`make_env`): ``set_seed`` seeds the
    oracle's answers too (keyed by the seed and the copy), which a ``TransformedEnv``
    leaves to its base env."""

    @property
    def oracle(self):
        """The transform that injects the oracle's answers (:class:`~tsc.envs.oracle.OracleTransform`)."""
        from tsc.envs.oracle import OracleTransform

        return next(t for t in self.transform.transforms if isinstance(t, OracleTransform))

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        chosen = int(torch.randint(2**31, ())) if seed is None else seed
        copies = torch.arange(self.batch_size.numel())
        self.oracle.set_stream_keys(derive_keys(chosen, stream_id("oracle"), copies))
        return self.base_env.set_seed(chosen, static_seed=static_seed)


def make_env(scenario: str | None = None, oracle: str | None = None, num_envs: int = 1, seed: int = 0,
             overrides: Sequence[str] = (), config_dirs: Sequence[str] = ()) -> SharedControlEnv:
    """A TorchRL env of copies of ``scenario`` with ``oracle``'s answer in every observation.

    The env carries what tsc's loops step: ``InitTracker``'s ``is_init``, the control's
    view (``control_state``; the gymnasium domains' ``features`` too) and the oracle's
    answer, ``("oracle", "action")`` with ``("oracle", "available")``, drawn whether or
    not the control asks. An oracle that does more than answer from its table
    (``lazy``, ``panel``, ``drifting``) does the rest in the policy (:func:`make_policy`).

    Args:
        scenario: a scenario file's name (``conf/scenario``, or one of ``config_dirs``); None: ``combination_lock``.
        oracle: an oracle option; None: ``teacher``.
        num_envs: the copies, stepped side by side (the env's batch size).
        seed: the episodes' and the oracle's seed (``set_seed`` seeds them again).
        overrides: the command line's, e.g. ``["scenario.operator=laggy", "oracle.error_rate=0.1", "env_workers=2"]``.
        config_dirs: config folders of your own, searched as ``--config-dir`` searches them.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ConfigError(f"num_envs={num_envs!r} must be an integer >= 1")
    cfg = make_config(scenario, oracle, overrides=overrides, config_dirs=config_dirs)
    built = _trainer(cfg, [seed]).make_env(num_envs, "train")
    env = SharedControlEnv(built.base_env, built.transform.clone())
    env.set_seed(seed)
    return env


class SharedControlPolicy(TensorDictModuleBase):
    """tsc's control as a TorchRL policy (:func:`make_policy`): the learner writes
    ``("learner", "action")``, the gate ``("gate", "query")`` (and what it decided on),
    the oracle's module what it decides (``("oracle", "answered")``, a panel's
    ``("oracle", "member")``), and the action selector ``"action"``: the oracle's
    answer where the control queries, else the learner's.

    The learner's recurrent state is read from the tensordict (``("learner",
    "recurrent_state_<name>")``: zeros where absent or where ``is_init``) and written
    to ``("next", "learner", "recurrent_state_<name>")``; :meth:`make_tensordict_primer`
    gives the env those keys from its reset, as a ``Collector`` wants. The learner
    acts frozen; the gate's budget restarts per copy at ``is_init``. ``phase="test"``
    asks as tsc's test does (gates with ``at_test``, the RL gate greedy), ``"train"``
    as its training does (every gate, exploring)."""

    def __init__(self, trainer, phase: str = "test"):
        from tsc.engines.general import GeneralLoop

        super().__init__()
        if phase not in PHASES:
            raise ConfigError(f"phase='{phase}' is unknown; choose one of {list(PHASES)}")
        self.loop, self.phase = GeneralLoop(trainer), phase
        self.learner = trainer.learner
        self.shapes = self.learner.recurrent_shapes()
        self.state_keys = {name: ("learner", f"recurrent_state_{name}") for name in self.shapes}
        needs = [self.learner.observation_key, "last_action", "failure", "action_mask", "is_init",
                 ("oracle", "action")]
        self.in_keys = [*needs, *self.state_keys.values()]
        # what the loop's modules write: the learner's, each gate's, the oracle's modules', the action
        gates = [key for gate in self.loop.gate.gates for key in getattr(gate, "out_keys", [("gate", "wants")])]
        written = [*self.loop.policy.out_keys, *gates]
        self.out_keys = list(dict.fromkeys([*written, *(("next", *key) for key in self.state_keys.values())]))
        self.copies = 0

    def _begin(self, copies: int) -> None:
        """A new execution of ``copies`` copies: what the loop restarts per execution."""
        self.loop.begin(copies, self.phase, 0)
        self.learner.begin(copies, train=False)
        self.loop.reseed_policy(self.phase, copies)
        self.copies = copies

    def make_tensordict_primer(self):
        """A ``TensorDictPrimer`` that puts the recurrent state's keys, zeros, into
        the env's resets (append it to the env a ``Collector`` steps)."""
        from torchrl.data import Composite, Unbounded
        from torchrl.envs import TensorDictPrimer

        return TensorDictPrimer(Composite({key: Unbounded(shape=self.shapes[name])
                                           for name, key in self.state_keys.items()}), expand_specs=True)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = tensordict.reshape(-1)
        n = flat.batch_size[0]
        if n != self.copies:
            self._begin(n)
        started = flat.get("is_init").reshape(n, 1)
        state = {}
        for name, key in self.state_keys.items():
            kept = flat.get(key, None)
            if kept is None and not bool(started.all()):
                raise ConfigError(f"the tensordict has no {key} past an episode's start: the env drops the policy's "
                                  "recurrent state; append policy.make_tensordict_primer() to it")
            zeros = torch.zeros(n, *self.shapes[name])
            state[name] = zeros if kept is None else torch.where(started.view(n, *[1] * len(self.shapes[name])),
                                                                 zeros, kept.reshape(zeros.shape))
        self.learner.set_recurrent_state(state)
        exploration = (set_exploration_type(ExplorationType.DETERMINISTIC) if self.phase == "test"
                       else contextlib.nullcontext())
        with exploration:
            out = self.loop.policy(flat.clone(False))
        for name, value in self.learner.recurrent_state().items():
            out.set(("next", *self.state_keys[name]), value.clone())
        written = out.select(*self.out_keys, strict=False)
        tensordict.update(written.reshape(tensordict.batch_size))
        return tensordict


def make_policy(scenario: str | None = None, heuristic: str | None = None, oracle: str | None = None,
                learner: str | None = None, seed: int | None = None, overrides: Sequence[str] = (),
                run: str | None = None, phase: str = "test", config_dirs: Sequence[str] = ()) -> SharedControlPolicy:
    """tsc's control for the env of :func:`make_env` (the same ``scenario`` and
    ``oracle``) as one TorchRL policy of one run (:class:`SharedControlPolicy`).

    Args:
        scenario: a scenario file's name; None: the default's (leave it out with ``run``).
        heuristic: the gate option; None: the default's, ``always`` (``none``: the control never asks).
        oracle: the oracle option; None: the default's; its module (a lazy oracle's silence, a panel's
            choice) acts in the policy.
        learner: the learner option; None: the default's (leave it out with ``run``).
        seed: the run's seed; with ``run``, one of that run's seeds (None: its first), else the fresh
            learner's (None: 0).
        overrides: the command line's; with ``run``, those ``tsc-evaluate`` takes (what was learned stays).
        run: a trained run's folder (its ``checkpoint.pt``): the policy acts with what that run learned,
            its learner's and its gate's learned state, and takes the run's scenario and learner. None: a
            fresh, untrained learner.
        phase: ``test``, asking as tsc's test does (gates with ``at_test``, the RL gate greedy), or ``train``,
            as its training does; the learner acts frozen either way.
        config_dirs: config folders of your own, searched as ``--config-dir`` searches them.
    """
    if oracle == "human":
        raise ConfigError("oracle=human asks a person at a terminal: run it with tsc-train (docs: People in the loop)")
    if run is None:
        cfg = make_config(scenario, oracle, heuristic, learner, overrides, config_dirs)
        return SharedControlPolicy(_trainer(cfg, [0 if seed is None else seed]), phase)
    if scenario is not None or learner is not None:
        raise ConfigError("make_policy(run=...) takes the scenario and learner the run trained with; leave "
                          "scenario and learner out")
    return SharedControlPolicy(_trained(run, heuristic, oracle, overrides, config_dirs, seed), phase)


def _trained(run: str, heuristic: str | None, oracle: str | None, overrides: Sequence[str],
             config_dirs: Sequence[str], seed: int | None):
    """A trainer of the run ``seed`` of the trained run in the folder ``run``, with its
    learned state: composed and checked as ``tsc-evaluate`` does."""
    from tsc import checkpoint
    from tsc.evaluate import trained_config

    args = [*(f"{g}={n}" for g, n in (("heuristic", heuristic), ("oracle", oracle)) if n is not None), *overrides]
    data, cfg = trained_config(Path(run), args, list(config_dirs))
    seeds = [cfg.seed + k for k in range(cfg.num_seeds)]
    chosen = seeds[0] if seed is None else seed
    if chosen not in seeds:
        raise ConfigError(f"seed={seed} is not a seed of the run in {run} (its seeds are {seeds})")
    trained = _trainer(cfg, seeds)
    checkpoint.restore(trained, data)
    mine = _trainer(cfg, [chosen])
    k = seeds.index(chosen)
    checkpoint.restore(mine, checkpoint.state_of(trained, slice(k, k + 1)))
    return mine
