"""Aggregating result files: per-task mean ± std, IQM with 95% stratified-bootstrap CIs (rliable), tables, plots.

Every number in the report comes from the result files it reads; the report says which files, which command
made them, on which machines and when.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_dex.benchmark.cells import BIPSM, DOMAIN_OF, ECM, PSM, load_result
from sb3_dex.fileio import atomic_save, atomic_write, atomic_write_json

TABLE_TASKS = ECM + PSM + BIPSM
DOMAINS = {"ECM": ECM, "PSM": PSM, "Bi-PSM": BIPSM}
NAMES = {
    "dex": "DEX",
    "dex_ac": "DEX-AC",
    "dex_ra": "DEX-RA",
    "dex_bc": "DEX-BC",
    "ddpgbc": "DDPGBC",
    "col": "CoL",
    "td3": "TD3+HER",
    "ddpg": "DDPG+HER",
    "sac": "SAC+HER",
    "bc": "BC",
    "vinn": "VINN",
    "sqil": "SQIL",
    "awac": "AWAC",
    "amp": "AMP",
}
SHORT = {
    "ECMReach-v0": "ECMReach",
    "MisOrient-v0": "MisOrient",
    "StaticTrack-v0": "StaticTrack",
    "ActiveTrack-v0": "ActiveTrack",
    "NeedleReach-v0": "NeedleReach",
    "GauzeRetrieve-v0": "GauzeRetrieve",
    "NeedlePick-v0": "NeedlePick",
    "PegTransfer-v0": "PegTransfer",
    "NeedleRegrasp-v0": "NeedleRegrasp",
    "BiPegTransfer-v0": "BiPegTransfer",
}
CURVE_DASHES = ["-", (0, (5, 2)), (0, (1, 1.5)), (0, (5, 2, 1, 2))]

#: DEX's success after 100k env steps with 100 demonstrations in the paper's Table I, shown beside ours
PAPER_DEX = {
    "ECMReach-v0": 1.00,
    "MisOrient-v0": 0.99,
    "StaticTrack-v0": 1.00,
    "ActiveTrack-v0": 0.94,
    "NeedleReach-v0": 1.00,
    "GauzeRetrieve-v0": 0.73,
    "NeedlePick-v0": 0.94,
    "PegTransfer-v0": 0.73,
    "NeedleRegrasp-v0": 0.63,
    "BiPegTransfer-v0": 0.18,
}


def load_records(folders: Iterable[Path]) -> list[dict[str, Any]]:
    """Every complete result record under ``folders`` (recursively; claims, failures and checkpoints are skipped)."""
    records = []
    for folder in folders:
        for path in sorted(Path(folder).rglob("*.json")):
            if {"claims", "failures", "partial", "demos"} & set(path.relative_to(folder).parts[:-1]):
                continue
            record = load_result(path)
            if record is not None:
                record["_file"] = str(path)
                records.append(record)
    return records


def _key(record: dict[str, Any]) -> tuple[str, str, int]:
    cell = record["cell"]
    return cell["algo"], cell["task"], int(cell["seed"])


def main_setting(records: Sequence[dict[str, Any]]) -> tuple[int, int, dict[str, Any]]:
    """(steps, n_demos, overrides) of Table I: the paper's (100 demos, no overrides) at the most common step count
    when such runs exist, else the most common setting."""
    counts: dict[tuple[int, int, str], int] = defaultdict(int)
    for record in records:
        cell = record["cell"]
        counts[(cell["steps"], cell["n_demos"], json.dumps(cell["overrides"], sort_keys=True))] += 1
    paper = {key: n for key, n in counts.items() if key[1] == 100 and key[2] == "{}"}
    steps, n_demos, overrides = max(paper or counts, key=lambda key: (counts[key], key[0]))
    return steps, n_demos, json.loads(overrides)


def select(
    records: Sequence[dict[str, Any]],
    steps: int | None = None,
    n_demos: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, dict[str, dict[int, dict[str, Any]]]]:
    """records[algo][task][seed] for one setting (unspecified parts: those of :func:`main_setting`)."""
    out: dict[str, dict[str, dict[int, dict[str, Any]]]] = defaultdict(lambda: defaultdict(dict))
    if not records:
        return out
    default_steps, default_demos, default_overrides = main_setting(records)
    steps = default_steps if steps is None else steps
    n_demos = default_demos if n_demos is None else n_demos
    overrides = default_overrides if overrides is None else overrides
    for record in records:
        cell = record["cell"]
        if cell["steps"] != steps or cell["overrides"] != overrides:
            continue
        if cell["n_demos"] != n_demos and _uses_demos(record):
            continue
        algo, task, seed = _key(record)
        out[algo][task][seed] = record
    return out


def _uses_demos(record: dict[str, Any]) -> bool:
    return record["cell"]["algo"] not in ("td3", "ddpg", "sac")


def score_matrix(by_task: dict[str, dict[int, dict[str, Any]]], tasks: Sequence[str]) -> np.ndarray | None:
    """``(runs, tasks)`` final scores using the seeds every task has; None if a task has no run."""
    if not all(by_task.get(task) for task in tasks):
        return None
    seeds = sorted(set.intersection(*(set(by_task[task]) for task in tasks)))
    if not seeds:
        return None
    return np.array([[by_task[task][seed]["score"] for task in tasks] for seed in seeds], dtype=float)


def iqm_with_ci(matrices: dict[str, np.ndarray], reps: int = 20_000, seed: int = 0) -> dict[str, tuple[float, float, float]]:
    """IQM and its 95% stratified-bootstrap confidence interval per algorithm (rliable)."""
    from rliable import library as rly
    from rliable import metrics

    if not matrices:
        return {}
    with warnings.catch_warnings():
        # rliable hands its RandomState to arch, which announces a change of default users cannot act on
        warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
        point, interval = rly.get_interval_estimates(
            matrices, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps, random_state=np.random.RandomState(seed)
        )
    return {algo: (float(point[algo][0]), float(interval[algo][0, 0]), float(interval[algo][1, 0])) for algo in matrices}


def _domains(tasks: set[str]) -> dict[str, list[str]]:
    """The paper's domains in its column order, then any other task under "Other"."""
    known = {domain: [t for t in domain_tasks if t in tasks] for domain, domain_tasks in DOMAINS.items()}
    other = sorted(tasks - set(TABLE_TASKS))
    return {domain: ts for domain, ts in {**known, "Other": other}.items() if ts}


def _order(algos: Iterable[str]) -> list[str]:
    rank = {name: i for i, name in enumerate(NAMES)}
    return sorted(algos, key=lambda a: (rank.get(a, len(rank)), a))


def table_one(records: Sequence[dict[str, Any]], reps: int = 20_000) -> tuple[str, dict[str, Any]]:
    """Markdown laid out like the paper's Table I, and the aggregate numbers behind it."""
    data = select(records)
    algos = _order(data)
    domains = _domains({t for a in algos for t in data[a]})
    tasks = [t for domain_tasks in domains.values() for t in domain_tasks]
    aggregates: dict[str, Any] = {}
    columns: list[tuple[str, Any]] = []
    for domain, domain_tasks in domains.items():
        present = [t for t in domain_tasks if t in tasks]
        if not present:
            continue
        columns += [(SHORT.get(t, t), t) for t in present]
        matrices = {a: m for a in algos if (m := score_matrix(data[a], present)) is not None}
        aggregates[domain] = {
            "tasks": present,
            "iqm": iqm_with_ci(matrices, reps),
            "runs": {a: len(m) for a, m in matrices.items()},
        }
        columns.append((f"**{domain} IQM**", ("iqm", domain)))
    overall = {a: m for a in algos if (m := score_matrix(data[a], tasks)) is not None}
    if len(aggregates) > 1 and overall:
        aggregates["Overall"] = {
            "tasks": tasks,
            "iqm": iqm_with_ci(overall, reps),
            "runs": {a: len(m) for a, m in overall.items()},
        }
        columns.append(("**Overall IQM**", ("iqm", "Overall")))
    lines = ["| Method | " + " | ".join(name for name, _ in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for algo in algos:
        cells = []
        for _, what in columns:
            if isinstance(what, tuple):
                value = aggregates[what[1]]["iqm"].get(algo)
                cells.append(f"**{value[0]:.2f}** [{value[1]:.2f}, {value[2]:.2f}]" if value else "–")
            else:
                runs = data[algo].get(what, {})
                scores = [r["score"] for r in runs.values()]
                cells.append(f"{np.mean(scores):.2f} ± {np.std(scores):.2f} ({len(scores)})" if scores else "–")
        lines.append(f"| {NAMES.get(algo, algo)} | " + " | ".join(cells) + " |")
    if "dex" in algos and main_setting(records) == (100_000, 100, {}):
        paper = [f"{PAPER_DEX[what]:.2f}" if what in PAPER_DEX else "–" for _, what in columns]
        lines.append("| *DEX in the paper* | " + " | ".join(paper) + " |")
    return "\n".join(lines), aggregates


def table_two(records: Sequence[dict[str, Any]]) -> str:
    """DEX success per task for each number of demonstrations (the paper's Table II)."""
    rows = {}
    for n_demos in sorted({r["cell"]["n_demos"] for r in records if r["cell"]["algo"] == "dex"}):
        data = select(records, n_demos=n_demos).get("dex", {})
        if data:
            rows[n_demos] = data
    if len(rows) < 2:
        return ""
    tasks = [t for ts in _domains({t for d in rows.values() for t in d}).values() for t in ts]
    lines = ["| Demos | " + " | ".join(SHORT.get(t, t) for t in tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for n_demos, data in rows.items():
        cells = []
        for task in tasks:
            scores = [r["score"] for r in data.get(task, {}).values()]
            cells.append(f"{np.mean(scores):.2f} ± {np.std(scores):.2f} ({len(scores)})" if scores else "–")
        lines.append(f"| {n_demos} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_curves(records: Sequence[dict[str, Any]], path: Path) -> None:
    """Learning curves per task: mean ± std over seeds of the evaluation score against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = select(records)
    tasks = [t for ts in _domains({t for a in data for t in data[a]}).values() for t in ts]
    cols = min(4, len(tasks))
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    legend: dict[int, Any] = {}
    for ax, task in zip(axes.flat, tasks, strict=False):
        for index, algo in enumerate(_order(data)):
            runs = list(data[algo].get(task, {}).values())
            if not runs:
                continue
            steps = sorted(set.intersection(*(set(int(p[0]) for p in r["curve"]) for r in runs)))
            if not steps:
                continue
            values = np.array([[dict((int(p[0]), p[1]) for p in r["curve"])[s] for s in steps] for r in runs])
            mean, std = values.mean(0), values.std(0)
            # One colour and dash per method in every panel, so methods with identical curves stay visible; markers
            # show methods evaluated only once (imitation methods without training).
            style = dict(color=f"C{index % 10}", linestyle=CURVE_DASHES[index % len(CURVE_DASHES)])
            (line,) = ax.plot(steps, mean, label=NAMES.get(algo, algo), linewidth=1.6, marker="o", markersize=3, **style)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=style["color"])
            legend.setdefault(index, line)
        ax.set_title(SHORT.get(task, task))
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean reward / step" if task == "ActiveTrack-v0" else "success rate")
        ax.set_ylim(-0.02, 1.02)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    if legend:
        lines = [legend[index] for index in sorted(legend)]
        labels = [line.get_label() for line in lines]
        fig.legend(lines, labels, loc="lower center", ncol=min(6, len(labels)), bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    atomic_save(path, lambda handle: fig.savefig(handle, format="png", dpi=90, bbox_inches="tight"))
    plt.close(fig)


def plot_intervals(aggregates: dict[str, Any], path: Path) -> None:
    """IQM point estimates and 95% CIs per domain (and overall), one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    domains = [d for d in aggregates if aggregates[d]["iqm"]]
    if not domains:
        return
    fig, axes = plt.subplots(
        1,
        len(domains),
        figsize=(3.6 * len(domains), 0.5 + 0.45 * max(len(aggregates[d]["iqm"]) for d in domains)),
        squeeze=False,
    )
    for ax, domain in zip(axes.flat, domains, strict=True):
        estimates = aggregates[domain]["iqm"]
        algos = _order(estimates)[::-1]
        for row, algo in enumerate(algos):
            point, low, high = estimates[algo]
            ax.barh(row, high - low, left=low, height=0.6, alpha=0.6)
            ax.plot([point, point], [row - 0.3, row + 0.3], color="k")
        ax.set_yticks(range(len(algos)), [NAMES.get(a, a) for a in algos])
        ax.set_xlim(-0.02, 1.02)
        ax.set_title(f"{domain} (IQM, 95% CI)")
        ax.set_xlabel("success rate")
    fig.tight_layout()
    atomic_save(path, lambda handle: fig.savefig(handle, format="png", dpi=90))
    plt.close(fig)


def _partial_domains(aggregates: dict[str, Any]) -> list[str]:
    """A line for each domain IQM that covers only some of the domain's tasks (a sweep still in progress)."""
    lines = []
    for domain, aggregate in aggregates.items():
        expected = DOMAINS.get(domain, TABLE_TASKS if domain == "Overall" else aggregate["tasks"])
        if len(aggregate["tasks"]) < len(expected):
            covered = ", ".join(SHORT.get(t, t) for t in aggregate["tasks"])
            lines.append(f"\n{domain} IQM over {len(aggregate['tasks'])} of its {len(expected)} tasks so far: {covered}.")
    return lines


def write_report(folders: Sequence[Path], out: Path, command: str, reps: int = 20_000, notes: str | None = None) -> Path:
    """Write ``<out>.md`` with the tables and ``<out>_*.png`` plots; return the markdown path."""
    records = load_records(folders)
    if not records:
        raise FileNotFoundError(f"no result files under {', '.join(map(str, folders))}")
    table, aggregates = table_one(records, reps)
    setting = main_setting(records)
    table2 = table_two(records)
    out.parent.mkdir(parents=True, exist_ok=True)
    curves, intervals = out.parent / f"{out.name}_curves.png", out.parent / f"{out.name}_iqm.png"
    plot_curves(records, curves)
    plot_intervals(aggregates, intervals)
    hosts = sorted(
        {f"{r['host']['platform']} ({r['host']['cpus']} CPUs, {r['host']['torch_threads']} torch thread)" for r in records}
    )
    dates = sorted(r["finished"][:10] for r in records)
    period = f"on {dates[0]}" if dates[0] == dates[-1] else f"between {dates[0]} and {dates[-1]}"
    revisions = sorted({str(r.get("git_revision")) for r in records})
    wall = [r["wall_time_s"] for r in records]
    episodes = " or ".join(str(n) for n in sorted({r["cell"]["eval_episodes"] for r in records}))
    lines = [
        f"# Benchmark results ({len(records)} runs)",
        "",
        f"Generated by `{command}` from the result files in {', '.join(f'`{os.fspath(f)}`' for f in folders)}; "
        "every number below comes from those files.",
        "",
        f"- Runs finished {period}, code revisions {', '.join(f'`{r}`' for r in revisions)}.",
        f"- Hardware: {'; '.join(hosts)}. Median wall time per run {np.median(wall) / 60:.1f} min.",
        f"- Protocol: success rate at the last step of {episodes} deterministic evaluation episodes of a separate env, "
        "after the stated number of env steps (ActiveTrack: mean reward per step). Cells show mean ± std over seeds "
        "(number of seeds); IQM columns show the interquartile mean over runs × tasks (the seeds that every task of the "
        f"domain has) with its 95% stratified-bootstrap confidence interval (rliable, {reps} replications).",
        "",
        f"## Table I: success after {setting[0]} env steps, {setting[1]} demonstrations"
        + (f", settings {setting[2]}" if setting[2] else ""),
        "",
        table,
        *_partial_domains(aggregates),
        "",
        f"![learning curves]({curves.name})",
        "",
        f"![IQM per domain]({intervals.name})",
    ]
    if table2:
        lines += ["", "## Table II: DEX with fewer demonstrations", "", table2]
    if notes:
        lines += ["", "## Notes", "", notes.strip()]
    with atomic_write(out.with_suffix(".md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    atomic_write_json(out.parent / f"{out.name}_aggregates.json", aggregates)
    return out.with_suffix(".md")


__all__ = ["DOMAIN_OF", "PAPER_DEX", "load_records", "plot_curves", "plot_intervals", "table_one", "table_two", "write_report"]
