"""``python -m tsc.report <sweep folder>``: tables and figures from a sweep (``tsc-report``).

Collects every job's ``metrics.json`` below the folder and writes, into it (or
``--out``), one table per domain in the layout its domain declares
(:class:`tsc.domains.Report`): the automata domain's Table I (a row per use case and
oracle, a column per heuristic) with its stuck fractions and Figure 3, Lunar Lander's
Table II (a row per metric) with its plot, as Markdown, CSV and LaTeX; and
``ours_vs_paper.md`` beside the paper's published values (``tsc/data/paper_results.json``)
for the tables the paper has. Every cell is mean ± sample std over seeds. A job whose
``metrics.json`` cannot be read (truncated, or not a finished tsc job's) is named and
refused; ``--skip-bad`` reports the others.
"""

from __future__ import annotations

import io
import json
import math
import sys
from collections.abc import Collection
from importlib import resources
from pathlib import Path

import pandas as pd

from tsc import __version__
from tsc.boundary import Parser, run
from tsc.configstore import register_config_dir, vouched_kinds
from tsc.core import ConfigError
from tsc.domains import Report, domain_for
from tsc.files import FileError, excerpt, make_folder, read_text, write_all
from tsc.gates import BUILTIN as GATES
from tsc.gates import Gate, builtin_gates, gate_for
from tsc.oracles import BUILTIN as ORACLES
from tsc.scenarios import ScenarioError
from tsc.stats import STUCK_PCT, wilson

GREEK = {"alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ε"}
MARKERS = ("X", "^", "s", "D", "P", "v", "*")  # the baselines', in the order of their columns


class ReportError(RuntimeError):
    """A sweep folder the report cannot turn into tables."""


def paper_results() -> dict:
    return json.loads(resources.files("tsc").joinpath("data/paper_results.json").read_text())


def gate_of(name: str, trusted: Collection[str] = ()) -> Gate | None:
    """The gate a job names, if it is built in or the user trusts its module (a stored
    name imports nothing else); None: unknown here, named by its name alone."""
    if name not in GATES and name not in trusted:
        return None
    try:
        return gate_for(name, trusted)
    except ConfigError:
        return None


def column_of(config: dict, trusted: Collection[str] = ()) -> str:
    """A job's column (``config``: its ``metrics.json`` config), named by what ran: the
    gate's label (:meth:`tsc.gates.Gate.column`) and whether it queried in training
    only or in test too."""
    gate = gate_of(config["heuristic"], trusted)
    if gate is None:
        return f"{config['heuristic']} Train+Test" if config.get("at_test") else f"{config['heuristic']} Train"
    return gate.column(config)


def columns() -> list[str]:
    """Every built-in gate's columns, in the registry's order."""
    return list(dict.fromkeys(g.column({**variant, "at_test": t}) for g in builtin_gates() for variant in g.variants
                              for t in (False, True)))


def knob_label(knob: str) -> str:
    return GREEK.get(knob, knob.replace("_", " "))


def knob_of(config: dict, trusted: Collection[str] = ()) -> tuple[str, float]:
    """The knob a job's gate was set by: its query budget if it had one, else the
    gate's declared knob (:attr:`tsc.gates.Gate.knob`: a threshold, a query cost);
    ``("", nan)`` for a gate without one (No Oracle, Random, Always)."""
    if config.get("budget", -1) >= 0:
        return "budget", config["budget"]
    gate = gate_of(config["heuristic"], trusted)
    knob = gate.knob if gate is not None else None
    return (knob, config.get(knob, 0.0)) if knob else ("", math.nan)


def _ordered(columns_present, report: Report, jobs: pd.DataFrame) -> list[str]:
    """The domain's columns, then every gate's, then any others; a swept job's column
    ("Util Train (β 0.9)") after its gate's, in order of its knob's value."""
    columns_present = list(columns_present)
    first = list(report.columns) + [c for c in columns() if c not in report.columns]
    rank = {c: i for i, c in enumerate(first)}
    swept = {r.column: (rank.get(r.gate, len(first)), r.gate, r.knob, r.value)
             for r in jobs.itertuples() if r.column != r.gate}
    others = sorted((c for c in columns_present if c not in rank), key=lambda c: swept.get(c, (len(first), c, "", 0.0)))
    return [c for c in first if c in columns_present] + others


# What the tables read of a job's metrics.json
CONFIG_KEYS = ("scenario", "oracle", "heuristic", "at_test", "schedule", "num_seeds")
NUMBERS = ("test/failure_pct", "test/failure_pct_std", "test/queries_per_execution")
LISTS = ("test/failure_pct_per_seed", "train/queries_per_epoch_per_seed")


# The types of what the tables read of a job's config (the knobs: older runs lack some)
CONFIG_TYPES = {"scenario": str, "oracle": str, "heuristic": str, "at_test": bool, "schedule": dict, "num_seeds": int}
OPTIONAL_TYPES = {"kind": str, "beta": float, "budget": float, "query_cost": float, "weighted": bool, "members": list,
                  "learner": str}


def read_job(path: Path) -> dict:
    """A job's metrics, checked against what the tables read (types, a value per seed,
    finite numbers), every string of its config made one printable line; a ReportError
    says what is wrong with the file."""
    try:
        m = json.loads(read_text(path))
    except FileError as err:
        raise ReportError(str(err)) from None
    except ValueError as err:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise ReportError(f"not readable JSON (truncated or damaged: {err})") from None
    if not isinstance(m, dict):
        raise ReportError(f"holds a JSON {type(m).__name__}, not a job's metrics")
    missing = [k for k in (*NUMBERS, *LISTS, "config") if k not in m]
    if missing:
        raise ReportError(f"lacks {', '.join(map(repr, missing))} (not a finished tsc job)")
    for key in NUMBERS:
        if not _is_number(m[key]):
            raise ReportError(f"'{key}' is {excerpt(m[key])}, not a {'finite ' * isinstance(m[key], float)}number")
    for key in LISTS:
        if not isinstance(m[key], list):
            raise ReportError(f"'{key}' is {excerpt(m[key])}, not a list")
    c = m["config"]
    if not isinstance(c, dict):
        raise ReportError(f"'config' is {excerpt(c)}, not a mapping")
    missing = [k for k in CONFIG_KEYS if k not in c]
    if missing:
        raise ReportError(f"'config' lacks {', '.join(map(repr, missing))}")
    for key, kind in [*CONFIG_TYPES.items(), *((k, t) for k, t in OPTIONAL_TYPES.items() if k in c)]:
        if not _of_type(c[key], kind):
            raise ReportError(f"'config.{key}' is {excerpt(c[key])}, not {TYPE_NAMES[kind]}")
    if c["num_seeds"] < 1 or not all(isinstance(member, str) for member in c.get("members", [])):
        raise ReportError(f"'config.num_seeds' is {c['num_seeds']}, not >= 1" if c["num_seeds"] < 1
                          else "'config.members' holds something other than names")
    for key in LISTS:
        if len(m[key]) != c["num_seeds"]:
            raise ReportError(f"'{key}' holds {len(m[key])} values, not one per seed ({c['num_seeds']})")
    for key, value in m.items():
        if key.startswith(("test/", "train/")) and not _numbers(value):
            raise ReportError(f"'{key}' is {excerpt(value)}, not finite numbers")
    return {**m, "config": _one_line(c)}


TYPE_NAMES = {str: "a name", bool: "true or false", dict: "a mapping", int: "a whole number", float: "a finite number",
              list: "a list"}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _of_type(value, kind: type) -> bool:
    """``value`` is of ``kind`` as JSON holds it (float: any finite number; true and false are no numbers)."""
    if kind is float:
        return _is_number(value)
    return isinstance(value, kind) and (kind is bool or not isinstance(value, bool))


def _numbers(value) -> bool:
    """A metric's value: a finite number, or lists or mappings of them (per seed, per epoch, per outcome)."""
    if isinstance(value, list):
        return all(_numbers(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _numbers(v) for k, v in value.items())
    return _is_number(value)


def _one_line(value):
    """Every string of a stored value as one printable line: a control character (a
    newline, an escape) shows as its escape (``\\n``), so no stored name starts a line
    of its own in a report."""
    if isinstance(value, str):
        return "".join(c if c.isprintable() else repr(c)[1:-1] for c in value)
    if isinstance(value, list):
        return [_one_line(v) for v in value]
    if isinstance(value, dict):
        return {_one_line(k): _one_line(v) for k, v in value.items()}
    return value


MARKDOWN = str.maketrans({c: f"\\{c}" for c in "\\`*[]|"} | {"&": "&amp;", "<": "&lt;", ">": "&gt;"})


def markdown(text) -> str:
    """A report's text in Markdown, as plain text: no table cell, link, code or HTML breakout."""
    return str(text).translate(MARKDOWN)


def collect(folder: Path, skip_bad: bool = False, trusted: Collection[str] = ()) -> pd.DataFrame:
    """One row per job: its config, its domain and its metrics. A job whose
    metrics.json cannot be read is refused, or with ``skip_bad`` left out and named."""
    rows, bad = [], []
    for path in sorted(folder.rglob("metrics.json")):
        try:
            m = read_job(path)
        except ReportError as err:
            bad.append(f"{path}: {err}")
            continue
        c = m["config"]
        kind = c.get("kind") or ("lunar" if c["scenario"] == "lunar" else "automata")  # older runs lack it
        knob, value = knob_of(c, trusted)
        rows.append({
            "job": _one_line(str(path.parent.relative_to(folder))), "kind": kind, "scenario": c["scenario"], "oracle": c["oracle"],
            "column": column_of(c, trusted), "heuristic": c["heuristic"], "knob": knob, "value": value,
            "at_test": c["at_test"], "schedule": json.dumps(c["schedule"], sort_keys=True),
            "num_seeds": c["num_seeds"], "failure": m["test/failure_pct"], "failure_std": m["test/failure_pct_std"],
            "failure_per_seed": m["test/failure_pct_per_seed"], "queries": m["test/queries_per_execution"],
            "train_queries_per_seed": m["train/queries_per_epoch_per_seed"],
            "reward": m.get("test/total_reward"), "reward_per_seed": m.get("test/total_reward_per_seed"),
            "metrics": m,
        })
    if bad and not skip_bad:
        raise ReportError(f"{len(bad)} job(s) cannot be reported: {'; '.join(bad)}; re-run or delete them, or pass "
                          "--skip-bad to report the others")
    for line in bad:
        print(f"tsc.report: skipped {line}", file=sys.stderr)
    if not rows:
        raise ReportError(f"no runs under {folder}: no complete metrics.json found (did the sweep finish?)")
    df = pd.DataFrame(rows)
    df["gate"] = df["column"]
    # a swept knob puts several jobs in one column: each is named by its knob's value
    swept = df.duplicated(["scenario", "oracle", "column"], keep=False) & (df.knob != "")
    df.loc[swept, "column"] = [f"{r.gate} ({knob_label(r.knob)} {r.value:g})" for r in df[swept].itertuples()]
    # a job that asks at every test step (always, at_test, no budget) tests the oracle, not
    # what it learned: its schedule may differ (+experiment=highway_learned trains it one epoch)
    unlimited = pd.Series([m["config"].get("budget", -1) < 0 for m in df.metrics], index=df.index)
    asks_always = df.heuristic.map(lambda name: bool(getattr(gate_of(name, trusted), "asks_always", False)))
    oracle_only = asks_always & df.at_test.astype(bool) & unlimited
    for scenario, group in df[~oracle_only].groupby("scenario"):
        if group["schedule"].nunique() > 1:
            raise ReportError(
                f"runs of '{scenario}' under {folder} used different schedules ({group['schedule'].nunique()} kinds); "
                "report one sweep at a time or re-run with a single schedule")
    return df


def fmt(mean: float, std: float) -> str:
    return f"{mean:.2f} ± {std:.2f}"


def stuck_seeds(per_seed: list[float]) -> tuple[int, int, float, float]:
    """The seeds stuck (failure above 50 %) of n, and the 95 % Wilson interval of their fraction."""
    k, n = sum(f > STUCK_PCT for f in per_seed), len(per_seed)
    return (k, n, *wilson(k, n))


def stuck(per_seed: list[float]) -> str:
    """The seeds stuck: k/n, the fraction and its 95 % Wilson interval."""
    k, n, lo, hi = stuck_seeds(per_seed)
    return f"{k}/{n} ({100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}])"


def cells_table(df: pd.DataFrame, report: Report, cell) -> pd.DataFrame:
    """A row per scenario and oracle, a column per heuristic (Table I's layout)."""
    table, of = {}, {}
    for (scenario, oracle), group in df.groupby(["scenario", "oracle"]):
        table[f"{scenario}/{oracle}"] = {r.column: cell(r) for r in group.itertuples()}
        of[f"{scenario}/{oracle}"] = scenario  # a name may hold a "/" itself
    scenarios = [s for s in report.order if s in set(df.scenario)] + sorted(set(df.scenario) - set(report.order))
    order = []
    for scenario in scenarios:  # the built-in oracles first, in the registry's order, then any others (panels, ...)
        rows = sorted(r for r in table if of[r] == scenario)
        order += [f"{scenario}/{o}" for o in ORACLES if f"{scenario}/{o}" in rows]
        order += [r for r in rows if r not in order]
    out = pd.DataFrame.from_dict(table, orient="index").reindex(order)
    return out[_ordered(out.columns, report, df)]


def failure_cells(df: pd.DataFrame, report: Report) -> pd.DataFrame:
    """Failure % at test, mean ± sample std over seeds."""
    return cells_table(df, report, lambda r: fmt(r.failure, r.failure_std))


def stuck_cells(df: pd.DataFrame, report: Report) -> pd.DataFrame:
    """Per cell, the seeds whose failure is above 50 % (stuck), with a 95 % interval."""
    return cells_table(df, report, lambda r: stuck(r.failure_per_seed))


def metrics_table(df: pd.DataFrame, report: Report) -> pd.DataFrame:
    """A row per metric the domain reports, a column per heuristic (Table II's layout)."""
    rows = {}
    for row in report.rows:
        rows[row.label] = {r.column: fmt(r.metrics[row.key], r.metrics.get(f"{row.key}_std", 0.0))
                           for r in df.itertuples() if row.key in r.metrics}
    out = pd.DataFrame.from_dict(rows, orient="index")
    return out[_ordered(out.columns, report, df)]


def _inside(value: float, per_seed: list[float] | None) -> str:
    """Whether a published value lies inside our seeds' spread (lowest to highest seed)."""
    if not per_seed:
        return ""
    return " (inside)" if min(per_seed) <= value <= max(per_seed) else " (outside)"


def versus_paper(tables: dict[str, tuple[Report, pd.DataFrame, pd.DataFrame]]) -> str:
    """``tables``: each table with its layout and the jobs it was made of."""
    paper = paper_results()
    compared = {name: entry for name, entry in tables.items() if entry[0].paper is not None and not entry[1].empty
                and (entry[0].layout != "cells" or set(entry[1].index) & set(paper[entry[0].paper]["rows"]))}
    if not compared:  # a domain or use cases of one's own: the paper has no table of them
        return "# Ours vs the paper\n\nThe paper publishes no table of this sweep's domains: nothing to compare with.\n"
    lines = ["# Ours vs the paper", "",
             "Each cell: ours (mean ± sample std over seeds) / the paper's (mean ± its std), and whether the paper's "
             "mean lies inside our seeds' spread (between our lowest and our highest seed). Columns are the paper's.",
             ""]
    for name, (report, table, jobs) in compared.items():
        if report.paper_columns:
            lines += ["Ours ran " + ", ".join(f"{ours} for its {theirs}" for theirs, ours in report.paper_columns.items())
                      + f" ({report.title}).", ""]
        published = paper[report.paper]
        cols = published["columns"]
        if report.layout == "cells":
            lines += ["## Table I (failure %)", "", "| case/oracle | " + " | ".join(cols) + " |",
                      "|---|" + "---|" * len(cols)]
            for row in (r for r in table.index if r in published["rows"]):  # the rows the paper has
                means, spread = published["rows"][row], published["std"][row]
                scenario, oracle = row.rsplit("/", 1)
                cells = []
                for i, c in enumerate(cols):
                    ours = report.paper_columns.get(c, c)
                    job = jobs[(jobs.scenario == scenario) & (jobs.oracle == oracle) & (jobs.column == ours)]
                    seeds = job.failure_per_seed.iloc[0] if len(job) else None
                    cells.append(f"{table.loc[row].get(ours, '–')} / {means[i]} ± {spread[i]}{_inside(means[i], seeds)}")
                lines.append(f"| {markdown(row)} | " + " | ".join(cells) + " |")
        else:
            lines += [f"## Table II ({report.title})", "", "| metric | " + " | ".join(cols) + " |",
                      "|---|" + "---|" * len(cols)]
            by_column = jobs.set_index("column")
            for row in report.rows:
                if row.paper is None or row.label not in table.index:
                    continue
                means, spread = published["rows"][row.paper], published["std"][row.paper]
                cells = []
                for i, c in enumerate(cols):
                    ours = report.paper_columns.get(c, c)
                    seeds = by_column.loc[ours, "metrics"].get(f"{row.key}_per_seed") if ours in by_column.index else None
                    cells.append(f"{table.loc[row.label].get(ours, '–')} / {means[i]} ± {spread[i]}"
                                 f"{_inside(means[i], seeds)}")
                lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


ORACLE_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")


def oracle_color(oracle: str) -> str:
    """An oracle's colour in the figures, by its place in the registry (the teacher blue, the expert red)."""
    names = list(ORACLES)
    return ORACLE_COLORS[names.index(oracle) % len(ORACLE_COLORS)] if oracle in names else "tab:gray"


def figure3(df: pd.DataFrame, path: Path, scenario: str = "combination_lock", epochs: int = 15,
            trusted: Collection[str] = ()) -> bool:
    """Queries per training epoch (the paper's Figure 3): a panel per adaptive gate
    (:attr:`tsc.gates.Gate.adaptive`, whose queries follow what the learner knows), a
    line per seed, coloured by oracle."""
    plt = _pyplot()
    adaptive = df.heuristic.map(lambda name: bool(getattr(gate_of(name, trusted), "adaptive", False)))
    # the paper's jobs: a gate's knob swept (+experiment=tradeoff) puts several in a column, each its own
    sub = df[(df.scenario == scenario) & adaptive & (df.column == df.gate)]
    if sub.empty:
        return False
    # training is the same with or without test-time queries: one job per heuristic and oracle
    sub = sub.sort_values("at_test").drop_duplicates(["heuristic", "oracle"])
    panels = [h for h in GATES if h in set(sub.heuristic)] + sorted(set(sub.heuristic) - set(GATES))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False, sharey=True)
    for ax, heuristic in zip(axes[0], panels):
        for r in sub[sub.heuristic == heuristic].itertuples():
            color = oracle_color(r.oracle)
            for k, seed_curve in enumerate(r.train_queries_per_seed):
                ax.plot(range(1, min(epochs, len(seed_curve)) + 1), seed_curve[:epochs], color=color, alpha=0.75,
                        label=r.oracle if k == 0 else None)
        ax.set_title(heuristic)
        ax.set_xlabel("training epoch")
        ax.legend()
    axes[0][0].set_ylabel("queries per epoch")
    fig.suptitle(f"Queries per training epoch ({scenario}; a line per seed, coloured by oracle)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def trust_figure(df: pd.DataFrame, path: Path) -> bool:
    """Each panel member's learned trust over training (mean over seeds, seeds thin),
    one plot per use case and panel (training only: one job per oracle)."""
    sub = df[df.metrics.map(lambda m: "train/trust_per_epoch_per_seed" in m)]
    if sub.empty:
        return False
    sub = sub.sort_values("at_test").drop_duplicates(["scenario", "oracle"])
    plt = _pyplot()
    scenarios, oracles = sorted(set(sub.scenario)), sorted(set(sub.oracle))
    fig, axes = plt.subplots(len(scenarios), len(oracles), figsize=(3.3 * len(oracles), 2.6 * len(scenarios)),
                             squeeze=False, sharey=True)
    for ax in axes.flat:
        ax.set_visible(False)
    for r in sub.itertuples():
        ax = axes[scenarios.index(r.scenario)][oracles.index(r.oracle)]
        ax.set_visible(True)
        seeds = r.metrics["train/trust_per_epoch_per_seed"]
        for k, member in enumerate(r.metrics["config"]["members"]):
            curves = [[epoch[k] for epoch in seed] for seed in seeds]
            epochs = range(1, len(curves[0]) + 1)
            for curve in curves:
                ax.plot(epochs, curve, color=f"C{k}", alpha=0.25, lw=0.8)
            ax.plot(epochs, [sum(c) / len(c) for c in zip(*curves)], color=f"C{k}", lw=2, label=member)
        ax.set_title(f"{r.scenario}\n{r.oracle}", fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("training epoch")
    fig.suptitle("Learned trust in each oracle over training (mean over seeds; thin: seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def metrics_figure(df: pd.DataFrame, report: Report, path: Path) -> bool:
    """A metrics table as bars (mean ± std over seeds, seeds as dots), with the
    paper's values as marks where it has them."""
    plt = _pyplot()
    jobs = df.set_index("column")
    columns = _ordered(list(jobs.index), report, df)
    rows = [row for row in report.rows if row.plot]
    published = paper_results()[report.paper] if report.paper else None
    fig, axes = plt.subplots(1, len(rows), figsize=(5 * len(rows), 3.8), squeeze=False)
    x = range(len(columns))
    for ax, row in zip(axes[0], rows):
        metric = [jobs.loc[c, "metrics"] for c in columns]
        ax.bar(x, [m.get(row.key, float("nan")) for m in metric], yerr=[m.get(f"{row.key}_std", 0.0) for m in metric],
               color="tab:blue", alpha=0.7, capsize=3, label="ours")
        for i, m in enumerate(metric):
            seeds = m.get(f"{row.key}_per_seed")
            if seeds:
                ax.scatter([i] * len(seeds), seeds, s=8, color="navy", zorder=3)
        if published and row.paper:
            theirs = {report.paper_columns.get(c, c): i for i, c in enumerate(published["columns"])}
            marks = [(i, published["rows"][row.paper][theirs[c]]) for i, c in enumerate(columns) if c in theirs]
            ax.scatter([i for i, _ in marks], [v for _, v in marks], marker="_", s=400, color="black", zorder=4,
                       label="paper")
        ax.set_xticks(list(x), columns, rotation=35, ha="right")
        ax.set_title(row.label)
        ax.axhline(0, color="grey", lw=0.5)
    axes[0][0].legend()
    fig.suptitle(f"{report.title}: ours, mean ± sample std over seeds (dots: seeds)"
                 + (", and the paper's" if published else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def tradeoff_table(df: pd.DataFrame, specs: dict[str, Report]) -> pd.DataFrame:
    """The trade-off figure's data: one row per job of each scenario and oracle whose
    sweep varied a gate's knob (``+experiment=tradeoff``), with its gate, knob and
    value, its seeds, oracle queries per 200 steps in training and at test (mean and
    sample std over seeds), the failure its domain plots (mean and sample std) and,
    for the domain's stuck scenarios, the seeds stuck and the 95 % Wilson interval
    of their fraction (in %). Empty when no knob took several values."""
    varied = df[df.knob != ""].groupby(["scenario", "oracle", "gate", "knob"]).value.nunique()
    pairs = {key[:2] for key, n in varied.items() if n > 1}
    rows = []
    for r in df[[pair in pairs for pair in zip(df.scenario, df.oracle)]].itertuples():
        spec, m = specs[r.kind], r.metrics
        row = {"job": r.job, "scenario": r.scenario, "oracle": r.oracle, "gate": r.gate, "knob": r.knob,
               "value": r.value, "at_test": r.at_test, "seeds": len(r.failure_per_seed)}
        for phase in ("train", "test"):
            key = f"{phase}/queries_per_200_steps"
            row.update({f"{phase}_queries": m.get(key), f"{phase}_queries_std": m.get(f"{key}_std")})
        key = spec.failure.key
        row.update(failure=key, failure_mean=m.get(key), failure_std=m.get(f"{key}_std"))
        row.update(stuck=math.nan, stuck_pct=math.nan, stuck_low=math.nan, stuck_high=math.nan)
        if r.scenario in spec.stuck:
            k, n, lo, hi = stuck_seeds(r.failure_per_seed)
            row.update(stuck=k, stuck_pct=100 * k / n, stuck_low=100 * lo, stuck_high=100 * hi)
        rows.append(row)
    points = pd.DataFrame(rows)
    if points.empty:
        return points
    read = ["train_queries", "train_queries_std", "test_queries", "test_queries_std", "failure_mean", "failure_std"]
    points[read] = points[read].apply(pd.to_numeric, errors="coerce")  # a key older runs lack: NaN
    return points.sort_values(["scenario", "oracle", "gate", "knob", "train_queries"], ignore_index=True)


GATE_COLORS = ("tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:green", "tab:brown", "tab:olive", "tab:cyan")


def gate_color(gate: str) -> str:
    """A curve's colour (``gate``: its column, "Util Train"), by its gate's place among
    the columns (so a gate keeps its colour from one figure to the next)."""
    labels = list(dict.fromkeys(c.rsplit(" ", 1)[0] for c in columns() if " Train" in c))
    label = gate.rsplit(" ", 1)[0]
    return GATE_COLORS[labels.index(label) % len(GATE_COLORS)] if label in labels else "tab:gray"


def baseline_marker(column: str) -> str:
    order = [c for c in columns()]
    return MARKERS[order.index(column) % len(MARKERS)] if column in order else "P"


def _tradeoff_points(ax, jobs: pd.DataFrame, phase: str, stuck: bool, **style) -> None:
    """Jobs at their queries per 200 steps in ``phase``, mean ± sample std over seeds,
    against their failure (mean ± std) or, ``stuck``, their seeds stuck (Wilson interval)."""
    y = jobs.stuck_pct if stuck else jobs.failure_mean
    yerr = [y - jobs.stuck_low, jobs.stuck_high - y] if stuck else jobs.failure_std
    ax.errorbar(jobs[f"{phase}_queries"], y, xerr=jobs[f"{phase}_queries_std"], yerr=yerr, capsize=2, **style)


def tradeoff_figure(points: pd.DataFrame, labels: dict[str, str], path: Path) -> None:
    """Failure against oracle queries per 200 steps, two panels per scenario and
    oracle, one above the other: training queries (every job) and test queries (the
    jobs that query at test, and the baselines). A curve per gate and knob (dashed:
    Train+Test), its points in order of queries and labelled by the knob's value; the
    baselines as black markers; mean ± sample std over seeds, or for a stuck scenario
    the seeds stuck with their 95 % Wilson interval. ``labels``: each failure key's
    axis label. Sized for a page's width (about 8 inches), its text at 9 points or more."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    pairs = list(dict.fromkeys(zip(points.scenario, points.oracle)))
    legend = {}
    with plt.rc_context({"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 9}):
        fig, axes = plt.subplots(2 * len(pairs), 1, figsize=(8, 4.2 * 2 * len(pairs) + 1.6), squeeze=False)
        for i, (scenario, oracle) in enumerate(pairs):
            jobs = points[(points.scenario == scenario) & (points.oracle == oracle)]
            stuck = bool(jobs.stuck_pct.notna().all())
            for ax, phase in zip(axes[2 * i:2 * i + 2, 0], ("train", "test")):
                _tradeoff_panel(ax, jobs, phase, stuck, legend, Line2D)
                ax.set_ylabel("seeds stuck (%), 95 % Wilson" if stuck else labels[jobs.failure.iloc[0]])
                ax.set_title(f"{scenario}/{oracle}, " + ("training" if phase == "train" else "at test (gates that query then)"))
        fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=3)
        fig.suptitle("What every query buys (mean ± sample std over seeds; points labelled by the knob's value)",
                     fontsize=11)
        fig.tight_layout(rect=(0, 1.3 / fig.get_figheight(), 1, 1))
        fig.savefig(path, dpi=120)
    plt.close(fig)


def _tradeoff_panel(ax, jobs: pd.DataFrame, phase: str, stuck: bool, legend: dict, Line2D) -> None:
    """One panel of :func:`tradeoff_figure`: the gates' curves and the baselines in ``phase``."""
    shown = jobs if phase == "train" else jobs[jobs.at_test | (jobs.knob == "")]
    for (gate, knob), curve in shown[shown.knob != ""].groupby(["gate", "knob"], sort=False):
        curve = curve.sort_values(f"{phase}_queries")
        style = dict(marker="o", ls="--" if gate.endswith("+Test") else "-", color=gate_color(gate))
        _tradeoff_points(ax, curve, phase, stuck, **style, ms=5, lw=1.4)
        for r in curve.itertuples():
            ax.annotate(f"{r.value:g}", (getattr(r, f"{phase}_queries"), r.stuck_pct if stuck else r.failure_mean),
                        textcoords="offset points", xytext=(3, 4), fontsize=8.5, color=style["color"])
        legend.setdefault(f"{gate} ({knob_label(knob)})", Line2D([], [], **style))
    for gate, baseline in shown[shown.knob == ""].groupby("gate", sort=False):
        style = dict(marker=baseline_marker(gate), ls="", color="black")
        _tradeoff_points(ax, baseline, phase, stuck, **style, ms=8)
        legend.setdefault(gate, Line2D([], [], **style))
    ax.set_xscale("symlog", linthresh=1.0)  # from none to every step
    ax.set_xlim(-0.3, 400)
    ax.set_xlabel(f"oracle queries per 200 {'training' if phase == 'train' else 'test'} steps")
    ax.grid(alpha=0.3)


def table_files(table: pd.DataFrame, name: str) -> dict[str, str]:
    """A table as Markdown, CSV and LaTeX, by file name (the Markdown's text escaped)."""
    shown = table.rename(index=markdown, columns=markdown).map(lambda v: markdown(v) if isinstance(v, str) else v)
    return {f"{name}.md": shown.to_markdown() + "\n", f"{name}.csv": table.to_csv(),
            f"{name}.tex": table.to_latex(escape=True)}


def figure(draw, *args) -> bytes | None:
    """The PNG that ``draw(*args, <a file>)`` draws (None: nothing to draw); stored
    names drawn as they are (no ``$...$`` read as math)."""
    buffer = io.BytesIO()
    with _pyplot().rc_context({"text.parse_math": False}):
        drawn = draw(*args, buffer) is not False
    return buffer.getvalue() if drawn else None


def report(folder: Path, out: Path | None = None, skip_bad: bool = False, trusted: Collection[str] = (),
           config_dirs: Collection[str] = ()) -> list[Path]:
    """The tables and figures of a sweep folder, written into ``out`` (default: the
    folder) once all are made, each whole, none through a link. ``trusted``: the
    domain modules (not built in) that the user named, which the runs' stored kinds
    may name, and those that the scenario files of the user's ``config_dirs`` name
    (the sweep's scenarios' files only are read)."""
    folder = Path(folder)
    for config_folder in config_dirs:
        register_config_dir(config_folder)
    if not folder.is_dir():
        raise ReportError(f"{folder} is not a folder; pass the sweep folder (hydra.sweep.dir)")
    df = collect(folder, skip_bad, trusted)
    trusted = set(trusted) | vouched_kinds(list(config_dirs), sorted(set(df.scenario)))
    try:  # a stored kind imports a module only if the user named it
        specs = {kind: domain_for(kind, trusted).report for kind in df.kind.unique()}
    except ScenarioError as err:
        raise ReportError(str(err)) from None
    files, tables = {}, {}
    for kind, jobs in df.groupby("kind"):
        spec = specs[kind]
        if spec.layout == "cells":
            tables[spec.name] = (spec, failure_cells(jobs, spec), jobs)
            files |= table_files(tables[spec.name][1], spec.name)
            files |= table_files(stuck_cells(jobs, spec), f"{spec.name}_stuck")
        else:
            # a table per scenario and oracle (its columns are heuristics); the paper's is the teacher's
            for (scenario, oracle), group in jobs.groupby(["scenario", "oracle"]):
                name = spec.name if scenario == kind else f"{spec.name}_{scenario}"
                table = metrics_table(group, spec)
                if oracle == next(iter(ORACLES)):  # the teacher's table is named after the domain (Table II's)
                    tables[name] = (spec, table, group)
                else:
                    name = f"{name}_{oracle}"
                files |= table_files(table, name)
                files[f"{name}.png"] = figure(metrics_figure, group, spec)
    files["figure3.png"] = figure(lambda jobs, out: figure3(jobs, out, trusted=trusted), df)
    files["trust.png"] = figure(trust_figure, df)
    points = tradeoff_table(df, specs)
    if not points.empty:
        files["tradeoff.csv"] = points.to_csv(index=False)
        files["tradeoff.png"] = figure(tradeoff_figure, points,
                                       {spec.failure.key: spec.failure.label for spec in specs.values()})
    files["ours_vs_paper.md"] = versus_paper(tables)
    per_seed = df[["job", "failure", "failure_std", "failure_per_seed", "queries", "reward", "reward_per_seed"]]
    files["jobs.csv"] = per_seed.to_csv(index=False)
    out = make_folder(out or folder, follow=True)
    written = {out / name: content for name, content in files.items() if content is not None}
    write_all(written)
    return list(written)


def main(argv: list[str] | None = None) -> int:
    parser = Parser(
        prog="tsc-report", description="Tables and figures from a sweep: every job's metrics.json below the folder, "
        "in the layout of its domain (the paper's Tables I and II, Figure 3, the trade-off curves), as Markdown, CSV "
        "and LaTeX, beside the paper's values (also: python -m tsc.report).")
    parser.add_argument("--version", action="version", version=f"tsc {__version__}")
    parser.add_argument("folder", type=Path, help="a sweep folder (holds job folders with metrics.json)")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: the sweep folder)")
    parser.add_argument("--config-dir", action="append", default=[], dest="config_dirs",
                        help="your config folder (as given to tsc.train), whose domain modules the sweep's runs name")
    parser.add_argument("--domain", action="append", default=[], metavar="MODULE",
                        help="a domain module the sweep's runs name, which you trust to import")
    parser.add_argument("--skip-bad", action="store_true",
                        help="report the jobs that can be read, naming the others (default: refuse)")
    args = parser.parse_args(argv)

    def written() -> None:
        for path in report(args.folder, args.out, args.skip_bad, args.domain, args.config_dirs):
            print(path)

    return run("tsc.report:", written, errors=(ReportError,))


if __name__ == "__main__":
    sys.exit(main())
