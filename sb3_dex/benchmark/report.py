"""Aggregating result files: per-task mean ± std, IQM with 95% stratified-bootstrap CIs (as rliable), tables, plots.

Beside Table I (each method aggregated over its own runs) the report compares the methods on the runs they share,
so that results of partial shards can be compared: IQMs over the (task, seed) cells all compared methods have, the
probability of improvement of DEX over each other method, performance profiles and sample-efficiency curves; and
the Fig. 4 sweeps of DEX's α and k when their result files exist.

Every number in the report comes from the result files it reads; the report says which files, which command
made them, on which machines and when.
"""

from __future__ import annotations

import inspect
import json
import os
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_dex.baselines.presets import preset
from sb3_dex.benchmark.cells import BIPSM, DOMAIN_OF, ECM, PSM, load_result, preset_of
from sb3_dex.fileio import atomic_save, atomic_write, atomic_write_json

TABLE_TASKS = ECM + PSM + BIPSM
DOMAINS = {"ECM": ECM, "PSM": PSM, "Bi-PSM": BIPSM}
NAMES = {
    "dex": "DEX",
    "prodex": "ProDEX",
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
    """Every complete result record under ``folders`` (recursively; claims, failures, checkpoints, demo caches and
    ``superseded/`` folders, the records of a method's earlier defaults kept for its history, are skipped)."""
    records = []
    for folder in folders:
        for path in sorted(Path(folder).rglob("*.json")):
            if {"claims", "failures", "partial", "demos", "superseded"} & set(path.relative_to(folder).parts[:-1]):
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


def _domains(tasks: set[str]) -> dict[str, list[str]]:
    """The paper's domains in its column order, then any other task under "Other"."""
    known = {domain: [t for t in domain_tasks if t in tasks] for domain, domain_tasks in DOMAINS.items()}
    other = sorted(tasks - set(TABLE_TASKS))
    return {domain: ts for domain, ts in {**known, "Other": other}.items() if ts}


def _mean_std(scores: Sequence[float]) -> str:
    """A table cell: mean ± std over seeds (number of seeds), or a dash without runs."""
    return f"{np.mean(scores):.2f} ± {np.std(scores):.2f} ({len(scores)})" if len(scores) else "–"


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
                cells.append(_mean_std(scores))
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
            cells.append(_mean_std(scores))
        lines.append(f"| {n_demos} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ comparisons on shared runs
# Table I's IQM columns aggregate each method over its own runs, so while the shards are incomplete two methods
# may be aggregated over different tasks and seeds. The parts below compare methods only on the (task, seed)
# cells they all have. Those cells need not form a runs x tasks rectangle (a task may have more shared seeds than
# another), which rliable's matrix-based bootstrap cannot take, so the stratified bootstrap is done here directly
# (Table I's intervals use it too): in each replication every task's runs are resampled with replacement within
# that task, as rliable does.

#: records[algo][task][seed], as :func:`select` returns them
Selection = dict[str, dict[str, dict[int, dict[str, Any]]]]
#: a (task, seed) pair: one run of a method
RunCell = tuple[str, int]
#: point estimate, 2.5% and 97.5% bootstrap percentiles
Interval = tuple[float, float, float]
#: seed of every bootstrap, so that the report is the same each time it is made from the same files
BOOTSTRAP_SEED = 0
#: the seeds by whose runs :func:`compared_methods` chooses the methods an aggregate compares: Table I's first three
COMPARED_SEEDS = frozenset({0, 1, 2})
#: thresholds of the performance profiles
TAUS = np.linspace(0.0, 1.0, 101)


def run_cells(by_task: dict[str, dict[int, dict[str, Any]]], tasks: Iterable[str]) -> set[RunCell]:
    """The (task, seed) cells of ``tasks`` on which a method has a run."""
    return {(task, seed) for task in tasks for seed in by_task.get(task, {})}


def compared_methods(data: Selection, tasks: Sequence[str]) -> list[str]:
    """The methods with the most runs on ``tasks`` at :data:`COMPARED_SEEDS`, in the report's order.

    A method whose shard is still running (one task done, or one seed) is left out rather than compared on the few
    cells it has, which would narrow every other method's aggregate to those cells; seeds beyond Table I's first
    three do not count, so that a method with shard (d)'s seeds does not push out those without them yet."""
    counts = {a: sum(seed in COMPARED_SEEDS for _, seed in run_cells(data[a], tasks)) for a in data}
    most = max(counts.values(), default=0)
    return _order(a for a, count in counts.items() if most and count == most)


def shared_cells(data: Selection, algos: Sequence[str], tasks: Sequence[str]) -> set[RunCell]:
    """The cells of ``tasks`` on which every one of ``algos`` has a run."""
    if not algos:
        return set()
    return set.intersection(*(run_cells(data[a], tasks) for a in algos))


def _task_order(tasks: Iterable[str]) -> list[str]:
    rank = {task: i for i, task in enumerate(TABLE_TASKS)}
    return sorted(set(tasks), key=lambda t: (rank.get(t, len(rank)), t))


def _span(tasks: Sequence[str]) -> str:
    """Tasks in table order, a run of three or more neighbours of Table I written as ``First…Last``."""
    ordered, names = _task_order(tasks), TABLE_TASKS + sorted(set(tasks) - set(TABLE_TASKS))
    runs: list[list[str]] = []
    for task in ordered:
        if runs and names.index(task) == names.index(runs[-1][-1]) + 1:
            runs[-1].append(task)
        else:
            runs.append([task])
    parts = [
        f"{SHORT.get(run[0], run[0])}…{SHORT.get(run[-1], run[-1])}"
        if len(run) >= 3
        else ", ".join(SHORT.get(t, t) for t in run)
        for run in runs
    ]
    return ", ".join(parts)


def _seeds_text(seeds: Iterable[int]) -> str:
    """``seed 0``, ``seeds 0–2``, ``seeds 0, 2, 3–4``."""
    ordered = sorted(set(seeds))
    runs: list[list[int]] = []
    for seed in ordered:
        if runs and seed == runs[-1][-1] + 1:
            runs[-1].append(seed)
        else:
            runs.append([seed])
    text = ", ".join(f"{r[0]}–{r[-1]}" if len(r) >= 3 else ", ".join(map(str, r)) for r in runs)
    return f"seed{'s' if len(ordered) > 1 else ''} {text}"


def describe_cells(cells: Iterable[RunCell]) -> str:
    """The cells as tasks and seeds, e.g. ``NeedleReach…BiPegTransfer, seeds 0–2; ECMReach, seed 0``."""
    seeds_of: dict[str, set[int]] = defaultdict(set)
    for task, seed in cells:
        seeds_of[task].add(seed)
    if not seeds_of:
        return "none"
    groups: dict[tuple[int, ...], list[str]] = {}
    for task in _task_order(seeds_of):
        groups.setdefault(tuple(sorted(seeds_of[task])), []).append(task)
    return "; ".join(f"{_span(tasks)}, {_seeds_text(seeds)}" for seeds, tasks in groups.items())


def score_groups(
    by_task: dict[str, dict[int, dict[str, Any]]], cells: Iterable[RunCell], step: int | None = None
) -> list[np.ndarray]:
    """One array per task (table order) of a method's scores on ``cells``: final scores, or those at ``step``."""
    seeds_of: dict[str, list[int]] = defaultdict(list)
    for task, seed in cells:
        seeds_of[task].append(seed)
    groups = []
    for task in _task_order(seeds_of):
        runs = [by_task[task][seed] for seed in sorted(seeds_of[task])]
        groups.append(np.array([r["score"] if step is None else _curve(r)[step] for r in runs], dtype=float))
    return groups


def _curve(record: dict[str, Any]) -> dict[int, float]:
    return {int(step): float(score) for step, score in record["curve"]}


def stratified_resamples(groups: Sequence[np.ndarray], reps: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``(reps, runs)`` resamples of each task's runs, drawn with replacement within the task."""
    return [group[rng.integers(0, len(group), size=(reps, len(group)))] for group in groups]


def _interval(point: float, replicates: np.ndarray) -> Interval:
    low, high = np.percentile(replicates, [2.5, 97.5])
    return float(point), float(low), float(high)


def iqm(scores: np.ndarray) -> np.ndarray:
    """Interquartile mean along the last axis (rliable's ``aggregate_iqm``: the mean of the middle 50%).

    The kept values are summed in sorted order, so that the same scores in any order give the same last bit (a
    mean of exactly 0.925 must not print as 0.92 for one order of the runs and 0.93 for another)."""
    ordered = np.sort(scores, axis=-1)
    cut = ordered.shape[-1] // 4
    return ordered[..., cut : ordered.shape[-1] - cut].mean(axis=-1)


def bootstrap_iqm(groups: Sequence[np.ndarray], reps: int, seed: int = BOOTSTRAP_SEED) -> Interval:
    """IQM over all runs x tasks of ``groups`` and its 95% stratified-bootstrap CI."""
    pooled = np.concatenate(stratified_resamples(groups, reps, np.random.default_rng(seed)), axis=1)
    return _interval(float(iqm(np.concatenate(groups))), iqm(pooled))


def iqm_with_ci(matrices: dict[str, np.ndarray], reps: int = 20_000) -> dict[str, Interval]:
    """IQM and its 95% stratified-bootstrap confidence interval per algorithm, from ``(runs, tasks)`` matrices.

    Each method is bootstrapped with a generator seeded with :data:`BOOTSTRAP_SEED`, so the same scores give the
    same interval every time (rliable 1.2 on arch 7 draws its resamples unseeded, whatever ``random_state`` it is
    given)."""
    return {algo: bootstrap_iqm(list(matrix.T), reps) for algo, matrix in matrices.items()}


def probability_of_improvement(
    x: Sequence[np.ndarray], y: Sequence[np.ndarray], reps: int, seed: int = BOOTSTRAP_SEED
) -> Interval:
    """P(X > Y) with its 95% CI: per task, the probability that a run of X scores above a run of Y (a tie counts
    half; the Mann-Whitney U statistic over all pairs), averaged over tasks, as rliable's
    ``metrics.probability_of_improvement``; the runs of X and of Y are resampled independently within each task."""
    rng = np.random.default_rng(seed)
    point, replicates = [], np.zeros(reps)
    for x_task, y_task in zip(x, y, strict=True):
        wins = (x_task[:, None] > y_task[None, :]) + 0.5 * (x_task[:, None] == y_task[None, :])
        point.append(wins.mean())
        ix = rng.integers(0, len(x_task), size=(reps, len(x_task)))
        iy = rng.integers(0, len(y_task), size=(reps, len(y_task)))
        replicates += wins[ix[:, :, None], iy[:, None, :]].mean(axis=(1, 2))
    return _interval(float(np.mean(point)), replicates / len(x))


def performance_profile(
    groups: Sequence[np.ndarray], reps: int, taus: np.ndarray = TAUS, seed: int = BOOTSTRAP_SEED
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fraction of runs x tasks with a score above each τ, with pointwise 95% stratified-bootstrap CIs."""
    scores = np.concatenate(groups)
    pooled = np.concatenate(stratified_resamples(groups, reps, np.random.default_rng(seed)), axis=1)
    profile = np.array([np.mean(scores > tau) for tau in taus])
    replicates = np.stack([(pooled > tau).mean(axis=1) for tau in taus], axis=1)
    low, high = np.percentile(replicates, [2.5, 97.5], axis=0)
    return profile, low, high


def _aggregate_tasks(data: Selection) -> dict[str, list[str]]:
    """Table I's aggregates: each domain's tasks, and all tasks as "Overall" when there is more than one domain."""
    domains = _domains({t for a in data for t in data[a]})
    if len(domains) > 1:
        domains["Overall"] = [t for tasks in domains.values() for t in tasks]
    return domains


def shared_aggregates(data: Selection, reps: int) -> dict[str, Any]:
    """Per aggregate: the methods compared (see :func:`compared_methods`), the cells they all share, and each
    method's IQM with its CI over exactly those cells."""
    out: dict[str, Any] = {}
    for name, tasks in _aggregate_tasks(data).items():
        algos = compared_methods(data, tasks)
        cells = shared_cells(data, algos, tasks)
        iqms = {a: bootstrap_iqm(score_groups(data[a], cells), reps) for a in algos} if cells else {}
        out[name] = {"methods": algos, "cells": _cell_list(cells), "iqm": iqms}
    return out


def _cell_list(cells: Iterable[RunCell]) -> list[list[Any]]:
    rank = {task: i for i, task in enumerate(_task_order(task for task, _ in cells))}
    return [[task, seed] for task, seed in sorted(cells, key=lambda c: (rank[c[0]], c[1]))]


def improvement(data: Selection, reps: int, reference: str = "dex") -> dict[str, dict[str, Any]]:
    """P(reference > X) for every other method X, per aggregate, over the cells the two share."""
    out: dict[str, dict[str, Any]] = {}
    if reference not in data:
        return out
    for other in _order(a for a in data if a != reference):
        out[other] = {}
        for name, tasks in _aggregate_tasks(data).items():
            cells = shared_cells(data, [reference, other], tasks)
            x, y = score_groups(data[reference], cells), score_groups(data[other], cells)
            value = probability_of_improvement(x, y, reps) if cells else None
            out[other][name] = {"cells": _cell_list(cells), "probability": value}
    return out


def profiles(data: Selection, shared: dict[str, Any], reps: int) -> dict[str, dict[str, Any]]:
    """Performance profile of each compared method over each aggregate's shared cells."""
    out: dict[str, dict[str, Any]] = {}
    for name, aggregate in shared.items():
        cells = [tuple(c) for c in aggregate["cells"]]
        if not cells:
            continue
        out[name] = {}
        for algo in aggregate["methods"]:
            profile, low, high = performance_profile(score_groups(data[algo], cells), reps)
            out[name][algo] = {"profile": profile.tolist(), "low": low.tolist(), "high": high.tolist()}
    return out


def _evaluated_once(by_task: dict[str, dict[int, dict[str, Any]]]) -> bool:
    return all(len(r["curve"]) <= 1 for runs in by_task.values() for r in runs.values())


def evaluated_cells(by_task: dict[str, dict[int, dict[str, Any]]], tasks: Iterable[str], step: int) -> set[RunCell]:
    """The cells of ``tasks`` whose run of a method has an evaluation at ``step``."""
    return {(task, seed) for task in tasks for seed, record in by_task.get(task, {}).items() if step in _curve(record)}


def efficiency(data: Selection, reps: int) -> dict[str, dict[str, Any]]:
    """IQM over runs x tasks at each evaluation step, per aggregate and method, over the cells every compared
    method has evaluated at that step. Methods evaluated once (imitation methods without training) have no curve
    and are left out, so that they do not narrow the other methods' cells at the one step they have."""
    out: dict[str, dict[str, Any]] = {}
    for name, tasks in _aggregate_tasks(data).items():
        algos = [a for a in compared_methods(data, tasks) if not _evaluated_once(data[a])]
        points: dict[int, list[list[Any]]] = {}
        curves: dict[str, list[list[float]]] = {a: [] for a in algos}
        steps = sorted({s for a in algos for t in tasks for r in data[a].get(t, {}).values() for s in _curve(r)})
        for step in steps:
            cells = set.intersection(*(evaluated_cells(data[a], tasks, step) for a in algos))
            if not cells:
                continue
            points[step] = _cell_list(cells)
            for algo in algos:
                curves[algo].append([step, *bootstrap_iqm(score_groups(data[algo], cells, step), reps)])
        if points:
            out[name] = {"methods": algos, "cells": {str(s): c for s, c in points.items()}, "iqm": curves}
    return out


def _interval_text(value: Sequence[float] | None) -> str:
    return f"**{value[0]:.2f}** [{value[1]:.2f}, {value[2]:.2f}]" if value else "–"


def _where(cells: Sequence[Sequence[Any]], none: str) -> str:
    """Cells as tasks and seeds with their count, e.g. ``NeedleRegrasp, seeds 0–2 (3 cells)``; ``none`` if empty."""
    if not cells:
        return none
    return f"{describe_cells((task, seed) for task, seed in cells)} ({len(cells)} cell{'s' if len(cells) > 1 else ''})"


def shared_table(shared: dict[str, Any]) -> str:
    """Markdown: per aggregate, the shared cells, the methods compared there, and their IQMs over those cells."""
    algos = _order({a for aggregate in shared.values() for a in aggregate["methods"]})
    lines = [
        "| Aggregate | Shared cells | Methods | " + " | ".join(NAMES.get(a, a) for a in algos) + " |",
        "|---" * (len(algos) + 3) + "|",
    ]
    for name, aggregate in shared.items():
        where = _where(aggregate["cells"], "none shared by all")
        methods = ", ".join(NAMES.get(a, a) for a in aggregate["methods"])
        values = [_interval_text(aggregate["iqm"].get(a)) for a in algos]
        lines.append(f"| {name} | {where} | {methods} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def apart_from(shared: dict[str, Any], reference: str = "dex") -> dict[str, dict[str, list[str]]]:
    """Per aggregate of :func:`shared_aggregates` that compares ``reference``: the methods whose 95% interval lies
    wholly below or wholly above the reference's (intervals that touch overlap), in the report's order."""
    out: dict[str, dict[str, list[str]]] = {}
    for name, aggregate in shared.items():
        iqms = aggregate["iqm"]
        if reference not in iqms:
            continue
        _, low, high = iqms[reference]
        others = [a for a in aggregate["methods"] if a != reference]
        out[name] = {
            "below": [a for a in others if iqms[a][2] < low],
            "above": [a for a in others if iqms[a][1] > high],
        }
    return out


def apart_text(apart: dict[str, dict[str, list[str]]], reference: str = "dex") -> str:
    """A list with one line per aggregate naming the methods whose intervals are apart from the reference's."""
    if not apart:
        return ""
    lines = [f"Methods whose 95% interval is apart from {NAMES.get(reference, reference)}'s (the two do not overlap):", ""]
    for name, sides in apart.items():
        named = [f"{side} {', '.join(NAMES.get(a, a) for a in methods)}" for side, methods in sides.items() if methods]
        lines.append(f"- {name}: {'; '.join(named) if named else 'none'}")
    return "\n".join(lines)


def improvement_table(comparisons: dict[str, dict[str, Any]], reference: str = "dex") -> str:
    """Markdown: P(reference > X) per method and aggregate, with the cells it is computed over."""
    ref = NAMES.get(reference, reference)
    lines = [f"| Comparison | Aggregate | P({ref} > X) [95% CI] | Cells |", "|---|---|---|---|"]
    for other, by_aggregate in comparisons.items():
        for name, entry in by_aggregate.items():
            where = _where(entry["cells"], "none shared")
            comparison = f"{ref} vs {NAMES.get(other, other)}"
            lines.append(f"| {comparison} | {name} | {_interval_text(entry['probability'])} | {where} |")
    return "\n".join(lines)


def _steps_text(step: int) -> str:
    return f"{step // 1000}k" if step % 1000 == 0 else str(step)


def _efficiency_lines(curves: dict[str, dict[str, Any]], data: Selection) -> list[str]:
    """Which methods and cells each panel of the sample-efficiency plot is over (steps with the same cells together)."""
    lines = []
    for name, entry in curves.items():
        by_text: dict[str, list[int]] = {}
        for step, cells in entry["cells"].items():
            by_text.setdefault(f"{describe_cells(tuple(c) for c in cells)} ({len(cells)} cells)", []).append(int(step))
        if len(by_text) == 1:
            where = f"{next(iter(by_text))} at every step"
        else:
            where = "; ".join(f"at {', '.join(map(_steps_text, steps))}: {text}" for text, steps in by_text.items())
        methods = ", ".join(NAMES.get(a, a) for a in entry["methods"])
        lines.append(f"- {name} ({methods}): {where}.")
    once = [NAMES.get(a, a) for a in _order(data) if _evaluated_once(data[a])]
    if once:
        lines.append(f"- Not shown: {', '.join(once)} (evaluated once, without a learning curve).")
    return lines


# ---------------------------------------------------------------------------------------------- Fig. 4 sweeps
#: the DEX settings the paper sweeps in Fig. 4 (the ``alpha`` and ``k`` presets of :data:`cells.SWEEPS`)
SWEPT = {"alpha": "α (guidance weight)", "k": "k (neighbours)"}
SYMBOLS = {"alpha": "α", "k": "k"}


def _is_sweep(record: dict[str, Any]) -> bool:
    """Whether ``record`` is a DEX run that overrides only one of the Fig. 4 parameters."""
    cell = record["cell"]
    return cell["algo"] == "dex" and len(cell["overrides"]) == 1 and next(iter(cell["overrides"])) in SWEPT


def table_one_value(parameter: str) -> float:
    """The value of a Fig. 4 parameter in DEX's Table I runs (its preset's, else the class default: α = 5, k = 5)."""
    cls, kwargs = preset("dex")
    return float(kwargs.get(parameter, inspect.signature(cls.__init__).parameters[parameter].default))


def sweep_scores(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[float, list[float]]]]:
    """scores[parameter][task][value]: DEX's final scores of the runs that override only that parameter, at Table
    I's steps and demonstrations (over seeds, in seed order). A task's point at Table I's value of the parameter
    also holds DEX's Table I runs of the seeds that no run of the sweep sets to that value explicitly: they are the
    same setting, so a partial sweep is read against them."""
    steps, n_demos, overrides = main_setting(records)
    found: dict[str, dict[str, dict[float, list[tuple[int, float]]]]] = defaultdict(lambda: defaultdict(dict))
    for record in records:
        cell = record["cell"]
        if not _is_sweep(record) or cell["steps"] != steps or cell["n_demos"] != n_demos:
            continue
        ((parameter, value),) = cell["overrides"].items()
        found[parameter][cell["task"]].setdefault(float(value), []).append((int(cell["seed"]), record["score"]))
    table_one = select(records).get("dex", {}) if not overrides else {}
    for parameter, by_task in found.items():
        default = table_one_value(parameter)
        for task, by_value in by_task.items():
            swept = {seed for seed, _ in by_value.get(default, [])}
            runs = [(seed, run["score"]) for seed, run in table_one.get(task, {}).items() if seed not in swept]
            if runs:
                by_value.setdefault(default, []).extend(runs)
    return {
        parameter: {
            task: {value: [s for _, s in sorted(runs)] for value, runs in sorted(by_task[task].items())}
            for task in _task_order(by_task)
        }
        for parameter, by_task in sorted(found.items())
    }


def sweep_tables(sweeps: dict[str, dict[str, dict[float, list[float]]]]) -> str:
    """Markdown: per swept parameter, mean ± std (seeds) of each task at each value."""
    parts = []
    for parameter, by_task in sweeps.items():
        values = sorted({v for runs in by_task.values() for v in runs})
        lines = [
            "| Task | " + " | ".join(f"{SYMBOLS[parameter]} = {v:g}" for v in values) + " |",
            "|---" * (len(values) + 1) + "|",
        ]
        for task, runs in by_task.items():
            cells = [_mean_std(runs.get(v, [])) for v in values]
            lines.append(f"| {SHORT.get(task, task)} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


# ------------------------------------------------------------------------------------------- other settings
def against_reference(
    by_task: dict[str, dict[int, dict[str, Any]]], reference: dict[str, dict[int, dict[str, Any]]], reps: int
) -> dict[str, dict[str, Any]]:
    """Per aggregate of ``by_task``'s tasks (its domains, and Overall over more than one): the cells it shares with
    the ``reference`` runs, the IQMs of both over them with 95% CIs, and P(these runs > the reference's)."""
    out: dict[str, dict[str, Any]] = {}
    data = {"runs": by_task, "reference": reference}
    for name, tasks in _aggregate_tasks({"runs": by_task}).items():
        cells = shared_cells(data, ["runs", "reference"], tasks)
        x, y = score_groups(by_task, cells), score_groups(reference, cells)
        out[name] = {
            "cells": _cell_list(cells),
            "iqm": bootstrap_iqm(x, reps) if cells else None,
            "reference_iqm": bootstrap_iqm(y, reps) if cells else None,
            "probability": probability_of_improvement(x, y, reps) if cells else None,
        }
    return out


def other_settings(records: Sequence[dict[str, Any]], reps: int = 20_000, reference: str = "dex") -> list[dict[str, Any]]:
    """The runs at Table I's env steps and demonstrations whose method settings differ from Table I's and are not
    a Fig. 4 sweep: per method and settings, the runs per task, the IQM over them with its 95% stratified-bootstrap
    CI, the method's Table I runs on the same (task, seed) cells, and per domain the ``reference`` method's Table I
    runs on the same cells (:func:`against_reference`)."""
    steps, n_demos, overrides = main_setting(records)
    found: dict[tuple[str, str], dict[str, dict[int, dict[str, Any]]]] = {}
    for record in records:
        cell = record["cell"]
        if cell["steps"] != steps or cell["overrides"] == overrides or _is_sweep(record):
            continue
        if cell["n_demos"] != n_demos and _uses_demos(record):
            continue
        algo, task, seed = _key(record)
        key = (algo, json.dumps(cell["overrides"], sort_keys=True))
        found.setdefault(key, defaultdict(dict))[task][seed] = record
    table = select(records)
    settings = []
    rank = {algo: i for i, algo in enumerate(_order({algo for algo, _ in found}))}
    for (algo, text), by_task in sorted(found.items(), key=lambda item: (rank[item[0][0]], item[0][1])):
        cells = run_cells(by_task, by_task)
        shared = cells & run_cells(table.get(algo, {}), table.get(algo, {}))
        settings.append(
            {
                "algo": algo,
                "overrides": json.loads(text),
                "runs": {task: [runs[s]["score"] for s in sorted(runs)] for task, runs in by_task.items()},
                "iqm": bootstrap_iqm(score_groups(by_task, cells), reps),
                "cells": _cell_list(cells),
                "same_cells": {
                    "cells": _cell_list(shared),
                    "iqm": bootstrap_iqm(score_groups(by_task, shared), reps) if shared else None,
                    "table_iqm": bootstrap_iqm(score_groups(table[algo], shared), reps) if shared else None,
                },
                "reference": reference,
                "against_reference": against_reference(by_task, table.get(reference, {}), reps),
            }
        )
    return settings


def other_settings_table(settings: Sequence[dict[str, Any]]) -> str:
    """Markdown of :func:`other_settings`: a row per method and settings."""
    tasks = _task_order(t for entry in settings for t in entry["runs"])
    lines = [
        "| Method | Settings | " + " | ".join(SHORT.get(t, t) for t in tasks) + " | IQM | Same runs: these settings "
        "/ Table I's |",
        "|---" * (len(tasks) + 4) + "|",
    ]
    for entry in settings:
        runs = entry["runs"]
        cells = [_mean_std(runs.get(t, [])) for t in tasks]
        same = entry["same_cells"]
        versus = (
            f"{_interval_text(same['iqm'])} / {_interval_text(same['table_iqm'])} "
            f"({describe_cells(map(tuple, same['cells']))})"
            if same["cells"]
            else "no shared runs"
        )
        lines.append(
            f"| {NAMES.get(entry['algo'], entry['algo'])} | {_settings_text(entry)} | "
            + " | ".join(cells)
            + f" | {_interval_text(entry['iqm'])} | {versus} |"
        )
    return "\n".join(lines)


def _settings_text(entry: dict[str, Any], short: bool = False) -> str:
    """The constructor arguments of a setting, led by the name of the preset that runs them (only that name when
    ``short``)."""
    preset = preset_of(entry["algo"], entry["overrides"])
    text = ", ".join(f"`{name}={json.dumps(value)}`" for name, value in entry["overrides"].items())
    if preset is None:
        return text
    return f"preset `{preset}`" if short else f"preset `{preset}`: {text}"


def against_reference_table(settings: Sequence[dict[str, Any]]) -> str:
    """Markdown of :func:`other_settings`' comparisons with the reference method: a row per setting and aggregate."""
    ref = NAMES.get(settings[0]["reference"], settings[0]["reference"]) if settings else ""
    lines = [
        f"| Method | Settings | Aggregate | Cells | these settings | {ref} | P(these settings > {ref}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for entry in settings:
        for name, value in entry["against_reference"].items():
            where = _where(value["cells"], "none shared")
            lines.append(
                f"| {NAMES.get(entry['algo'], entry['algo'])} | {_settings_text(entry, short=True)} | {name} | {where} | "
                f"{_interval_text(value['iqm'])} | {_interval_text(value['reference_iqm'])} | "
                f"{_interval_text(value['probability'])} |"
            )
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
            line = _band(
                ax, steps, mean, mean - std, mean + std, NAMES.get(algo, algo), _style(index), 0.2, marker="o", markersize=3
            )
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


# ------------------------------------------------------------------------------------------ plots of the above
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _style(index: int) -> dict[str, Any]:
    """A method's colour and dash: those of its learning curves (its place among Table I's methods)."""
    return {"color": f"C{index % 10}", "linestyle": CURVE_DASHES[index % len(CURVE_DASHES)]}


def _panels(plt: Any, count: int, width: float = 4.0, height: float = 3.2) -> tuple[Any, list[Any]]:
    fig, axes = plt.subplots(1, count, figsize=(width * count, height), squeeze=False)
    return fig, list(axes.flat)


def _band(
    ax: Any, x: Any, y: Any, low: Any, high: Any, label: str, style: dict[str, Any], alpha: float = 0.15, **line: Any
) -> Any:
    """A method's line with its shaded band (a CI or ± std) in its own style; returns the line for the legend."""
    (handle,) = ax.plot(x, y, label=label, linewidth=1.6, **style, **line)
    ax.fill_between(x, low, high, alpha=alpha, color=style["color"])
    return handle


def _save(plt: Any, fig: Any, path: Path, handles: Sequence[Any]) -> None:
    """A legend under the panels, then the PNG."""
    if handles:
        fig.legend(handles, [h.get_label() for h in handles], loc="lower center", ncol=min(6, len(handles)))
        fig.tight_layout(rect=(0, 0.1, 1, 1))
    else:
        fig.tight_layout()
    atomic_save(path, lambda handle: fig.savefig(handle, format="png", dpi=90, bbox_inches="tight"))
    plt.close(fig)


def plot_profiles(profile_data: dict[str, dict[str, Any]], rank: dict[str, int], path: Path) -> None:
    """Performance profiles (fraction of runs with score > τ, 95% CI band), one panel per aggregate."""
    if not profile_data:
        return
    plt = _pyplot()
    fig, axes = _panels(plt, len(profile_data))
    legend: dict[str, Any] = {}
    for ax, (name, by_algo) in zip(axes, profile_data.items(), strict=True):
        for algo, entry in by_algo.items():
            line = _band(ax, TAUS, entry["profile"], entry["low"], entry["high"], NAMES.get(algo, algo), _style(rank[algo]))
            legend.setdefault(algo, line)
        ax.set_title(f"{name} (shared runs)")
        ax.set_xlabel("score threshold τ")
        ax.set_ylabel("fraction of runs with score > τ")
        ax.set_xlim(0, 1)
        ax.set_ylim(-0.02, 1.02)
    _save(plt, fig, path, [legend[a] for a in _order(legend)])


def plot_efficiency(curves: dict[str, dict[str, Any]], rank: dict[str, int], path: Path) -> None:
    """IQM against env steps with its 95% CI band, one panel per aggregate."""
    if not curves:
        return
    plt = _pyplot()
    fig, axes = _panels(plt, len(curves))
    legend: dict[str, Any] = {}
    for ax, (name, entry) in zip(axes, curves.items(), strict=True):
        for algo, points in entry["iqm"].items():
            steps, point, low, high = np.array(points, dtype=float).T
            line = _band(ax, steps, point, low, high, NAMES.get(algo, algo), _style(rank[algo]), marker="o", markersize=3)
            legend.setdefault(algo, line)
        ax.set_title(f"{name} (IQM, 95% CI)")
        ax.set_xlabel("env steps")
        ax.set_ylabel("IQM of the score")
        ax.set_ylim(-0.02, 1.02)
    _save(plt, fig, path, [legend[a] for a in _order(legend)])


def plot_sweeps(sweeps: dict[str, dict[str, dict[float, list[float]]]], path: Path) -> None:
    """DEX's success against each swept parameter, one line per task (mean ± std over seeds)."""
    if not sweeps:
        return
    plt = _pyplot()
    fig, axes = _panels(plt, len(sweeps), width=4.5)
    tasks = _task_order(t for by_task in sweeps.values() for t in by_task)
    legend: dict[str, Any] = {}
    for ax, (parameter, by_task) in zip(axes, sweeps.items(), strict=True):
        for task, runs in by_task.items():
            values = sorted(runs)
            index = tasks.index(task)
            container = ax.errorbar(
                values,
                [np.mean(runs[v]) for v in values],
                yerr=[np.std(runs[v]) for v in values],
                label=SHORT.get(task, task),
                capsize=3,
                marker="o",
                markersize=3,
                **_style(index),
            )
            legend.setdefault(task, container)
        ax.set_title(f"DEX: {SWEPT[parameter]}")
        ax.set_xlabel(SYMBOLS[parameter])
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.02, 1.02)
    _save(plt, fig, path, [legend[t] for t in tasks if t in legend])


def comparisons(records: Sequence[dict[str, Any]], reps: int = 20_000) -> dict[str, Any]:
    """The numbers beside Table I: aggregates over shared runs, probabilities of improvement of DEX, performance
    profiles, sample-efficiency curves (all on Table I's setting) and the Fig. 4 sweeps."""
    data = select(records)
    shared = shared_aggregates(data, reps)
    return {
        "shared": shared,
        "improvement": improvement(data, reps),
        "improvement_prodex": improvement(data, reps, reference="prodex"),
        "profiles": profiles(data, shared, reps),
        "efficiency": efficiency(data, reps),
        "sweeps": sweep_scores(records),
        "other_settings": other_settings(records, reps),
    }


def comparison_sections(
    records: Sequence[dict[str, Any]], results: dict[str, Any], images: dict[str, str], reps: int
) -> list[str]:
    """Markdown of :func:`comparisons`' numbers; ``images`` names the plots (profiles, efficiency, sweeps)."""
    data = select(records)
    lines = [
        "",
        "## Aggregates over shared runs",
        "",
        "The IQM columns of Table I aggregate each method over its own runs. Here every aggregate is over exactly the "
        "(task, seed) cells on which all the methods compared there have a run, so the methods are compared on the "
        "same runs: IQM over those runs × tasks with its 95% stratified-bootstrap confidence interval (runs resampled "
        f"within each task, {reps} replications). An aggregate compares the methods of Table I with the most runs on "
        f"its tasks at {_seeds_text(COMPARED_SEEDS)}; a method with fewer (its shard still running) is left out of the "
        "row rather than narrowing it to the few cells it has, and is compared with DEX in the next section over the "
        "cells the two share.",
        "",
        shared_table(results["shared"]),
    ]
    apart = apart_text(apart_from(results["shared"]))
    if apart:
        lines += ["", apart]
    if results["profiles"]:
        lines += [
            "",
            "Performance profiles over the same cells: the fraction of runs × tasks whose final score is above τ, "
            "with pointwise 95% stratified-bootstrap confidence bands.",
            "",
            f"![performance profiles]({images['profiles']})",
        ]
    lines += ["", "## Probability of improvement", ""]
    if results["improvement"]:
        lines += [
            "P(DEX > X): the probability that a run of DEX scores higher than a run of X on the same task (a tie counts "
            "half), averaged over the tasks (rliable's probability of improvement), over the cells on which both have "
            "a run; 95% stratified-bootstrap confidence interval (the runs of each method resampled within each task).",
            "",
            improvement_table(results["improvement"]),
        ]
    else:
        lines.append("No DEX runs in Table I's setting yet.")
    if results.get("improvement_prodex"):
        lines += [
            "",
            "P(ProDEX > X), the same for [ProDEX](prodex.md), sb3-dex's own method, against each other method:",
            "",
            improvement_table(results["improvement_prodex"], reference="prodex"),
        ]
    if results["efficiency"]:
        lines += [
            "",
            "## Sample efficiency",
            "",
            "IQM over runs × tasks of the evaluation score at each evaluation step, with its 95% stratified-bootstrap "
            "confidence band, over the cells on which every method of the panel has an evaluation at that step:",
            "",
            *_efficiency_lines(results["efficiency"], data),
            "",
            f"![sample efficiency]({images['efficiency']})",
        ]
    lines += ["", "## Fig. 4: DEX's guidance weight α and number of neighbours k", ""]
    if results["sweeps"]:
        lines += [
            "DEX's success per task when one setting is changed (presets `alpha` and `k`), mean ± std over seeds "
            "(number of seeds), at Table I's env steps and demonstrations. Table I's own value "
            f"(α = {table_one_value('alpha'):g}, k = {table_one_value('k'):g}) includes DEX's Table I runs of the task.",
            "",
            sweep_tables(results["sweeps"]),
            "",
            f"![alpha and k sweeps]({images['sweeps']})",
        ]
    else:
        lines.append("No result files of the α or k sweeps (presets `alpha`, `k`) yet.")
    if results["other_settings"]:
        lines += [
            "",
            "## Other settings",
            "",
            "Runs at Table I's env steps and demonstrations with method settings other than Table I's (`--set` values; "
            "the Fig. 4 sweeps are above): mean ± std over seeds (number of seeds) per task, the IQM over all of a "
            "row's runs × tasks with its 95% stratified-bootstrap confidence interval, and the IQMs of these settings "
            "and of the method's Table I runs over the (task, seed) cells both have.",
            "",
            other_settings_table(results["other_settings"]),
            "",
            "Each setting against DEX's Table I runs, per domain of its tasks and overall, over the (task, seed) cells "
            "both have: the IQMs with their 95% stratified-bootstrap confidence intervals, and the probability that a "
            "run of the setting scores higher than one of DEX on the same task (a tie counts half).",
            "",
            against_reference_table(results["other_settings"]),
        ]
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
    results = comparisons(records, reps)
    images = {name: f"{out.name}_{name}.png" for name in ("profiles", "efficiency", "sweeps")}
    # the same colour and dash per method as in the learning curves
    rank = {algo: i for i, algo in enumerate(_order(select(records)))}
    plot_profiles(results["profiles"], rank, out.parent / images["profiles"])
    plot_efficiency(results["efficiency"], rank, out.parent / images["efficiency"])
    plot_sweeps(results["sweeps"], out.parent / images["sweeps"])
    hosts = sorted(
        {f"{r['host']['platform']} ({r['host']['cpus']} CPUs, {r['host']['torch_threads']} torch thread)" for r in records}
    )
    dates = sorted(r["finished"][:10] for r in records)
    period = f"on {dates[0]}" if dates[0] == dates[-1] else f"between {dates[0]} and {dates[-1]}"
    revisions = sorted({str(rev) for r in records for rev in (*r.get("earlier_revisions", ()), r.get("git_revision"))})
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
        f"domain has) with its 95% stratified-bootstrap confidence interval ({reps} replications, each resampling the "
        "runs within every task, as rliable does).",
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
        *comparison_sections(records, results, images, reps),
    ]
    if table2:
        lines += [
            "",
            "## Table II: DEX with fewer demonstrations",
            "",
            "DEX's success per task with each number of demonstrations (preset `table2`), mean ± std over seeds "
            "(number of seeds), at Table I's env steps. The 100-demo row is DEX's Table I runs.",
            "",
            table2,
        ]
    if notes:
        lines += ["", "## Notes", "", notes.strip()]
    with atomic_write(out.with_suffix(".md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    atomic_write_json(out.parent / f"{out.name}_aggregates.json", {"table1": aggregates, **results})
    return out.with_suffix(".md")


__all__ = [
    "DOMAIN_OF",
    "PAPER_DEX",
    "apart_from",
    "apart_text",
    "compared_methods",
    "comparisons",
    "describe_cells",
    "load_records",
    "other_settings",
    "performance_profile",
    "plot_curves",
    "plot_efficiency",
    "plot_intervals",
    "plot_profiles",
    "plot_sweeps",
    "probability_of_improvement",
    "shared_cells",
    "table_one",
    "table_two",
    "write_report",
]
