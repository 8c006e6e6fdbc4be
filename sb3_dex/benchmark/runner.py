"""Running a sweep of cells in parallel worker processes, resumably, on one or several machines.

Every runner works through the same list: it skips cells whose result file exists, claims a cell before running
it (see :class:`~sb3_dex.benchmark.cells.Claim`) and writes the result file when the cell is done. Several runners
(on one machine or on many, sharing the results folder over a network file system) therefore split a sweep
between them without talking to each other. With ``backend="ray"`` the cells run on a Ray cluster instead of local
processes (``ray.util.multiprocessing.Pool``); the driver writes the result files.
"""

from __future__ import annotations

import importlib
import os
import signal
import statistics
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TextIO

from sb3_dex.benchmark.cells import Cell, Claim, is_done, load_result, result_path
from sb3_dex.common.checks import check_choice, check_int
from sb3_dex.fileio import atomic_write_json

HEARTBEAT_S = 300.0
#: how often a local worker checks that its runner is still alive
ORPHAN_CHECK_S = 2.0


def _exit_with_runner(runner_pid: int) -> None:
    """Worker initializer: leave when the runner is gone (killed, or stopped with SIGTERM), instead of training on
    as an orphan that nobody waits for; the cell resumes from its last checkpoint on the next run."""

    def watch() -> None:
        while os.getppid() == runner_pid:
            time.sleep(ORPHAN_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _release_claims(running: dict[Future, tuple[Cell, Claim]]) -> None:
    for _, claim in list(running.values()):
        claim.release()


@contextmanager
def _claims_released_on_sigterm(running: dict[Future, tuple[Cell, Claim]]) -> Iterator[None]:
    """A runner stopped with SIGTERM (a scheduler ending the job) gives its cells back at once, so that runners on
    other machines take them over now rather than after an hour without heartbeat; then it dies as SIGTERM would.
    Only the main thread can install signal handlers: a sweep started from another thread keeps the default."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def release_and_die(signum: int, frame: Any) -> None:
        _release_claims(running)
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    previous = signal.signal(signal.SIGTERM, release_and_die)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _work(cell_data: dict[str, Any], results: str, demo_cache: str, gym_packages: Sequence[str]) -> dict[str, Any]:
    """Worker entry point: one core per cell, the task package imported, the cell run."""
    import torch as th

    th.set_num_threads(1)
    importlib.import_module("surgical_envs")
    for module in gym_packages:
        importlib.import_module(module)
    from sb3_dex.benchmark.train import run_cell

    return run_cell(Cell.from_dict(cell_data), Path(results), Path(demo_cache))


class Progress:
    """Cells done / running / left, with an ETA from the wall time of the cells finished so far."""

    def __init__(self, total: int, already_done: int, jobs: int, stream: TextIO = sys.stdout):
        self.total, self.done, self.jobs, self.stream = total, already_done, jobs, stream
        self.running = 0
        self.elsewhere = 0
        self.failed = 0
        self.durations: list[float] = []

    def line(self) -> str:
        left = self.total - self.done - self.running - self.elsewhere
        if self.durations:
            eta = statistics.median(self.durations) * (left + self.running / 2) / max(self.jobs, 1)
            eta_text = f"ETA {int(eta // 3600)}h{int(eta % 3600 // 60):02d}m"
        else:
            eta_text = "ETA unknown"
        elsewhere = f" | claimed elsewhere {self.elsewhere}" if self.elsewhere else ""
        return f"[done {self.done}/{self.total} | running {self.running}{elsewhere} | left {left} | {eta_text}]"

    def say(self, message: str) -> None:
        print(f"{time.strftime('%H:%M:%S')} {self.line()} {message}", file=self.stream, flush=True)

    def finished(self, name: str, record: dict[str, Any]) -> None:
        # the record's wall time spans every resumed segment of the cell: timing only this runner's
        # segment would make a sweep that starts by finishing interrupted cells promise far too early an end
        self.done += 1
        self.durations.append(record["wall_time_s"])
        self.say(f"finished {name}: score {record['score']:.3f} in {record['wall_time_s'] / 60:.1f} min")


def run_sweep(
    cells: Sequence[Cell],
    results: Path,
    jobs: int = 2,
    backend: str = "local",
    demo_cache: Path | None = None,
    gym_packages: Sequence[str] = (),
    stream: TextIO = sys.stdout,
) -> list[dict[str, Any]]:
    """Run every cell of ``cells`` that has no result yet; return the records of the cells run now.

    :param cells: the sweep
    :param results: the results folder (shared by every runner of the sweep)
    :param jobs: parallel worker processes (at least 1)
    :param backend: ``"local"`` processes or ``"ray"``
    :param demo_cache: demo cache folder (default ``<results>/demos``)
    :param gym_packages: modules the workers import (they register envs)
    :param stream: where the progress lines go
    """
    check_int("jobs", jobs, minimum=1)
    check_choice("backend", backend, ("local", "ray"))
    for cell in cells:
        # an eval_every of 0 would evaluate and checkpoint at every env step: a run that never ends
        for name in ("steps", "eval_every", "eval_episodes", "n_demos"):
            check_int(f"{name} of cell {cell.name}", getattr(cell, name), minimum=1)
        check_int(f"seed of cell {cell.name}", cell.seed, minimum=0)
    results.mkdir(parents=True, exist_ok=True)
    demo_cache = demo_cache or results / "demos"
    todo = [cell for cell in cells if not is_done(results, cell)]
    for cell in cells:
        if cell not in todo:
            Claim(results, cell).clear_if_stale()
    progress = Progress(len(cells), len(cells) - len(todo), jobs, stream)
    progress.say(f"starting {len(todo)} cells with {jobs} {backend} workers, results in {results}")
    if backend == "ray":
        return _run_ray(todo, results, jobs, demo_cache, gym_packages, progress)

    records: list[dict[str, Any]] = []
    running: dict[Future, tuple[Cell, Claim]] = {}
    pending = list(todo)
    stop = threading.Event()
    heart = threading.Thread(target=_heartbeats, args=(running, stop), daemon=True)
    heart.start()
    # a fresh process per cell (Python >= 3.11): no memory or PyBullet state carries over between cells
    fresh = {"max_tasks_per_child": 1} if sys.version_info >= (3, 11) else {}
    try:
        with (
            _claims_released_on_sigterm(running),
            ProcessPoolExecutor(  # type: ignore[call-overload]
                max_workers=jobs,
                mp_context=get_context("spawn"),
                initializer=_exit_with_runner,
                initargs=(os.getpid(),),
                **fresh,
            ) as pool,
        ):
            while pending or running:
                while pending and len(running) < jobs:
                    cell = pending.pop(0)
                    claim = Claim(results, cell)
                    if is_done(results, cell):
                        claim.clear_if_stale()
                        progress.done += 1
                        continue
                    if not claim.acquire():
                        progress.elsewhere += 1
                        progress.say(f"skipped {cell.name}: another runner has claimed it")
                        continue
                    future = pool.submit(_work, cell.to_dict(), str(results), str(demo_cache), tuple(gym_packages))
                    running[future] = (cell, claim)
                    progress.running = len(running)
                    progress.say(f"started {cell.name}")
                if not running:
                    break
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for future in finished:
                    cell, claim = running.pop(future)
                    progress.running = len(running)
                    try:
                        record = future.result()
                    except Exception as exc:  # a failed cell must not stop the sweep; it is retried on the next run
                        _write_failure(results, cell, exc)
                        progress.failed += 1
                        progress.say(f"FAILED {cell.name}: {type(exc).__name__}: {exc}")
                    else:
                        records.append(record)
                        progress.finished(cell.name, record)
                    finally:
                        claim.release()
    finally:
        stop.set()
        _release_claims(running)
    if progress.failed:
        progress.say(
            f"{progress.failed} cells failed (errors in {results / 'failures'}); fix the cause and run again to retry them"
        )
    else:
        progress.say("sweep finished" if progress.done == progress.total else "runner stopped; run again to resume")
    return records


def _heartbeats(running: dict[Future, tuple[Cell, Claim]], stop: threading.Event) -> None:
    while not stop.wait(HEARTBEAT_S):
        for _, claim in list(running.values()):
            claim.heartbeat()


def _write_failure(results: Path, cell: Cell, exc: BaseException) -> None:
    atomic_write_json(
        results / "failures" / f"{cell.name}.json", {"cell": cell.to_dict(), "error": f"{type(exc).__name__}: {exc}"}
    )


def _run_ray(
    todo: Sequence[Cell], results: Path, jobs: int, demo_cache: Path, gym_packages: Sequence[str], progress: Progress
) -> list[dict[str, Any]]:
    try:
        from ray.util.multiprocessing import Pool
    except ImportError as exc:
        raise RuntimeError("backend='ray' needs Ray: pip install 'ray[default]' (and `ray start` on every machine)") from exc
    records = []
    with Pool(processes=jobs) as pool:
        args = [(cell.to_dict(), str(results), str(demo_cache), tuple(gym_packages)) for cell in todo]
        for cell, record in zip(todo, pool.starmap(_work, args), strict=True):
            # the workers may not share this folder: the driver keeps its own copy of every result
            if load_result(result_path(results, cell)) is None:
                atomic_write_json(result_path(results, cell), record)
            records.append(record)
            progress.finished(cell.name, record)
    return records


def status(cells: Sequence[Cell], results: Path) -> dict[str, list[str]]:
    """Which cells are done, claimed by a runner, failed, or still to do."""
    out: dict[str, list[str]] = {"done": [], "running": [], "failed": [], "todo": []}
    for cell in cells:
        if is_done(results, cell):
            out["done"].append(cell.name)
        elif (results / "claims" / f"{cell.name}.claim").exists():
            out["running"].append(cell.name)
        elif (results / "failures" / f"{cell.name}.json").exists():
            out["failed"].append(cell.name)
        else:
            out["todo"].append(cell.name)
    return out


def cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
