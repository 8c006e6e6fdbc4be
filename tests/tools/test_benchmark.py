"""The benchmark: a tiny sweep runs, survives being killed, resumes without redoing work, shares work between
runners through claims, and the report aggregates exactly the numbers in the result files."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from small_models import TINY

from sb3_dex.benchmark import Cell, make_cells, parse_seeds, parse_tasks, preset_cells
from sb3_dex.benchmark import train as train_module
from sb3_dex.benchmark.__main__ import _parse_setting
from sb3_dex.benchmark.cells import PRODEX_AWR, Claim, preset_of, result_path
from sb3_dex.benchmark.report import (
    against_reference_table,
    apart_from,
    apart_text,
    compared_methods,
    comparisons,
    describe_cells,
    improvement_table,
    iqm,
    iqm_with_ci,
    load_records,
    other_settings,
    other_settings_table,
    performance_profile,
    plot_curves,
    probability_of_improvement,
    select,
    shared_table,
    sweep_tables,
    table_one,
    table_one_value,
    table_two,
    write_report,
)
from sb3_dex.benchmark.runner import Progress, lockstep_jobs
from sb3_dex.benchmark.train import _Evaluation, evaluate, run_cell

TESTS = Path(__file__).parents[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


def _runner(results: Path, algos: str, seeds: str, jobs: int, *extra: str) -> subprocess.Popen:
    command = [
        sys.executable,
        "-m",
        "sb3_dex.benchmark",
        "run",
        "--algos",
        algos,
        "--seeds",
        seeds,
        "--jobs",
        str(jobs),
        "--results",
        str(results),
        *TINY,
        *extra,
    ]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        start_new_session=True,
        # as from a terminal: a test run started in the background (``cmd &``) ignores SIGINT, and so would the runner
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _children(pid: int) -> set[int]:
    children = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        children |= {int(child) for child in (task / "children").read_text().split()}
    return children


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc to find the worker processes")
@pytest.mark.parametrize(
    "stop, returncode",
    [
        (lambda runner: runner.terminate(), -signal.SIGTERM),  # a scheduler stopping the job: the runner alone
        (lambda runner: os.killpg(runner.pid, signal.SIGINT), 130),  # Ctrl-C: the terminal's whole process group
        (lambda runner: runner.send_signal(signal.SIGINT), 130),  # an interrupt of the runner alone (kill -INT)
    ],
    ids=["sigterm", "ctrl-c", "sigint-runner-only"],
)
def test_a_stopped_runner_takes_its_workers_and_gives_back_its_claims(tmp_path, stop, returncode):
    """Workers must not train on as orphans, and the claim is given back at once (runners on other hosts would
    otherwise wait an hour for it to go stale)."""
    results = tmp_path / "results"
    runner = _runner(results, "dex", "0", 1, "--steps", "1000000")  # a cell of hours
    deadline = time.time() + 120
    while not (workers := _children(runner.pid)) and time.time() < deadline:
        time.sleep(0.2)
    assert workers, "the runner started no worker"
    time.sleep(5)  # the worker is running its cell
    assert list((results / "claims").glob("*.claim"))
    stop(runner)
    output, _ = runner.communicate(timeout=60)
    assert runner.returncode == returncode, output
    assert not list((results / "claims").glob("*.claim"))
    assert "Traceback" not in output
    deadline = time.time() + 30
    while any(_alive(pid) for pid in workers) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(pid) for pid in workers)


def _results(folder: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime for p in folder.glob("*.json")}


def test_tiny_sweep_is_killed_resumes_and_reports(tmp_path):
    results = tmp_path / "results"
    first = _runner(results, "dex,td3_norm", "0-1", jobs=2)
    deadline = time.time() + 400
    while not _results(results) and time.time() < deadline:
        time.sleep(0.5)
    assert _results(results), "no cell finished in time"
    os.killpg(first.pid, signal.SIGKILL)  # the runner and its workers, as when a login session or batch job ends
    first.wait()
    done_before = _results(results)
    assert 1 <= len(done_before) < 4

    second = _runner(results, "dex,td3_norm", "0-1", jobs=2)
    output, _ = second.communicate(timeout=600)
    assert second.returncode == 0, output
    done_after = _results(results)
    assert len(done_after) == 4, output
    # finished cells were skipped, not run again
    for name, mtime in done_before.items():
        assert done_after[name] == mtime
    assert "[done 4/4" in output and "sweep finished" in output
    assert "Traceback" not in output and "will be truncated" not in output  # a resume is not an accident to warn of

    record = json.loads(next(results.glob("dex__*.json")).read_text())
    assert record["cell"]["algo"] == "dex" and record["cell"]["steps"] == 1500
    assert [point[0] for point in record["curve"]] == [500, 1000, 1500]
    assert record["score"] == record["curve"][-1][1]
    assert {"wall_time_s", "git_revision", "versions", "host", "finished"} <= set(record)
    assert not (results / "claims").exists() or not list((results / "claims").iterdir())

    out = tmp_path / "report" / "results"
    report = subprocess.run(
        [sys.executable, "-m", "sb3_dex.benchmark", "report", "--results", str(results), "--out", str(out), "--reps", "500"],
        capture_output=True,
        text=True,
        env=_env(),
    )
    assert report.returncode == 0, report.stderr
    text = out.with_suffix(".md").read_text()
    assert "python -m sb3_dex.benchmark report" in text and "DEX" in text and "TD3+HER" in text
    scores = [json.loads(p.read_text())["score"] for p in results.glob("dex__*.json")]
    assert f"{np.mean(scores):.2f} ± {np.std(scores):.2f} (2)" in text
    assert (out.parent / "results_curves.png").stat().st_size > 1000


def test_two_runners_share_a_sweep_without_doing_a_cell_twice(tmp_path):
    results = tmp_path / "results"
    runners = [_runner(results, "dex", "0-2", jobs=1) for _ in range(2)]
    outputs = [runner.communicate(timeout=900)[0] for runner in runners]
    assert [r.returncode for r in runners] == [0, 0], outputs
    started = [line.split("started ")[1] for out in outputs for line in out.splitlines() if " started dex__" in line]
    assert sorted(started) == sorted(set(started)) and len(started) == 3, outputs
    assert len(_results(results)) == 3


def test_claims_are_exclusive_and_dead_owners_are_taken_over(tmp_path):
    cell = Cell("dex", "PointPickPlace-v0", 0)
    first, second = Claim(tmp_path, cell), Claim(tmp_path, cell)
    assert first.acquire() and not second.acquire()
    # the claim holds its owner from the moment it exists (a killed claimant leaves no empty claim), and no draft
    assert first.path.read_text() == first.owner
    assert [path.name for path in first.path.parent.iterdir()] == [first.path.name]
    first.release()
    assert second.acquire()
    # a claim left by a process that no longer exists on this host is stale at once
    second.path.write_text(f"{os.uname().nodename}:999999")
    third = Claim(tmp_path, cell)
    assert third.acquire()
    # a draft left by a claimant killed before linking it goes with the next claim; a live claimant's stays
    third.release()
    dead = third.path.with_name(f".{third.path.name}.999999")
    dead.write_text(f"{os.uname().nodename}:999999")
    live = third.path.with_name(f".{third.path.name}.1")
    live.write_text(f"{os.uname().nodename}:1")
    assert Claim(tmp_path, cell).acquire()
    assert not dead.exists() and live.exists()


def test_eta_counts_the_whole_wall_time_of_a_resumed_cell():
    # a cell resumed at 90k steps finishes within minutes of the runner's start, but its record holds
    # the 40 minutes it took in all: that, not the runner's share of it, is what the cells left will take
    progress = Progress(total=6, already_done=0, jobs=2, stream=io.StringIO())
    progress.finished("dex__NeedlePick-v0__seed0", {"score": 1.0, "wall_time_s": 2400.0})
    assert "left 5 | ETA 1h40m]" in progress.line()
    assert "finished dex__NeedlePick-v0__seed0: score 1.000 in 40.0 min" in progress.stream.getvalue()


def test_failed_cell_is_recorded_and_does_not_stop_the_sweep(tmp_path):
    results = tmp_path / "results"
    # a kNN support of 4 demo transitions is too small for DEX's k = 5, and fine for DDPGBC: one cell fails
    runner = _runner(results, "dex,ddpgbc", "0", 1, "--set", "demo_batch_size=4")
    output, _ = runner.communicate(timeout=600)
    assert runner.returncode == 1, output
    assert "FAILED dex" in output
    assert len(list((results / "failures").glob("*.json"))) == 1
    assert len(_results(results)) == 1


def test_cells_and_presets():
    cells = make_cells(["dex", "td3_norm"], ["NeedlePick-v0"], [0, 1], n_demos=(10, 100), overrides=({}, {"alpha": 1.0}))
    assert len(cells) == 16 and len({c.name for c in cells}) == 16
    assert Cell.from_dict(cells[3].to_dict()) == cells[3]
    assert len(preset_cells("shard-a")) == 3 * 6 * 3
    # the paper's values (100 demos, α = 5, k = 5) are Table I's DEX runs, not trained again
    assert {c.n_demos for c in preset_cells("table2")} == {10, 25, 50, 75} and len(preset_cells("table2")) == 4 * 10 * 3
    assert {dict(c.overrides)["alpha"] for c in preset_cells("alpha")} == {0.0, 1.0, 10.0, 20.0}
    assert {dict(c.overrides)["k"] for c in preset_cells("k")} == {1, 3, 7, 9} and len(preset_cells("k")) == 4 * 6 * 3
    assert parse_tasks("psm,BiPegTransfer-v0") == [
        "NeedleReach-v0",
        "GauzeRetrieve-v0",
        "NeedlePick-v0",
        "PegTransfer-v0",
        "BiPegTransfer-v0",
    ]
    assert parse_seeds("0-2,5") == [0, 1, 2, 5]


@pytest.mark.parametrize(
    ("text", "setting"),
    [
        ("alpha=1.0", ("alpha", 1.0)),
        ("scale_alpha=False", ("scale_alpha", False)),
        ("scale_alpha=false", ("scale_alpha", False)),
        ("demo_seed=null", ("demo_seed", None)),
        ('bc_kwargs={"ema": 0.01}', ("bc_kwargs", {"ema": 0.01})),
        ("guidance=actor", ("guidance", "actor")),
    ],
)
def test_settings_read_python_and_json_literals_and_keep_other_text(text, setting):
    assert _parse_setting(text) == setting


def test_cells_take_dict_valued_settings_and_group_by_them():
    settings = ({"bc_kwargs": {"ema": 0.01}}, {"bc_kwargs": {"ema": 0.001}})
    cells = make_cells(["dex"], ["NeedlePick-v0"], [0, 1], overrides=settings)
    assert len({c.name for c in cells}) == len(set(cells)) == 4
    assert Cell.from_dict(json.loads(json.dumps(cells[0].to_dict()))) == cells[0]
    jobs = lockstep_jobs(cells, 2)
    assert sorted(len(job) for job in jobs) == [2, 2]
    assert all(len({c.overrides_text for c in job}) == 1 for job in jobs)


class _Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, deterministic=True):
        return self.action, None


def test_evaluation_scores_the_last_step_or_the_mean_reward():
    # standing still never moves the puck: success 0 at the last step
    assert evaluate(_Constant([0.0, 0.0, 1.0]), gym.make("PointPickPlace-v0"), 3, seed=0) == 0.0
    track = gym.make("PointTrack-v0")
    score = evaluate(_Constant([0.0, 0.0]), track, 2, seed=0)
    assert -1.0 < score < 1.0  # the mean per-step reward of a task without a success flag


def _fake_records(
    folder: Path,
    scores: dict[str, dict[str, list[float]]],
    n_demos: int = 100,
    eval_episodes: int = 20,
    overrides: dict[str, float] | None = None,
    curve_steps: tuple[int, ...] = (50_000, 100_000),
    seeds: list[int] | None = None,
) -> None:
    """Result files whose curves rise linearly to the final score (value / 2 at 50k steps); ``seeds`` numbers the
    values of every task (default 0, 1, ...)."""
    for algo, by_task in scores.items():
        for task, values in by_task.items():
            for seed, value in zip(seeds or range(len(values)), values, strict=True):
                cell = Cell(
                    algo,
                    task,
                    seed,
                    n_demos=n_demos,
                    eval_episodes=eval_episodes,
                    overrides=tuple(sorted((overrides or {}).items())),
                )
                record = {
                    "cell": cell.to_dict(),
                    "score": value,
                    "curve": [[step, value * step / 100_000] for step in curve_steps],
                    "wall_time_s": 60.0,
                    "finished": "2026-12-13T10:00:00",
                    "git_revision": "abc",
                    "versions": {},
                    "host": {"name": "h", "platform": "Linux", "cpus": 2, "torch_threads": 1},
                }
                result_path(folder, cell).parent.mkdir(parents=True, exist_ok=True)
                result_path(folder, cell).write_text(json.dumps(record))


def test_report_matches_the_result_files(tmp_path):
    rng = np.random.default_rng(0)
    tasks = ["NeedleReach-v0", "GauzeRetrieve-v0", "NeedlePick-v0", "PegTransfer-v0", "NeedleRegrasp-v0", "BiPegTransfer-v0"]
    scores = {algo: {t: list(rng.uniform(low, 1.0, 4).round(2)) for t in tasks} for algo, low in (("dex", 0.6), ("td3", 0.0))}
    _fake_records(tmp_path, scores)
    _fake_records(tmp_path, {"dex": {t: [0.1, 0.2, 0.3, 0.4] for t in tasks}}, n_demos=10)
    records = load_records([tmp_path])
    table, aggregates = table_one(records, reps=2000)
    psm = np.array([scores["dex"][t] for t in tasks[:4]]).T
    flat = np.sort(psm.ravel())
    expected_iqm = flat[len(flat) // 4 : len(flat) - len(flat) // 4].mean()
    point, low, high = aggregates["PSM"]["iqm"]["dex"]
    assert point == pytest.approx(expected_iqm) and low <= point <= high
    assert "| DEX |" in table and "**PSM IQM**" in table and "**Bi-PSM IQM**" in table
    assert f"{np.mean(scores['td3']['NeedlePick-v0']):.2f} ± {np.std(scores['td3']['NeedlePick-v0']):.2f} (4)" in table
    # the paper's DEX figures beside ours, per task only
    assert "| *DEX in the paper* | 1.00 | 0.73 | 0.94 | 0.73 | – | 0.63 | 0.18 | – | – |" in table
    demos_table = table_two(records)
    assert "| 10 | 0.25 ± 0.11 (4)" in demos_table
    path = write_report([tmp_path], tmp_path / "out" / "results", "python -m sb3_dex.benchmark report", reps=500)
    assert "Table II" in path.read_text()
    assert "last step of 20 deterministic evaluation episodes" in path.read_text()


def test_records_of_superseded_defaults_stay_out_of_the_report(tmp_path):
    _fake_records(tmp_path / "prodex", {"prodex": {"NeedleReach-v0": [1.0]}})
    _fake_records(tmp_path / "prodex" / "superseded", {"prodex": {"NeedleReach-v0": [0.0, 0.5]}})
    assert [r["score"] for r in load_records([tmp_path])] == [1.0]


def test_report_states_the_evaluation_episodes_of_the_runs(tmp_path):
    _fake_records(tmp_path, {"dex": {"NeedleReach-v0": [1.0]}}, eval_episodes=5)
    path = write_report([tmp_path], tmp_path / "results", "python -m sb3_dex.benchmark report", reps=100)
    assert "last step of 5 deterministic evaluation episodes" in path.read_text()
    _fake_records(tmp_path, {"td3": {"NeedleReach-v0": [1.0]}})
    path = write_report([tmp_path], tmp_path / "results", "python -m sb3_dex.benchmark report", reps=100)
    assert "last step of 5 or 20 deterministic evaluation episodes" in path.read_text()


def test_learning_curves_keep_one_style_per_method_in_every_panel(tmp_path, monkeypatch):
    """A method keeps its colour and dash in every panel even where another method has no runs, methods with
    identical curves stay distinguishable, and the legend names every method."""
    import matplotlib.pyplot as plt

    figures = []
    monkeypatch.setattr(plt, "close", figures.append)
    _fake_records(tmp_path, {"dex": {"NeedlePick-v0": [1.0]}, "td3": {"NeedleReach-v0": [1.0], "NeedlePick-v0": [1.0]}})
    plot_curves(load_records([tmp_path]), tmp_path / "curves.png")
    (figure,) = figures
    styles: dict[str, set] = {}
    for ax in figure.axes:
        for line in ax.get_lines():
            styles.setdefault(line.get_label(), set()).add((line.get_color(), str(line.get_linestyle())))
    assert set(styles) == {"DEX", "TD3+HER"} and all(len(s) == 1 for s in styles.values())
    assert styles["DEX"] != styles["TD3+HER"]
    assert [text.get_text() for text in figure.legends[0].get_texts()] == ["DEX", "TD3+HER"]
    assert (tmp_path / "curves.png").stat().st_size > 0


def _iqm(values: list[float]) -> float:
    """The interquartile mean as the paper defines it: the mean of the middle half of the sorted values."""
    flat = np.sort(values)
    cut = len(flat) // 4
    return float(flat[cut : len(flat) - cut].mean())


PSM_TASKS = ["NeedleReach-v0", "GauzeRetrieve-v0", "NeedlePick-v0", "PegTransfer-v0"]
BIPSM_TASKS = ["NeedleRegrasp-v0", "BiPegTransfer-v0"]


def _partial_shards(folder: Path) -> dict[str, dict[str, list[float]]]:
    """DEX with seeds 0-2 on PSM and Bi-PSM; TD3+HER with seeds 0-1 on PSM, seed 2 only on NeedleReach, no Bi-PSM;
    DDPGBC with seeds 0-2 on Bi-PSM only; VINN (evaluated once) with seed 0 on NeedleReach only."""
    rng = np.random.default_rng(1)
    dex = {t: list(rng.uniform(0.5, 1.0, 3).round(2)) for t in PSM_TASKS + BIPSM_TASKS}
    td3 = {t: list(rng.uniform(0.0, 0.6, 3 if t == "NeedleReach-v0" else 2).round(2)) for t in PSM_TASKS}
    ddpgbc = {t: list(rng.uniform(0.0, 0.5, 3).round(2)) for t in BIPSM_TASKS}
    _fake_records(folder, {"dex": dex, "td3": td3, "ddpgbc": ddpgbc})
    _fake_records(folder, {"vinn": {"NeedleReach-v0": [0.75]}}, curve_steps=(100_000,))
    return {"dex": dex, "td3": td3, "ddpgbc": ddpgbc, "vinn": {"NeedleReach-v0": [0.75]}}


def test_report_aggregates_over_the_runs_all_compared_methods_share(tmp_path):
    """Each aggregate compares the methods with the most runs on its tasks, over the cells they all have: TD3+HER
    (9 of DEX's 12 PSM cells) and VINN (one cell) are left out of PSM rather than narrowing DEX's cells to theirs."""
    scores = _partial_shards(tmp_path)
    results = comparisons(load_records([tmp_path]), reps=200)
    shared = results["shared"]
    assert shared["PSM"]["methods"] == ["dex"]
    assert shared["PSM"]["cells"] == [[t, s] for t in PSM_TASKS for s in range(3)]
    assert shared["Bi-PSM"]["methods"] == ["dex", "ddpgbc"]
    assert shared["Bi-PSM"]["cells"] == [[t, s] for t in BIPSM_TASKS for s in range(3)]
    bipsm = [scores["dex"][t][s] for t in BIPSM_TASKS for s in range(3)]
    point, low, high = shared["Bi-PSM"]["iqm"]["dex"]
    assert point == pytest.approx(_iqm(bipsm)) and low <= point <= high
    assert shared["Bi-PSM"]["iqm"]["ddpgbc"][0] == pytest.approx(
        _iqm([scores["ddpgbc"][t][s] for t in BIPSM_TASKS for s in range(3)])
    )
    assert shared["Overall"]["methods"] == ["dex"] and len(shared["Overall"]["cells"]) == 18

    table = shared_table(shared)
    assert "| Bi-PSM | NeedleRegrasp, BiPegTransfer, seeds 0–2 (6 cells) | DEX, DDPGBC | " in table
    assert f"**{_iqm(bipsm):.2f}**" in table.splitlines()[3]
    assert "| PSM | NeedleReach…PegTransfer, seeds 0–2 (12 cells) | DEX | " in table
    # the methods left out of an aggregate are still compared with DEX over the cells the two share
    assert results["improvement"]["td3"]["PSM"]["probability"] is not None


def test_shared_aggregates_choose_methods_by_their_runs_at_the_first_three_seeds(tmp_path):
    """A method with seeds 3-4 besides 0-2 does not push out those with 0-2 only (its extra seeds are not shared);
    one missing cell, or one task of four, leaves a method out."""
    full = {t: [0.5, 0.75, 1.0] for t in PSM_TASKS}
    bc = {t: [0.25, 0.5, 0.75] if t != "PegTransfer-v0" else [0.25, 0.5] for t in PSM_TASKS}
    _fake_records(tmp_path, {"dex": full, "td3": {t: [0.0, 0.25, 0.5] for t in PSM_TASKS}, "bc": bc})
    _fake_records(tmp_path, {"dex": {"NeedleReach-v0": [1.0, 1.0]}}, seeds=[3, 4])
    _fake_records(tmp_path, {"ddpg": {"NeedleReach-v0": [1.0]}})
    shared = comparisons(load_records([tmp_path]), reps=100)["shared"]
    assert shared["PSM"]["methods"] == ["dex", "td3"]
    assert shared["PSM"]["cells"] == [[t, s] for t in PSM_TASKS for s in range(3)]
    assert shared["PSM"]["iqm"]["td3"][0] == pytest.approx(_iqm([0.0, 0.25, 0.5] * 4))
    assert compared_methods(select(load_records([tmp_path])), ["NeedleReach-v0"]) == ["dex", "td3", "bc"]


def test_the_report_names_the_methods_whose_intervals_are_apart_from_dex(tmp_path):
    """Per shared aggregate, a method is below or above DEX only when the two intervals do not overlap."""
    _fake_records(
        tmp_path,
        {
            "dex": {t: [0.5, 0.55, 0.6] for t in PSM_TASKS},
            "td3": {t: [0.0, 0.05, 0.1] for t in PSM_TASKS},
            "bc": {t: [0.9, 0.95, 1.0] for t in PSM_TASKS},
            "ddpgbc": {t: [0.45, 0.55, 0.65] for t in PSM_TASKS},
        },
    )
    write_report([tmp_path], tmp_path / "results", command="report", reps=200)
    shared = json.loads((tmp_path / "results_aggregates.json").read_text())["shared"]
    assert apart_from(shared) == {"PSM": {"below": ["td3"], "above": ["bc"]}}
    published = (tmp_path / "results.md").read_text()
    assert "- PSM: below TD3+HER; above BC\n" in published
    assert "DDPGBC" not in published.split("apart from DEX's")[1].split("##")[0]


def test_cells_are_described_as_task_spans_and_seed_ranges():
    tasks = PSM_TASKS + BIPSM_TASKS
    assert describe_cells((t, s) for t in tasks for s in range(3)) == "NeedleReach…BiPegTransfer, seeds 0–2"
    cells = [("ECMReach-v0", 0), ("MisOrient-v0", 0)] + [(t, s) for t in PSM_TASKS for s in (0, 2)]
    assert describe_cells(cells) == "ECMReach, MisOrient, seed 0; NeedleReach…PegTransfer, seeds 0, 2"
    assert describe_cells([("NeedleReach-v0", 1), ("NeedlePick-v0", 1)]) == "NeedleReach, NeedlePick, seed 1"
    assert describe_cells([]) == "none"


def test_probability_of_improvement_counts_wins_and_half_ties():
    ones, zeros = np.ones(3), np.zeros(3)
    assert probability_of_improvement([ones], [zeros], reps=100) == (1.0, 1.0, 1.0)
    assert probability_of_improvement([ones, zeros], [ones, zeros], reps=100) == (0.5, 0.5, 0.5)
    # task 1: 0.6 beats 0.4 and ties 0.6 -> 3/4; task 2: 0.2 loses to 0.3 -> 0; averaged over tasks: 3/8
    point, low, high = probability_of_improvement(
        [np.array([0.6, 0.6]), np.array([0.2])], [np.array([0.4, 0.6]), np.array([0.3])], reps=500
    )
    assert point == pytest.approx((3 / 4 + 0) / 2) and 0.0 <= low <= point <= high <= 0.5
    # rliable's definition (Mann-Whitney U), on runs x tasks matrices
    from rliable import metrics

    rng = np.random.default_rng(0)
    x, y = rng.uniform(size=(5, 3)).round(1), rng.uniform(size=(4, 3)).round(1)
    expected = metrics.probability_of_improvement(x, y)
    assert probability_of_improvement(list(x.T), list(y.T), reps=10)[0] == pytest.approx(expected)


def test_report_probability_of_improvement_uses_the_cells_both_methods_have(tmp_path):
    scores = _partial_shards(tmp_path)
    records = load_records([tmp_path])
    comparison = comparisons(records, reps=300)["improvement"]
    assert list(comparison) == ["ddpgbc", "td3", "vinn"]
    psm = comparison["td3"]["PSM"]
    assert psm["cells"] == [["NeedleReach-v0", s] for s in range(3)] + [[t, s] for t in PSM_TASKS[1:] for s in range(2)]
    per_task = []
    for task in PSM_TASKS:
        y = scores["td3"][task]
        x = scores["dex"][task][: len(y)]
        per_task.append(np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y]))
    point, low, high = psm["probability"]
    assert point == pytest.approx(np.mean(per_task)) and low <= point <= high
    assert comparison["td3"]["Bi-PSM"] == {"cells": [], "probability": None}
    assert comparison["ddpgbc"]["PSM"]["probability"] is None
    # DEX's Bi-PSM scores (0.5 or more) are all above DDPGBC's (below 0.5)
    assert comparison["ddpgbc"]["Bi-PSM"]["probability"] == (1.0, 1.0, 1.0)
    table = improvement_table(comparison)
    assert f"| DEX vs TD3+HER | PSM | **{point:.2f}** [{low:.2f}, {high:.2f}] | NeedleReach, seeds 0–2; " in table
    assert "| DEX vs TD3+HER | Bi-PSM | – | none shared |" in table


def test_performance_profiles_are_the_fraction_of_runs_above_each_threshold(tmp_path):
    profile, low, high = performance_profile([np.array([0.0, 0.5, 1.0]), np.array([0.25])], reps=300)
    taus = np.linspace(0, 1, 101)
    # above 0: 0.25, 0.5, 1.0; above 0.25: 0.5, 1.0; above 0.5: 1.0; above 1: none
    assert profile[[0, 25, 50, 100]] == pytest.approx([3 / 4, 2 / 4, 1 / 4, 0])
    assert profile == pytest.approx([np.mean(np.array([0.0, 0.5, 1.0, 0.25]) > tau) for tau in taus])
    assert np.all(low <= profile) and np.all(profile <= high)
    # with one run per task nothing varies between bootstrap samples
    assert performance_profile([np.array([0.3]), np.array([0.7])], reps=50)[1][50] == 0.5

    scores = _partial_shards(tmp_path)
    results = comparisons(load_records([tmp_path]), reps=100)
    bipsm = results["profiles"]["Bi-PSM"]
    assert set(bipsm) == {"dex", "ddpgbc"} and set(results["profiles"]["Overall"]) == {"dex"}
    values = np.array([scores["ddpgbc"][t][s] for t in BIPSM_TASKS for s in range(3)])
    assert bipsm["ddpgbc"]["profile"] == pytest.approx([np.mean(values > tau) for tau in taus])


def test_sample_efficiency_is_the_iqm_at_each_step_over_the_cells_evaluated_there(tmp_path):
    _fake_records(tmp_path, {"dex": {t: [0.8, 0.6] for t in PSM_TASKS}, "td3": {t: [0.4, 0.2] for t in PSM_TASKS}})
    # a third DEX seed and a TD3+HER run evaluated at 100k steps only: at 50k, NeedleReach seed 2 is not shared
    _fake_records(tmp_path, {"dex": {"NeedleReach-v0": [1.0]}}, seeds=[2])
    _fake_records(tmp_path, {"td3": {"NeedleReach-v0": [0.0]}}, seeds=[2], curve_steps=(100_000,))
    _fake_records(tmp_path, {"vinn": {"NeedleReach-v0": [0.5]}}, curve_steps=(100_000,))
    records = load_records([tmp_path])
    curves = comparisons(records, reps=200)["efficiency"]["PSM"]
    assert curves["methods"] == ["dex", "td3"]  # VINN, evaluated once, has no curve
    assert curves["cells"]["50000"] == [[t, s] for t in PSM_TASKS for s in range(2)]
    assert curves["cells"]["100000"] == [["NeedleReach-v0", s] for s in range(3)] + [
        [t, s] for t in PSM_TASKS[1:] for s in range(2)
    ]
    (step_50k, *_), (step_100k, *_) = curves["iqm"]["dex"]
    assert (step_50k, step_100k) == (50_000, 100_000)
    assert curves["iqm"]["dex"][0][1] == pytest.approx(_iqm([0.4, 0.3] * 4))
    assert curves["iqm"]["dex"][1][1] == pytest.approx(_iqm([0.8, 0.6] * 4 + [1.0]))
    assert curves["iqm"]["td3"][1][1] == pytest.approx(_iqm([0.4, 0.2] * 4 + [0.0]))
    path = write_report([tmp_path], tmp_path / "out" / "results", "python -m sb3_dex.benchmark report", reps=100)
    text = path.read_text()
    assert "- PSM (DEX, TD3+HER): at 50k: NeedleReach…PegTransfer, seeds 0, 1 (8 cells); at 100k: NeedleReach, " in text
    assert "- Not shown: VINN (evaluated once, without a learning curve)." in text
    for name in ("profiles", "efficiency"):
        assert f"](results_{name}.png)" in text
        assert (path.parent / f"results_{name}.png").stat().st_size > 1000


def test_report_shows_the_alpha_and_k_sweeps_apart_from_table_one(tmp_path):
    _fake_records(tmp_path, {"dex": {"NeedlePick-v0": [0.9, 0.7]}})
    path = write_report([tmp_path], tmp_path / "out" / "results", "python -m sb3_dex.benchmark report", reps=50)
    assert "No result files of the α or k sweeps (presets `alpha`, `k`) yet." in path.read_text()
    assert not (path.parent / "results_sweeps.png").exists()

    for alpha, scores in ((0.0, [0.2, 0.4]), (10.0, [0.6, 1.0])):
        _fake_records(tmp_path, {"dex": {"NeedlePick-v0": scores, "BiPegTransfer-v0": [0.0]}}, overrides={"alpha": alpha})
    _fake_records(tmp_path, {"dex": {"NeedlePick-v0": [0.5, 0.5, 0.8]}}, overrides={"k": 3})
    # seed 1 of the sweep's own run at Table I's alpha takes the place of Table I's seed 1 (0.7), not beside it
    _fake_records(tmp_path, {"dex": {"NeedlePick-v0": [0.1]}}, overrides={"alpha": 5.0}, seeds=[1])
    records = load_records([tmp_path])
    sweeps = comparisons(records, reps=50)["sweeps"]
    assert table_one_value("alpha") == 5.0 and table_one_value("k") == 5.0
    assert sweeps == {
        "alpha": {
            "NeedlePick-v0": {0.0: [0.2, 0.4], 5.0: [0.9, 0.1], 10.0: [0.6, 1.0]},
            "BiPegTransfer-v0": {0.0: [0.0], 10.0: [0.0]},
        },
        "k": {"NeedlePick-v0": {3.0: [0.5, 0.5, 0.8], 5.0: [0.9, 0.7]}},
    }
    text = sweep_tables(sweeps)
    assert "| NeedlePick | 0.30 ± 0.10 (2) | 0.50 ± 0.40 (2) | 0.80 ± 0.20 (2) |" in text
    assert "| BiPegTransfer | 0.00 ± 0.00 (1) | – | 0.00 ± 0.00 (1) |" in text
    assert f"| NeedlePick | {np.mean([0.5, 0.5, 0.8]):.2f} ± {np.std([0.5, 0.5, 0.8]):.2f} (3) | 0.80 ± 0.10 (2) |" in text
    # Table I keeps the paper's setting only
    assert select(records)["dex"].keys() == {"NeedlePick-v0"} and len(select(records)["dex"]["NeedlePick-v0"]) == 2
    assert "| DEX | 0.80 ± 0.10 (2) |" in table_one(records, reps=50)[0]
    path = write_report([tmp_path], tmp_path / "out" / "results", "python -m sb3_dex.benchmark report", reps=50)
    assert text in path.read_text() and "![alpha and k sweeps](results_sweeps.png)" in path.read_text()
    assert (path.parent / "results_sweeps.png").stat().st_size > 1000


def test_report_lists_other_settings_apart_from_table_one_beside_its_runs_on_the_same_cells(tmp_path):
    _fake_records(tmp_path, {"prodex": {"NeedleRegrasp-v0": [0.4], "BiPegTransfer-v0": [0.0]}})
    _fake_records(tmp_path, {"dex": {"NeedleRegrasp-v0": [0.3, 0.9], "BiPegTransfer-v0": [0.0, 0.0]}})
    setting = {"averaged_actor": True, "bc_kwargs": {"ema": 0.01}}
    _fake_records(
        tmp_path, {"prodex": {"NeedleRegrasp-v0": [0.7, 0.5, 0.9], "BiPegTransfer-v0": [0.6, 0.2, 0.8]}}, overrides=setting
    )
    # a Fig. 4 sweep run and a Table II run have their own sections
    _fake_records(tmp_path, {"dex": {"NeedleRegrasp-v0": [0.3]}}, overrides={"alpha": 1.0})
    _fake_records(tmp_path, {"dex": {"NeedleRegrasp-v0": [0.1]}}, n_demos=10)
    records = load_records([tmp_path])
    (entry,) = other_settings(records, reps=200)
    assert entry["algo"] == "prodex" and entry["overrides"] == setting
    assert entry["runs"] == {"NeedleRegrasp-v0": [0.7, 0.5, 0.9], "BiPegTransfer-v0": [0.6, 0.2, 0.8]}
    point, low, high = entry["iqm"]
    assert point == pytest.approx(_iqm([0.7, 0.5, 0.9, 0.6, 0.2, 0.8])) and low <= point <= high
    same = entry["same_cells"]
    assert same["cells"] == [["NeedleRegrasp-v0", 0], ["BiPegTransfer-v0", 0]]
    assert same["iqm"][0] == pytest.approx(0.65) and same["table_iqm"][0] == pytest.approx(0.2)
    text = other_settings_table([entry])
    assert '| ProDEX | `averaged_actor=true`, `bc_kwargs={"ema": 0.01}` | 0.70 ± 0.16 (3) | 0.53 ± 0.25 (3) |' in text
    assert "(NeedleRegrasp, BiPegTransfer, seed 0) |" in text
    # against DEX on the seeds both have: on NeedleRegrasp 0.7 and 0.5 each beat 0.3 and lose to 0.9 (P = 0.5), on
    # BiPegTransfer 0.6 and 0.2 beat both 0.0 (P = 1)
    (bipsm,) = entry["against_reference"].values()
    assert bipsm["cells"] == [[task, seed] for task in ("NeedleRegrasp-v0", "BiPegTransfer-v0") for seed in (0, 1)]
    assert bipsm["iqm"][0] == pytest.approx(_iqm([0.7, 0.5, 0.6, 0.2]))
    assert bipsm["reference_iqm"][0] == pytest.approx(_iqm([0.3, 0.9, 0.0, 0.0]))
    assert bipsm["probability"][0] == pytest.approx((0.5 + 1.0) / 2)
    versus = against_reference_table([entry])
    assert (
        '| ProDEX | `averaged_actor=true`, `bc_kwargs={"ema": 0.01}` | Bi-PSM | NeedleRegrasp, BiPegTransfer, seeds 0, 1 (4'
        in versus
    )
    assert versus.endswith(f"| **0.75** [{bipsm['probability'][1]:.2f}, {bipsm['probability'][2]:.2f}] |")
    # Table I keeps the defaults
    assert "| ProDEX | 0.40 ± 0.00 (1) | 0.00 ± 0.00 (1) |" in table_one(records, reps=50)[0]
    path = write_report([tmp_path], tmp_path / "out" / "results", "python -m sb3_dex.benchmark report", reps=200)
    assert "## Other settings" in path.read_text() and text in path.read_text() and versus in path.read_text()


def test_a_setting_that_a_preset_runs_is_named_by_the_preset():
    assert preset_of("prodex", PRODEX_AWR) == "prodex-awr"
    assert preset_of("dex", PRODEX_AWR) is None and preset_of("prodex", {}) is None
    assert preset_of("prodex", {**PRODEX_AWR, "alpha": 1.0}) is None


def test_table_one_intervals_agree_with_rliable():
    """Table I's IQM intervals come from the report's own stratified bootstrap; rliable's, on the same matrices,
    agree with them up to the bootstrap's sampling error."""
    from rliable import library as rly
    from rliable import metrics

    rng = np.random.default_rng(2)
    matrices = {"dex": rng.uniform(0.3, 1.0, size=(5, 4)).round(2), "td3": rng.uniform(0.0, 0.6, size=(5, 4)).round(2)}
    ours = iqm_with_ci(matrices, reps=20_000)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=FutureWarning)
        point, interval = rly.get_interval_estimates(
            matrices, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=20_000, random_state=np.random.RandomState(0)
        )
    for algo, matrix in matrices.items():
        assert ours[algo][0] == pytest.approx(point[algo][0]) == pytest.approx(_iqm(list(matrix.ravel())))
        assert ours[algo][1:] == pytest.approx(tuple(interval[algo][:, 0]), abs=0.02)


def test_table_one_is_the_same_each_time_it_is_made(tmp_path):
    """The intervals are seeded (rliable with arch 7 draws its resamples unseeded, whatever ``random_state`` it is
    given): the same files give the same digits, which the published-results check below relies on."""
    _partial_shards(tmp_path)
    records = load_records([tmp_path])
    matrices = {"dex": np.random.default_rng(3).uniform(size=(3, 4))}
    assert iqm_with_ci(matrices, reps=50) == iqm_with_ci(matrices, reps=50)
    assert table_one(records, reps=50) == table_one(records, reps=50)
    # a mean of exactly 0.925 (DDPGBC's PSM runs): every order of the runs must round the same way
    runs = np.array([1.0, 0.85, 0.9, 0.75, 1.0, 1.0, 0.95, 0.15, 1.0, 0.85, 1.0, 0.55])
    orders = np.random.default_rng(0).permuted(np.tile(runs, (200, 1)), axis=1)
    assert len({float(value) for value in iqm(orders)}) == 1


def test_published_results_are_the_report_of_the_committed_result_files():
    """docs/results.md holds exactly the tables the report makes from results/: a number edited by hand, or a result
    file committed without regenerating the report, fails here."""
    published = (TESTS.parent / "docs" / "results.md").read_text()
    records = load_records([TESTS.parent / "results"])
    assert f"# Benchmark results ({len(records)} runs)" in published
    table, _ = table_one(records)
    assert table in published
    results = comparisons(records)
    assert shared_table(results["shared"]) in published
    assert apart_text(apart_from(results["shared"])) in published
    assert (improvement_table(results["improvement"]) if results["improvement"] else "No DEX runs") in published
    assert (sweep_tables(results["sweeps"]) if results["sweeps"] else "No result files of the α or k sweeps") in published
    assert not results["other_settings"] or other_settings_table(results["other_settings"]) in published
    assert not results["other_settings"] or against_reference_table(results["other_settings"]) in published


def _read_once(revision):
    """A ``git_revision`` that answers once: the run must read its revision when it starts, not when it ends (the
    checkout may have moved to another commit by then)."""
    answers = iter([revision])
    return lambda: next(answers)


def test_an_interrupted_cell_resumes_from_its_last_checkpoint_without_a_warning(tmp_path, monkeypatch):
    """The cell is stopped right after its first checkpoint (mid-episode, as a kill would find it); the next run
    continues from there, keeps the first evaluation, and does not warn about the episode the stop cut short. The
    record names the commit of each part."""
    cell = Cell(
        "td3_norm",
        "PointPickPlace-v0",
        0,
        steps=1000,
        eval_every=500,
        eval_episodes=2,
        overrides=(("learning_starts", 100), ("batch_size", 16)),
    )
    checkpoint_on_step = _Evaluation._on_step

    def stop_after_the_first_checkpoint(self):
        if checkpoint_on_step(self) and self.curve:
            raise KeyboardInterrupt
        return True

    monkeypatch.setattr(_Evaluation, "_on_step", stop_after_the_first_checkpoint)
    monkeypatch.setattr(train_module, "git_revision", _read_once("aaa"))
    with pytest.raises(KeyboardInterrupt):
        run_cell(cell, tmp_path)
    partial = tmp_path / "partial" / cell.name
    progress = json.loads((partial / "progress.json").read_text())
    first = progress["curve"]
    assert [point[0] for point in first] == [500] and (partial / "replay_buffer.pkl").exists()
    assert progress["git_revisions"] == ["aaa"]

    monkeypatch.setattr(_Evaluation, "_on_step", checkpoint_on_step)
    monkeypatch.setattr(train_module, "git_revision", _read_once("bbb"))
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=UserWarning, module="stable_baselines3")
        record = run_cell(cell, tmp_path)
    assert [point[0] for point in record["curve"]] == [500, 1000] and record["curve"][0] == first[0]
    assert record["git_revision"] == "bbb" and record["earlier_revisions"] == ["aaa"]
