"""Engines: which loop runs a batch, chosen in one place.

Each engine declares what it can run. The trainer asks :func:`choose` once per
batch and phase: the first engine of :data:`ENGINES` that is wanted for the batch
and supports it runs it; when a native loop was wanted but cannot run the batch,
one line says why, and the general loop runs it.

- :data:`FUSED_AGREEMENT` (:class:`tsc.engines.fused.FusedAutomataLoop`): a domain
  whose steps are the agreement protocol's (``native_loop = "agreement"``), the whole
  loop native;
- :data:`FUSED_STEPS` (:class:`tsc.engines.fused.FusedStepLoop`): a domain whose env
  steps in Python between native policy and update calls (``native_loop = "steps"``);
- :data:`GENERAL` (:class:`tsc.engines.general.GeneralLoop`): TorchRL env,
  transforms and TensorDictModules, one step at a time; it runs everything.

The native loops are wanted when the config leaves the choice to tsc (``loop=auto``)
and the learner is one they run (the Iosti learner with ``learner.engine=fused``);
``loop=general`` always takes the general loop.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from tsc.engines import fused

log = logging.getLogger("tsc")
LOOPS = ("auto", "general")


@dataclass(frozen=True)
class Engine:
    """A loop and what it can run: ``shape`` is the domain's ``native_loop`` it fits
    (None: any domain); ``unsupported(trainer, on_step)`` says why not (None: it can)."""

    name: str
    shape: str | None
    build: Callable
    unsupported: Callable = lambda trainer, on_step: None

    def wanted(self, trainer) -> bool:
        if self.shape is None:
            return True
        return (trainer.loop_choice == "auto" and trainer.native_loop == self.shape
                and trainer.learner_plugin.wants_native(trainer.learner_cfg))

    def supports(self, trainer, on_step) -> str | None:
        return self.unsupported(trainer, on_step)


def _general(trainer):
    from tsc.engines.general import GeneralLoop  # TorchRL: imported only by the batches that step through it

    return GeneralLoop(trainer)


FUSED_AGREEMENT = Engine("fused agreement loop", "agreement", fused.FusedAutomataLoop, fused.unsupported)
FUSED_STEPS = Engine("fused step loop", "steps", fused.FusedStepLoop, fused.unsupported)
GENERAL = Engine("general loop", None, _general)
ENGINES = (FUSED_AGREEMENT, FUSED_STEPS, GENERAL)
_said: set[str] = set()


def choose(trainer, on_step: Callable | None = None) -> Engine:
    """The engine for this batch (with this per-step callback, if any)."""
    for engine in ENGINES:
        if not engine.wanted(trainer):
            continue
        reason = engine.supports(trainer, on_step)
        if reason is None:
            return engine
        if reason not in _said:
            log.info(f"[tsc] the fused loop cannot run {reason}: this batch runs on the general loop")
            _said.add(reason)
    return GENERAL
