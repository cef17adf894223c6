"""Domains as plug-ins: one module per domain, chosen by the scenario's ``kind``.

A domain module defines a :class:`Domain` subclass and an instance of it named
``DOMAIN``. The experiment code (:mod:`tsc.experiment`, the batched launcher, the
report) only talks to that object, never to a domain's classes. The built-in
domains are :data:`BUILTIN`, the only object to change when adding one to tsc; a
scenario file can also name any importable module as its kind
(``kind: my_package.my_domain``), so a domain of your own needs one module and one
YAML file (README, "Adding a domain").

Domain modules import their heavy dependencies (gymnasium, TorchRL envs) inside
the functions that need them, so a run imports only its own domain's.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

from tsc.plugins import find_plugin
from tsc.scenarios import ScenarioError

BUILTIN = {
    "automata": "tsc.domains.automata",
    "lunar": "tsc.domains.lunar",
    "highway": "tsc.domains.highway",
}


@dataclass(frozen=True)
class ReportRow:
    """A row of a metrics table: ``key`` in ``metrics.json`` (with ``<key>_std`` and,
    for the seeds' dots, ``<key>_per_seed``); ``paper``: the row's key in
    ``tsc/data/paper_results.json``, if the paper has it; ``plot``: drawn as bars."""

    label: str
    key: str
    paper: str | None = None
    plot: bool = True


@dataclass(frozen=True)
class Report:
    """How ``tsc.report`` lays out a domain's jobs: ``cells`` (a row per scenario and
    oracle, a column per heuristic: failure % and the stuck seeds, like Table I) or
    ``metrics`` (a table per scenario and oracle, a row per metric, like Table II); ``name``: the
    files' stem; ``paper``: the paper's table to compare with, ``paper_columns``: which
    of our columns ran for each of its columns named otherwise. Columns are named by
    what ran (``tsc.report.column_of``: "No Oracle", "Util Train+Test", ...). The
    trade-off figure plots ``failure`` against queries, or for the ``stuck``
    scenarios the fraction of seeds stuck."""

    name: str
    layout: str = "metrics"
    title: str = ""
    rows: tuple[ReportRow, ...] = ()
    order: tuple[str, ...] = ()  # scenarios first, in this order (cells)
    columns: tuple[str, ...] = ()  # columns first, in this order
    paper: str | None = None
    paper_columns: dict[str, str] = field(default_factory=dict)  # the paper's column -> ours, where they differ
    failure: ReportRow = ReportRow("Test failure (%)", "test/failure_pct")
    stuck: tuple[str, ...] = ()  # scenarios whose seeds are bimodal (learn or sink): judged by the fraction stuck


class Domain:
    """What the experiment code needs from a domain. ``schema`` is the scenario's
    typed config (a dataclass, stored in Hydra's ConfigStore as
    ``schema/scenario/<kind>`` for the built-in domains); ``report``: its tables;
    ``discrete``: its trainer gives the control a discrete state (``num_states``),
    which the Iosti learner and the tabular RL gate read."""

    kind: str
    schema: type
    report: Report
    discrete: bool = True

    def parse(self, raw: dict[str, Any], name: str, where: str) -> Any:
        """The validated scenario (with a ``name``); bad input raises
        :class:`~tsc.scenarios.ScenarioError` (or ``ValueError``) saying what and where."""
        raise NotImplementedError

    def control_size(self, scenario) -> tuple[int, int] | None:
        """The control's states and actions: the learner's input rows are their
        product (what a job's memory is estimated from before it is built); None:
        the domain does not say, and its jobs are not estimated."""
        return None

    def batch_key(self, raw: dict[str, Any]) -> Any:
        """JSON-able: scenarios with equal keys can train side by side in one batch."""
        return raw

    def make_trainer(self, scenarios: list, runs: list, cfg, **settings) -> Any:
        """A :class:`~tsc.trainer.Trainer` for ``runs`` (``scenarios[i]`` is run i's),
        with the shared settings of ``cfg`` (a :class:`~tsc.config.TrainConfig`);
        ``settings`` (``person``, ``loop``) go to :class:`~tsc.trainer.Trainer` as they are."""
        raise NotImplementedError

    def describe(self, scenario) -> dict[str, Any]:
        """Extra settings recorded under ``config`` in ``metrics.json``."""
        return {}

    def metrics(self, results: list, scenario) -> dict[str, Any]:
        """Extra metrics over one job's seeds (``results``: their RunResults)."""
        return {}

    def names(self, trainer) -> dict[str, list[str]]:
        """Names of actions and states, for reading rollouts (the trainer's)."""
        return trainer.names()

    def gifs(self, trainer, scenario, first: bool) -> dict[str, list]:
        """Frames to save as GIFs in the run folder (``first``: the job holds the
        batch's first run)."""
        return {}


def domain_for(kind: str | None, trusted: Collection[str] | None = None) -> Domain:
    """The domain of a scenario ``kind``: a built-in name or a module path.

    ``trusted``: for a kind read from a stored config (a checkpoint, a run folder),
    which a shared folder can write: the module paths the user named; any other
    module is refused, never imported (importing runs its code)."""
    return find_plugin("scenario kind", kind or "automata", BUILTIN, "DOMAIN", Domain, trusted, ScenarioError,
                       option=f"pass --domain {kind} (or --config-dir with your scenario file that names it)",
                       example="kind: my_package.my_domain")


def builtin_domains() -> list[Domain]:
    return [domain_for(kind) for kind in BUILTIN]
