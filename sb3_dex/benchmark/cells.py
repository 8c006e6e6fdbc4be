"""Benchmark cells (algorithm x task x seed x settings), the sweeps of the paper, and where results live.

A cell is the unit of work: it trains one model and writes one small JSON result file named after the cell, so a
sweep is resumable (finished cells are skipped) and can be spread over processes, sessions and machines that
share the results folder. Claim files (created atomically, with their owner in them) keep two runners from working on the
same cell at the same time.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from surgical_envs import DOMAINS, TASKS, task_ids

#: evaluation protocol of the paper: every 10k env steps, 20 deterministic episodes, success at the last step
EVAL_EVERY = 10_000
EVAL_EPISODES = 20

#: method name -> the name that result files and records use for it, where the two differ. The normalised pure-RL
#: baselines were recorded as ``ddpg``/``td3``/``sac`` before those names were left to SB3's own classes; the result
#: files committed under ``results/`` (``td3__NeedlePick-v0__...json``) and the report's labels keep these names
RESULT_NAMES: dict[str, str] = {"ddpg_norm": "ddpg", "td3_norm": "td3", "sac_norm": "sac"}
_METHOD_NAMES = {recorded: method for method, recorded in RESULT_NAMES.items()}


@dataclass(frozen=True)
class Cell:
    """One training run of the benchmark.

    :param algo: method name (a key of ``sb3_dex.baselines.PRESETS``); the name a result file records for it
        (:data:`RESULT_NAMES`) is read as that method
    :param task: gymnasium id
    :param seed: seed of the model, the training env and the demonstrations
    :param steps: env steps of training
    :param n_demos: demonstration episodes (for methods that use them)
    :param eval_every: env steps between evaluations
    :param eval_episodes: deterministic evaluation episodes per evaluation
    :param overrides: constructor arguments that override the preset (e.g. ``{"alpha": 1.0}``)
    """

    algo: str
    task: str
    seed: int
    steps: int = 100_000
    n_demos: int = 100
    eval_every: int = EVAL_EVERY
    eval_episodes: int = EVAL_EPISODES
    overrides: tuple[tuple[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        # frozen: the recorded name of a method (read from a result file) becomes the method's own name
        object.__setattr__(self, "algo", _METHOD_NAMES.get(self.algo, self.algo))

    def __hash__(self) -> int:
        # the overrides may hold dicts (e.g. bc_kwargs), so the fields are hashed through their text
        return hash((self.name, self.overrides_text))

    @property
    def overrides_text(self) -> str:
        """The overrides as canonical JSON (hashable, whatever their values)."""
        return json.dumps(dict(self.overrides), sort_keys=True)

    @property
    def recorded_algo(self) -> str:
        """The method's name in result file names and records (:data:`RESULT_NAMES`)."""
        return RESULT_NAMES.get(self.algo, self.algo)

    @property
    def name(self) -> str:
        """A file-name-safe identifier, unique per configuration."""
        base = f"{self.recorded_algo}__{self.task}__seed{self.seed}__{self.steps}steps__{self.n_demos}demos"
        if self.eval_every != EVAL_EVERY or self.eval_episodes != EVAL_EPISODES:
            base += f"__eval{self.eval_every}x{self.eval_episodes}"
        if self.overrides:
            readable = "_".join(f"{k}{v}" for k, v in self.overrides)[:40]
            base += f"__{readable}_{hashlib.sha256(self.overrides_text.encode()).hexdigest()[:6]}"
        return "".join(c if c.isalnum() or c in "-_." else "_" for c in base)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["algo"] = self.recorded_algo
        data["overrides"] = dict(self.overrides)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Cell:
        return cls(**{**data, "overrides": tuple(sorted(dict(data.get("overrides", {})).items()))})


def make_cells(
    algos: Iterable[str],
    tasks: Iterable[str],
    seeds: Iterable[int],
    steps: int = 100_000,
    n_demos: Sequence[int] = (100,),
    overrides: Sequence[dict[str, Any]] = ({},),
    eval_every: int = EVAL_EVERY,
    eval_episodes: int = EVAL_EPISODES,
) -> list[Cell]:
    """The cross product of the given axes, in a stable order (seed-major, so early results cover every task)."""
    return [
        Cell(algo, task, seed, steps, demos, eval_every, eval_episodes, tuple(sorted(override.items())))
        for seed in seeds
        for demos in n_demos
        for override in overrides
        for task in tasks
        for algo in algos
    ]


# ------------------------------------------------------------------------------------------------ the sweeps
PSM = task_ids("psm")
BIPSM = task_ids("bipsm")
ECM = task_ids("ecm")
TASK_GROUPS = {"psm": PSM, "bipsm": BIPSM, "ecm": ECM, "all": ECM + PSM + BIPSM}
DOMAIN_OF = {env_id: DOMAINS[info.domain] for env_id, info in TASKS.items()}

CORE = ["dex", "ddpgbc", "td3_norm"]
OTHERS = ["ddpg_norm", "sac_norm", "bc", "vinn", "col", "sqil", "awac", "amp", "dex_ac", "dex_ra", "dex_bc"]

#: ProDEX's defaults with the advantage weighting at λ = 1 and DEX's wider clip of the critic target, [-500, 0]: the
#: first setting that placed the block on BiPegTransfer (docs/prodex.md), kept to compare the defaults against
PRODEX_AWR = {"advantage_temperature": 1.0, "target_clip": [-500.0, 0.0]}

#: named sweeps (``--preset``): (algos, tasks, seeds, extra make_cells keyword arguments)
SWEEPS: dict[str, tuple[list[str], list[str], list[int], dict[str, Any]]] = {
    # Table I, in the order the results are published: (a), (b), (c), (d)
    "shard-a": (CORE, PSM + BIPSM, [0, 1, 2], {}),
    "shard-b": (CORE, ECM, [0, 1, 2], {}),
    "shard-c": (OTHERS, ECM + PSM + BIPSM, [0, 1, 2], {}),
    "shard-d": (CORE + OTHERS, ECM + PSM + BIPSM, [3, 4], {}),
    # Table II (the number of demonstrations) and Fig. 4 (the guidance weight and the number of neighbours): the
    # paper's own value (100 demos, α = 5, k = 5) is DEX's Table I run of shards (a) and (b), which the report reads
    # into both, so these presets do not train it again
    "table2": (["dex"], ECM + PSM + BIPSM, [0, 1, 2], {"n_demos": (10, 25, 50, 75)}),
    "alpha": (["dex"], PSM + BIPSM, [0, 1, 2], {"overrides": [{"alpha": a} for a in (0.0, 1.0, 10.0, 20.0)]}),
    "k": (["dex"], PSM + BIPSM, [0, 1, 2], {"overrides": [{"k": k} for k in (1, 3, 7, 9)]}),
    # sb3-dex's own method (docs/prodex.md), the bimanual tasks first
    "prodex": (["prodex"], BIPSM + PSM + ECM, [0, 1, 2], {}),
    "prodex-awr": (["prodex"], BIPSM + PSM + ECM, [0, 1, 2], {"overrides": [PRODEX_AWR]}),
}


def preset_cells(name: str, steps: int = 100_000) -> list[Cell]:
    """The cells of the named sweep (a key of :data:`SWEEPS`)."""
    if name not in SWEEPS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(SWEEPS)}")
    algos, tasks, seeds, extra = SWEEPS[name]
    return make_cells(algos, tasks, seeds, steps=steps, **extra)


def preset_of(algo: str, overrides: dict[str, Any]) -> str | None:
    """The named sweep that runs ``algo`` with exactly these constructor arguments and no others, if there is one
    (e.g. ``prodex-awr``); the report names a setting by it."""
    for name, (algos, _, _, extra) in SWEEPS.items():
        if algo in algos and list(extra.get("overrides", [{}])) == [overrides] and overrides:
            return name
    return None


def parse_tasks(text: str) -> list[str]:
    """``psm``, ``bipsm``, ``ecm``, ``all`` or comma-separated ids (groups may be mixed in)."""
    tasks: list[str] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        tasks.extend(TASK_GROUPS.get(part.lower(), [part]))
    return list(dict.fromkeys(tasks))


def parse_seeds(text: str) -> list[int]:
    """``0-4`` or ``0,2,5`` or a mix."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        if "-" in part:
            low, high = (int(x) for x in part.split("-", 1))
            seeds.extend(range(low, high + 1))
        else:
            seeds.append(int(part))
    return list(dict.fromkeys(seeds))


# -------------------------------------------------------------------------------------------- results on disk
def result_path(results: Path, cell: Cell) -> Path:
    return results / f"{cell.name}.json"


def load_result(path: Path) -> dict[str, Any] | None:
    """A finished cell's record, or None if the file is missing or not a complete record."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and "score" in record and "cell" in record else None


def is_done(results: Path, cell: Cell) -> bool:
    return load_result(result_path(results, cell)) is not None


class Claim:
    """An exclusive claim on a cell, as a file ``<results>/claims/<cell>.claim`` holding its owner ``host:pid``.

    The claim is a hard link of a draft that already holds the owner: the link appears atomically and fails if the
    claim exists, so a runner killed while claiming never leaves an empty claim that no runner could tell from a live
    one. Works across machines that share the folder. A claim whose heartbeat is older than ``stale_after`` seconds
    (its runner died) may be taken over.

    :param results: the results folder
    :param cell: the claimed cell
    :param stale_after: seconds without heartbeat after which a claim counts as abandoned
    """

    def __init__(self, results: Path, cell: Cell, stale_after: float = 3600.0):
        self.path = results / "claims" / f"{cell.name}.claim"
        self.stale_after = stale_after
        self.owner = f"{socket.gethostname()}:{os.getpid()}"

    def acquire(self) -> bool:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._remove_dead_drafts()
        draft = self.path.with_name(f".{self.path.name}.{os.getpid()}")
        draft.write_text(self.owner)
        try:
            for _ in range(2):
                try:
                    os.link(draft, self.path)
                except FileExistsError:
                    if not self._stale():
                        return False
                    self._remove()
                    continue
                return True
            return False
        finally:
            draft.unlink()

    def heartbeat(self) -> None:
        if self.path.exists():
            os.utime(self.path)

    def clear_if_stale(self) -> None:
        """Remove a claim its runner left behind (e.g. killed right after the cell's result was written)."""
        if self.path.exists() and self._stale():
            self._remove()

    def release(self) -> None:
        if self._owned():
            self._remove()

    def _stale(self) -> bool:
        try:
            owner = self.path.read_text()
            age = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return True
        return _dead_here(owner) or age > self.stale_after

    def _remove_dead_drafts(self) -> None:
        """Drafts are named by their writer's pid and hold its owner; one is left only by a runner killed between
        writing and linking it, and only a runner on the same host can tell that its writer is gone."""
        for draft in self.path.parent.glob(f".{self.path.name}.*"):
            try:
                if _dead_here(draft.read_text()):
                    draft.unlink()
            except FileNotFoundError:
                pass

    def _owned(self) -> bool:
        try:
            return self.path.read_text() == self.owner
        except OSError:
            return False

    def _remove(self) -> None:
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


def _dead_here(owner: str) -> bool:
    """Whether ``owner`` (``host:pid``) names a process of this host that no longer exists."""
    host, _, pid = owner.partition(":")
    return host == socket.gethostname() and pid.isdigit() and not _alive(int(pid))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
