"""The automata domain under the agreement protocol as a batched TorchRL env."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tsc import native as engine
from tsc.rng import CounterRNG, derive_keys
from tsc.scenarios import AgreementTables, SharedAutomata

BLACK_BOX_STATE = ("black_box", "state")


class SharedAutomataEnv(EnvBase):
    """``N`` independent copies of a shared control system, stepped as one tensor op.

    The action is the one the control asks to execute (its learned action or the
    oracle's answer). One step:

    1. the action is enabled for both automata: both move, success;
    2. enabled for the control only: failure, the control stays and the black box
       moves by an action drawn uniformly from its enabled set;
    3. not enabled for the control (an oracle named it): failure, the control stays,
       its recorded ``last_action`` is drawn uniformly from its own enabled set, and
       the black box executes the action (or, if it cannot, a uniform one of its own).

    The control observes ``control_state``, ``last_action``, ``failure`` and its
    ``action_mask``; the black box's state is kept under ``("black_box", "state")``,
    which the learner never reads (the teacher oracle does).

    Randomness comes from a :class:`~tsc.rng.CounterRNG` with one key per copy, so a
    copy's trajectory depends only on its own key: ``set_seed`` derives the keys from
    one seed, and :meth:`set_stream_keys` lets a trainer give each run its own.
    """

    def __init__(self, scenario: SharedAutomata, batch_size: int = 1, device: str | torch.device = "cpu",
                 initial_control: torch.Tensor | None = None, initial_black_box: torch.Tensor | None = None,
                 native: bool = True):
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.scenario = scenario
        # the step as one native pass over the copies (tsc/csrc/fused.cpp), when built; else tensor ops
        self.native = native and self.device.type == "cpu" and engine.available()
        tables = AgreementTables.of(scenario)
        self.control_next = tables.control_next.to(self.device)
        self.black_box_next = tables.black_box_next.to(self.device)
        self.control_mask = tables.control_mask.to(self.device)
        self.control_enabled, self.control_count = tables.control_enabled.to(self.device), tables.control_count.to(self.device)
        self.black_box_enabled = tables.black_box_enabled.to(self.device)
        self.black_box_count = tables.black_box_count.to(self.device)
        self._table_addresses = {k: getattr(self, k).data_ptr() for k in (  # the native step's
            "control_next", "black_box_next", "control_enabled", "black_box_enabled", "control_count",
            "black_box_count", "control_mask")} if self.native else {}
        # per copy, so the copies of a disjoint union of scenarios start in their own part
        full = torch.full((batch_size,), 0, dtype=torch.long)
        self.control_initial = (full + scenario.control.states.index(scenario.control.initial)
                                if initial_control is None else initial_control.long())
        self.black_box_initial = (full + scenario.black_box.states.index(scenario.black_box.initial)
                                  if initial_black_box is None else initial_black_box.long())
        self.rng = CounterRNG(derive_keys(0, torch.arange(batch_size)))
        self._make_spec()

    @property
    def num_actions(self) -> int:
        return len(self.scenario.actions)

    def _make_spec(self) -> None:
        shape = self.batch_size
        n_control = len(self.scenario.control.states)
        n_black_box = len(self.scenario.black_box.states)
        self.observation_spec = Composite(
            control_state=Categorical(n_control, shape=shape, dtype=torch.long),
            last_action=Categorical(self.num_actions, shape=shape, dtype=torch.long),
            failure=Categorical(2, shape=shape, dtype=torch.bool),
            action_mask=Binary(self.num_actions, shape=shape + (self.num_actions,), dtype=torch.bool),
            black_box=Composite(state=Categorical(n_black_box, shape=shape, dtype=torch.long), shape=shape),
            shape=shape,
        )
        self.action_spec = Categorical(self.num_actions, shape=shape, dtype=torch.long)
        self.reward_spec = Unbounded(shape=shape + (1,), dtype=torch.float32)

    def set_stream_keys(self, keys: torch.Tensor) -> None:
        """Give each copy its own random stream (keys of shape ``batch_size``)."""
        self.rng.reseed(keys.to(self.device))

    def _set_seed(self, seed: int | None) -> None:
        self.rng.reseed(derive_keys(0 if seed is None else seed, torch.arange(self.batch_size[0])).to(self.device))

    def _observation(self, control: torch.Tensor, black_box: torch.Tensor, last: torch.Tensor, failure: torch.Tensor,
                     mask: torch.Tensor | None = None) -> TensorDict:
        return TensorDict(
            {
                "control_state": control,
                "last_action": last,
                "failure": failure,
                "action_mask": self.control_mask.index_select(0, control) if mask is None else mask,
                "black_box": {"state": black_box},
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        control = self.control_initial.clone()
        black_box = self.black_box_initial.clone()
        zeros = torch.zeros(n, dtype=torch.long, device=self.device)
        # the initial joint state for every copy: in a partial reset TorchRL keeps the values of the copies
        # outside its "_reset" mask, which are their whole state (the copies share nothing else but the stream)
        out = self._observation(control, black_box, zeros, torch.zeros(n, dtype=torch.bool, device=self.device))
        out.set("done", torch.zeros(n, 1, dtype=torch.bool, device=self.device))
        out.set("terminated", torch.zeros(n, 1, dtype=torch.bool, device=self.device))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].reshape(-1)
        control = tensordict["control_state"]
        black_box = tensordict["black_box", "state"]
        step = self._native_step if self.native else self._tensor_step
        next_control, next_black_box, recorded, success, reward, mask = step(control, black_box, action)
        out = self._observation(next_control, next_black_box, recorded, ~success, mask)
        out.set("reward", reward.unsqueeze(-1))
        out.set("done", torch.zeros_like(success).unsqueeze(-1))
        out.set("terminated", torch.zeros_like(success).unsqueeze(-1))
        return out

    def _tensor_step(self, control: torch.Tensor, black_box: torch.Tensor, action: torch.Tensor):
        n_actions = self.num_actions
        control_target = self.control_next.view(-1).take(control * n_actions + action)
        black_box_target = self.black_box_next.view(-1).take(black_box * n_actions + action)
        control_ok = control_target >= 0
        black_box_ok = black_box_target >= 0
        success = control_ok & black_box_ok

        # The black box's own uniform move, used whenever the control's action is refused.
        own = self.rng.choice_from(self.black_box_enabled.index_select(0, black_box), self.black_box_count.take(black_box))
        black_box_own = self.black_box_next.view(-1).take(black_box * n_actions + own)
        own_control_action = self.rng.choice_from(self.control_enabled.index_select(0, control),
                                                  self.control_count.take(control))

        next_control = torch.where(success, control_target, control)
        black_box_moves_by_action = success | (~control_ok & black_box_ok)
        next_black_box = torch.where(black_box_moves_by_action, black_box_target, black_box_own)
        recorded = torch.where(control_ok, action, own_control_action)
        return next_control, next_black_box, recorded, success, success.to(torch.float32), None

    def _native_step(self, control: torch.Tensor, black_box: torch.Tensor, action: torch.Tensor):
        n = action.numel()
        out = {k: torch.empty(n, dtype=torch.long) for k in ("next_control", "next_black_box", "recorded")}
        success = torch.empty(n, dtype=torch.bool)
        reward = torch.empty(n)
        mask = torch.empty(n, self.num_actions, dtype=torch.bool)
        inputs = {"control_state": control.contiguous(), "black_box_state": black_box.contiguous(),
                  "action": action.contiguous(), "keys": self.rng.keys.contiguous()}
        engine.module.agreement_step({
            "copies": n, "num_actions": self.num_actions, "counter": self.rng.advance(2), **self._table_addresses,
            **{k: v.data_ptr() for k, v in inputs.items()},
            **{f"{k}_out": v.data_ptr() for k, v in out.items()}, "success_out": success.data_ptr(),
            "reward_out": reward.data_ptr(), "mask_out": mask.data_ptr()})
        return out["next_control"], out["next_black_box"], out["recorded"], success, reward, mask
