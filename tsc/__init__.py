"""tsc: shared control with black-box agents and oracle queries, on TorchRL.

A control agent learns, with a small recurrent network, to act together with a
hidden black-box agent, and may query an oracle (a teacher, an expert, a person);
heuristics (gates) decide when a query is worth it. tsc implements and reproduces
Avraham & Mirsky, *Shared Control with Black Box Agents using Oracle Queries*, on the
automata use cases, Lunar Lander and lane changes on highway-env.

Run an experiment with ``tsc-train`` (Hydra, :mod:`tsc.train`) or, from Python,
:func:`tsc.experiment.run_experiment`; make the paper's tables with ``tsc-report``.
From your own TorchRL code, :func:`tsc.make_env` builds a scenario's env with its
oracle and :func:`tsc.make_policy` tsc's control as a policy (:mod:`tsc.api`).
The distribution is ``tsc-shared-control``; the import name is ``tsc``.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "make_config", "make_env", "make_policy"]


def __getattr__(name: str):
    """``tsc.make_env`` and the rest of :mod:`tsc.api`, imported when first used (it
    imports TorchRL, which ``import tsc`` alone does not)."""
    if name in ("make_config", "make_env", "make_policy"):
        from tsc import api

        return getattr(api, name)
    raise AttributeError(f"module 'tsc' has no attribute '{name}'")
