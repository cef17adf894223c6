"""``python -m tsc.report <sweep folder>``: the paper's tables and Figure 3 from a sweep.

Collects every job's ``metrics.json`` below the folder and writes, into it (or
``--out``): Table I and/or Table II in the paper's layout (mean ± std over seeds)
as Markdown, CSV and LaTeX, Figure 3 and Table II as PNG, and ``ours_vs_paper.md`` beside the
published values shipped in ``tsc/data/paper_results.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path

import pandas as pd

from tsc.stats import STUCK_PCT, wilson

SCENARIO_ORDER = ["cases", "strategy", "combination_lock"]
# Our columns, named by what ran. The paper's Table I "Entropy" and "Util" query in
# training and test (its caption); its Table II columns are our presets' training-only runs.
COLUMNS = ["No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train+Test", "Util Train+Test",
           "RL Train", "RL Train+Test", "Entropy Train", "Util Train"]
LUNAR_COLUMNS = ["No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train", "Util Train", "RL Train"]
PAPER_COLUMNS = {  # the paper's column -> ours
    "table1": {"Entropy": "Entropy Train+Test", "Util": "Util Train+Test"},
    "table2": {"Entropy": "Entropy Train", "Util": "Util Train", "RL": "RL Train"},
}


class ReportError(RuntimeError):
    """A sweep folder the report cannot turn into tables."""


def paper_results() -> dict:
    return json.loads(resources.files("tsc").joinpath("data/paper_results.json").read_text())


def column_of(heuristic: str, at_test: bool) -> str:
    """A job's column, named by what it ran: queries in training only or also in test."""
    if heuristic in ("none", "random"):
        return {"none": "No Oracle", "random": "Random"}[heuristic]
    name = {"rl": "RL"}.get(heuristic, heuristic.capitalize())
    return f"{name} Train+Test" if at_test else f"{name} Train"


def collect(folder: Path) -> pd.DataFrame:
    """One row per job: its config and its metrics."""
    rows = []
    for path in sorted(folder.rglob("metrics.json")):
        try:
            m = json.loads(path.read_text())
        except ValueError:
            continue
        if "test/failure_pct" not in m:
            continue
        c = m["config"]
        rows.append({
            "job": str(path.parent.relative_to(folder)), "scenario": c["scenario"], "oracle": c["oracle"],
            "column": column_of(c["heuristic"], c["at_test"]), "heuristic": c["heuristic"],
            "at_test": c["at_test"], "schedule": json.dumps(c["schedule"], sort_keys=True),
            "num_seeds": c["num_seeds"], "failure": m["test/failure_pct"], "failure_std": m["test/failure_pct_std"],
            "failure_per_seed": m["test/failure_pct_per_seed"], "queries": m["test/queries_per_execution"],
            "queries_std": m.get("test/queries_per_execution_std", 0.0),
            "train_queries_per_seed": m["train/queries_per_epoch_per_seed"],
            "reward": m.get("test/total_reward"), "reward_std": m.get("test/total_reward_std"),
            "reward_per_seed": m.get("test/total_reward_per_seed"),
            "train_uses": m.get("train/queries_per_200_steps"), "train_uses_std": m.get("train/queries_per_200_steps_std"),
            "test_uses": m.get("test/queries_per_200_steps"), "test_uses_std": m.get("test/queries_per_200_steps_std"),
        })
    if not rows:
        raise ReportError(f"no runs under {folder}: no complete metrics.json found (did the sweep finish?)")
    df = pd.DataFrame(rows)
    for scenario, group in df.groupby("scenario"):
        if group["schedule"].nunique() > 1:
            raise ReportError(
                f"runs of '{scenario}' under {folder} used different schedules ({group['schedule'].nunique()} kinds); "
                "report one sweep at a time or re-run with a single schedule")
    return df


def fmt(mean: float, std: float) -> str:
    return f"{mean:.2f} ± {std:.2f}"


def stuck(per_seed: list[float]) -> str:
    """The seeds stuck (failure above 50 %): k/n, the fraction and its 95 % Wilson interval."""
    k, n = sum(f > STUCK_PCT for f in per_seed), len(per_seed)
    lo, hi = wilson(k, n)
    return f"{k}/{n} ({100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}])"


def _automata_table(df: pd.DataFrame, cell) -> pd.DataFrame:
    auto = df[df.scenario != "lunar"]
    if auto.empty:
        return pd.DataFrame()
    table = {}
    for (scenario, oracle), group in auto.groupby(["scenario", "oracle"]):
        table[f"{scenario}/{oracle}"] = {r.column: cell(r) for r in group.itertuples()}
    order = [f"{s}/{o}" for s in SCENARIO_ORDER + sorted(set(auto.scenario) - set(SCENARIO_ORDER))
             for o in ("teacher", "expert") if f"{s}/{o}" in table]
    out = pd.DataFrame.from_dict(table, orient="index").reindex(order)
    return out[[c for c in COLUMNS if c in out.columns] + [c for c in out.columns if c not in COLUMNS]]


def table1(df: pd.DataFrame) -> pd.DataFrame:
    """Failure % at test, mean ± sample std over seeds."""
    return _automata_table(df, lambda r: fmt(r.failure, r.failure_std))


def table1_stuck(df: pd.DataFrame) -> pd.DataFrame:
    """Per cell, the seeds whose failure is above 50 % (stuck), with a 95 % interval."""
    return _automata_table(df, lambda r: stuck(r.failure_per_seed))


def table2(df: pd.DataFrame) -> pd.DataFrame:
    lunar = df[df.scenario == "lunar"]
    if lunar.empty:
        return pd.DataFrame()
    rows = {"Failure rate (%)": {}, "Oracle use (len=200)": {}, "Total reward": {}, "Oracle use at test (len=200)": {}}
    for r in lunar.itertuples():
        rows["Failure rate (%)"][r.column] = fmt(r.failure, r.failure_std)
        rows["Oracle use (len=200)"][r.column] = fmt(r.train_uses, r.train_uses_std)  # the paper counts training use
        rows["Total reward"][r.column] = fmt(r.reward, r.reward_std)
        rows["Oracle use at test (len=200)"][r.column] = fmt(r.test_uses, r.test_uses_std)
    out = pd.DataFrame.from_dict(rows, orient="index")
    return out[[c for c in LUNAR_COLUMNS if c in out.columns]]


def _inside(value: float, per_seed: list[float] | None) -> str:
    """Whether a published value lies inside our seeds' spread (lowest to highest seed)."""
    if not per_seed:
        return ""
    return " (inside)" if min(per_seed) <= value <= max(per_seed) else " (outside)"


def versus_paper(df: pd.DataFrame, t1: pd.DataFrame, t2: pd.DataFrame) -> str:
    paper = paper_results()
    lines = ["# Ours vs the paper", "",
             "Each cell: ours (mean ± sample std over seeds) / the paper's (mean ± its std), and whether the paper's "
             "mean lies inside our seeds' spread (between our lowest and our highest seed). Columns are the paper's; "
             "ours ran " + ", ".join(f"{ours} for its {theirs}" for theirs, ours in PAPER_COLUMNS["table1"].items())
             + " in Table I.", ""]
    if not t1.empty:
        cols = paper["table1"]["columns"]
        auto = df[df.scenario != "lunar"]
        lines += ["## Table I (failure %)", "", "| case/oracle | " + " | ".join(cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for row in t1.index:
            published, spread = paper["table1"]["rows"].get(row), paper["table1"]["std"].get(row)
            scenario, oracle = row.rsplit("/", 1)
            cells = []
            for i, c in enumerate(cols):
                ours = PAPER_COLUMNS["table1"].get(c, c)
                job = auto[(auto.scenario == scenario) & (auto.oracle == oracle) & (auto.column == ours)]
                seeds = job.failure_per_seed.iloc[0] if len(job) else None
                theirs = f"{published[i]} ± {spread[i]}{_inside(published[i], seeds)}" if published else "–"
                cells.append(f"{t1.loc[row].get(ours, '–')} / {theirs}")
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
        lines.append("")
    if not t2.empty:
        cols = paper["table2"]["columns"]
        lunar = df[df.scenario == "lunar"].set_index("column")
        keys = dict(zip(t2.index[:3], ["failure_pct", "oracle_uses_per_200", "total_reward"]))
        seeds_of = {"failure_pct": "failure_per_seed", "total_reward": "reward_per_seed"}
        lines += ["## Table II (Lunar Lander, teacher)", "", "| metric | " + " | ".join(cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for row in t2.index[:3]:
            key = keys[row]
            published, spread = paper["table2"]["rows"][key], paper["table2"]["std"][key]
            cells = []
            for i, c in enumerate(cols):
                ours = PAPER_COLUMNS["table2"].get(c, c)
                seeds = lunar.loc[ours, seeds_of[key]] if key in seeds_of and ours in lunar.index else None
                cells.append(f"{t2.loc[row].get(ours, '–')} / {published[i]} ± {spread[i]}{_inside(published[i], seeds)}")
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure3(df: pd.DataFrame, path: Path, scenario: str = "combination_lock", epochs: int = 15) -> bool:
    """Queries per training epoch, one panel per heuristic, one line per seed."""
    plt = _pyplot()
    sub = df[(df.scenario == scenario) & df.heuristic.isin(["entropy", "util", "rl"])]
    if sub.empty:
        return False
    # training is the same with or without test-time queries: one job per heuristic and oracle
    sub = sub.sort_values("at_test").drop_duplicates(["heuristic", "oracle"])
    panels = [h for h in ("entropy", "util", "rl") if h in set(sub.heuristic)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False, sharey=True)
    for ax, heuristic in zip(axes[0], panels):
        for r in sub[sub.heuristic == heuristic].itertuples():
            color = "tab:blue" if r.oracle == "teacher" else "tab:red"
            for k, seed_curve in enumerate(r.train_queries_per_seed):
                ax.plot(range(1, min(epochs, len(seed_curve)) + 1), seed_curve[:epochs], color=color, alpha=0.75,
                        label=r.oracle if k == 0 else None)
        ax.set_title(heuristic)
        ax.set_xlabel("training epoch")
        ax.legend()
    axes[0][0].set_ylabel("queries per epoch")
    fig.suptitle(f"Queries per training epoch ({scenario}; teacher blue, expert red)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def table2_figure(df: pd.DataFrame, path: Path) -> bool:
    """Table II as bars (mean ± std over seeds, seeds as dots) beside the paper's values."""
    plt = _pyplot()
    lunar = df[df.scenario == "lunar"].set_index("column")
    if lunar.empty:
        return False
    columns = [c for c in LUNAR_COLUMNS if c in lunar.index]
    published = paper_results()["table2"]
    panels = [("failure", "failure_std", "failure_per_seed", "failure rate (%)", "failure_pct"),
              ("train_uses", "train_uses_std", None, "oracle use per 200 training steps", "oracle_uses_per_200"),
              ("reward", "reward_std", "reward_per_seed", "total reward", "total_reward")]
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    x = range(len(columns))
    for ax, (mean, std, seeds, title, key) in zip(axes, panels):
        ax.bar(x, [lunar.loc[c, mean] for c in columns], yerr=[lunar.loc[c, std] for c in columns],
               color="tab:blue", alpha=0.7, capsize=3, label="ours")
        if seeds:
            for i, c in enumerate(columns):
                ax.scatter([i] * len(lunar.loc[c, seeds]), lunar.loc[c, seeds], s=8, color="navy", zorder=3)
        theirs = {PAPER_COLUMNS["table2"].get(c, c): i for i, c in enumerate(published["columns"])}
        paper = [published["rows"][key][theirs[c]] for c in columns]
        ax.scatter(x, paper, marker="_", s=400, color="black", zorder=4, label="paper")
        ax.set_xticks(list(x), columns, rotation=35, ha="right")
        ax.set_title(title)
        ax.axhline(0, color="grey", lw=0.5)
    axes[0].legend()
    fig.suptitle("Table II, Lunar Lander (teacher): ours, mean ± sample std over seeds (dots: seeds), and the paper's")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_table(table: pd.DataFrame, stem: Path) -> None:
    table.to_csv(stem.with_suffix(".csv"))
    stem.with_suffix(".md").write_text(table.to_markdown() + "\n")
    stem.with_suffix(".tex").write_text(table.to_latex(escape=True))


def report(folder: Path, out: Path | None = None) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(f"{folder} is not a folder; pass the sweep folder (hydra.sweep.dir)")
    out = Path(out or folder)
    out.mkdir(parents=True, exist_ok=True)
    df = collect(folder)
    written = []
    t1, t2 = table1(df), table2(df)
    if not t1.empty:
        write_table(t1, out / "table1")
        write_table(table1_stuck(df), out / "table1_stuck")
        written += [out / f"{t}.{e}" for t in ("table1", "table1_stuck") for e in ("md", "csv", "tex")]
    if not t2.empty:
        write_table(t2, out / "table2")
        written += [out / f"table2.{e}" for e in ("md", "csv", "tex")]
    if table2_figure(df, out / "table2.png"):
        written.append(out / "table2.png")
    if figure3(df, out / "figure3.png"):
        written.append(out / "figure3.png")
    (out / "ours_vs_paper.md").write_text(versus_paper(df, t1, t2))
    written.append(out / "ours_vs_paper.md")
    per_seed = df[["job", "failure", "failure_std", "failure_per_seed", "queries", "reward", "reward_per_seed"]]
    per_seed.to_csv(out / "jobs.csv", index=False)
    written.append(out / "jobs.csv")
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tsc.report", description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a sweep folder (holds job folders with metrics.json)")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: the sweep folder)")
    args = parser.parse_args(argv)
    try:
        for path in report(args.folder, args.out):
            print(path)
    except ReportError as err:
        print(f"tsc.report: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
