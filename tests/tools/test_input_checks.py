"""Every input is checked at the door: constructor arguments, command lines and files give one clear error (or exit
status) before any work starts, and what the project writes is written atomically with the umask's permissions."""

from __future__ import annotations

import inspect
import io
import json
import logging
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import TD3

from sb3_dex import DEX
from sb3_dex.baselines import ALGORITHMS
from sb3_dex.benchmark import __main__ as benchmark_cli
from sb3_dex.benchmark import preset_cells
from sb3_dex.common.checks import check_int, check_real
from sb3_dex.demos import (
    DemoEnvMismatchError,
    DemoError,
    DemoFileAccessError,
    DemoFileCorruptError,
    DemoFormatError,
    Demonstrations,
    Episode,
    NoExpertError,
    UntrustedDemoFileError,
    cache_path,
    cached_demonstrations,
    collect_demonstrations,
)
from sb3_dex.demos import __main__ as demos_cli
from sb3_dex.demos.collect import CollectionError
from sb3_dex.export.cli import main as export_main
from sb3_dex.fileio import atomic_write, atomic_write_json, remove_stale_temporaries

GOAL, BOX = "PointPickPlace-v0", "PointTrack-v0"


def _box_demos(n_episodes: int = 2, env_id: str | None = BOX) -> Demonstrations:
    """Small demos with PointTrack's layout (observation 4, action 2), made without an env."""
    rng = np.random.default_rng(0)
    episodes = [
        Episode(rng.uniform(-1, 1, (6, 4)), rng.uniform(-1, 1, (5, 2)), -np.ones(5), successes=np.zeros(5))
        for _ in range(n_episodes)
    ]
    return Demonstrations(episodes, {"env_id": env_id, "action_space": {"low": [-1.0, -1.0], "high": [1.0, 1.0]}})


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as npz:
        return {key: npz[key] for key in npz.files}


def _meta(path: Path) -> dict[str, Any]:
    return json.loads(str(_arrays(path)["meta"]))


def _rewrite(path: Path, **changes: Any) -> None:
    np.savez(path, **{**_arrays(path), **changes})


# ------------------------------------------------------------------------------------------------- the checkers
def test_checkers_name_the_argument_the_value_and_what_is_allowed():
    with pytest.raises(ValueError, match=r"^gamma must be a finite number in \[0, 1\), got 1.0$"):
        check_real("gamma", 1.0, 0.0, 1.0, high_open=True)
    with pytest.raises(ValueError, match=r"^batch_size must be an integer >= 1, got True$"):
        check_int("batch_size", True, minimum=1)
    assert check_int("gradient_steps", -1, minimum=1, also=(-1,)) == -1
    assert check_int("buffer_size", np.int64(5), minimum=1) == 5


# ------------------------------------------------------------------------------------------------ constructors
BAD_ARGUMENTS = [
    (dict(gamma=1.0), r"gamma must be a finite number in \[0, 1\), got 1.0"),
    (dict(gamma=2), r"gamma must be .*got 2.0"),
    (dict(tau=5), r"tau must be a finite number in \(0, 1\], got 5.0"),
    (dict(tau=0.0), r"tau must be .*got 0.0"),
    (dict(batch_size=0), r"batch_size must be an integer >= 1, got 0"),
    (dict(batch_size=-4), r"batch_size must be an integer >= 1, got -4"),
    (dict(buffer_size=0), r"buffer_size must be an integer >= 1, got 0"),
    (dict(learning_starts=-1), r"learning_starts must be an integer >= 0, got -1"),
    (dict(gradient_steps=0), r"gradient_steps must be an integer >= 1 \(or -1\), got 0"),
    (dict(train_freq=0), r"train_freq must be an integer >= 1, got 0"),
    (dict(train_freq=(1, "epoch")), r"train_freq\[1\] must be one of 'step', 'episode', got 'epoch'"),
    (dict(learning_rate=float("nan")), r"learning_rate must be a finite number > 0, got nan"),
    (dict(learning_rate=-1e-3), r"learning_rate must be a finite number > 0, got -0.001"),
    (dict(seed=-1), r"seed must be an integer in \[0, 4294967295\], got -1"),
    (dict(n_demos=0), r"n_demos must be an integer >= 1, got 0"),
    (dict(demo_seed=-2), r"demo_seed must be an integer in .*got -2"),
    (dict(target_clip=(1.0, 0.0)), r"target_clip must be 'auto', None or \(low, high\) with low < high"),
    (dict(target_clip="clip"), r"target_clip must be 'auto', None or \(low, high\)"),
    (dict(target_clip=(float("nan"), 0.0)), r"target_clip\[0\] must be a finite number, got nan"),
    (dict(policy_delay=0), r"policy_delay must be an integer >= 1, got 0"),
    (dict(demonstrations=5), r"demonstrations must be a demo file path, .* got int"),
]


@pytest.mark.parametrize(
    "kwargs, message", BAD_ARGUMENTS, ids=[f"{k}={v!r}" for kwargs, _ in BAD_ARGUMENTS for k, v in kwargs.items()]
)
def test_dex_refuses_bad_arguments_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DEX("MlpPolicy", gym.make(BOX), **kwargs)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_algorithm_checks_the_shared_hyperparameters(name):
    cls = ALGORITHMS[name]
    accepted = inspect.signature(cls.__init__).parameters
    for argument, value, message in [
        ("gamma", 1.0, "gamma must be"),
        ("batch_size", 0, "batch_size must be"),
        ("learning_rate", float("inf"), "learning_rate must be"),
        ("n_demos", 0, "n_demos must be"),
    ]:
        if argument in accepted:
            with pytest.raises(ValueError, match=message):
                cls("MlpPolicy", gym.make(BOX), **{argument: value})


def test_gamma_set_to_one_later_gives_no_clip_instead_of_a_division_by_zero():
    model = DEX("MlpPolicy", gym.make(BOX), demonstrations=_box_demos(), learning_starts=10)
    model.gamma = 1.0
    assert model._sparse_clip() is None


class _BoxWithoutExpert(gym.Env):
    observation_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, action):
        return np.zeros(4, np.float32), 0.0, False, True, {}


def test_box_env_without_expert_or_demos_is_refused_at_construction():
    with pytest.raises(NoExpertError, match=r"no scripted expert.*Pass them instead"):
        DEX("MlpPolicy", _BoxWithoutExpert())
    # with demonstrations it is fine
    DEX("MlpPolicy", _BoxWithoutExpert(), demonstrations=_box_demos(env_id=None))


# ------------------------------------------------------------------------------------------------------ writing
def test_atomic_writes_get_the_umask_permissions(tmp_path):
    previous = os.umask(0o002)
    try:
        atomic_write_json(tmp_path / "result.json", {"score": 1})
        _box_demos().save(tmp_path / "demos.npz")
        model = DEX("MlpPolicy", gym.make(BOX), demonstrations=_box_demos())
        model.save(tmp_path / "model")
    finally:
        os.umask(previous)
    for name in ("result.json", "demos.npz", "model.zip"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o664, name


def test_claim_files_get_the_umask_permissions(tmp_path):
    from sb3_dex.benchmark import Cell
    from sb3_dex.benchmark.cells import Claim

    claim = Claim(tmp_path, Cell("dex", BOX, 0))
    previous = os.umask(0o002)
    try:
        assert claim.acquire()
    finally:
        os.umask(previous)
    assert claim.path.stat().st_mode & 0o777 == 0o664


def test_a_save_that_fails_midway_leaves_the_previous_model(tmp_path, monkeypatch):
    import stable_baselines3.common.base_class as base_class

    model = DEX("MlpPolicy", gym.make(BOX), demonstrations=_box_demos())
    path = tmp_path / "model.zip"
    model.save(path)
    before = path.read_bytes()

    def killed(save_path: Any, **_: Any) -> None:
        save_path.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(base_class, "save_to_zip_file", killed)
    with pytest.raises(KeyboardInterrupt):
        model.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]
    monkeypatch.undo()
    model.save_replay_buffer(tmp_path / "buffer")
    assert (tmp_path / "buffer.pkl").is_file()


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    host = os.uname().nodename
    dead = tmp_path / f".out.json.999999999@{host}.abcd1234.tmp"
    alive = tmp_path / f".out.json.{os.getpid()}@{host}.abcd1234.tmp"
    elsewhere = tmp_path / ".out.json.1@another-host.abcd1234.tmp"
    other_file = tmp_path / f".out.json.bak.999999999@{host}.abcd1234.tmp"
    unnamed_old, unnamed_new = tmp_path / ".out.json.k3j4h5g6.tmp", tmp_path / ".out.json.q1w2e3r4.tmp"
    for path in (dead, alive, elsewhere, other_file, unnamed_old, unnamed_new):
        path.write_text("partial")
    two_days_ago = time.time() - 2 * 86_400
    os.utime(unnamed_old, (two_days_ago, two_days_ago))
    assert sorted(remove_stale_temporaries(tmp_path / "out.json")) == sorted([dead, unnamed_old])
    with atomic_write(tmp_path / "out.json", "w") as handle:
        handle.write("{}")
    kept = ["out.json", alive.name, elsewhere.name, other_file.name, unnamed_new.name]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)


# ------------------------------------------------------------------------------------------------------ reading
def test_meta_that_is_not_an_object_is_a_format_error(tmp_path):
    path = tmp_path / "demos.npz"
    for meta in ("[1, 2]", "3", "not json"):
        _box_demos().save(path)
        _rewrite(path, meta=np.array(meta))
        with pytest.raises(DemoFormatError, match=r"'meta' (must be a JSON object|is not valid JSON).*Collect them again"):
            Demonstrations.load(path)


def test_metadata_bounds_of_the_wrong_length_are_refused_at_load(tmp_path):
    path = tmp_path / "demos.npz"
    demos = _box_demos()
    demos.metadata["action_space"] = {"low": [-1.0], "high": [1.0]}
    demos.save(path)
    with pytest.raises(DemoFormatError, match=r"action_space.low in the metadata has 1 entries, the actions have shape \(2,"):
        Demonstrations.load(path)
    env = gym.make(BOX)
    with pytest.raises(DemoError, match="the metadata does not describe these demos"):
        demos.check_spaces(env.observation_space, env.action_space)


def test_nan_in_terminations_or_successes_is_refused(tmp_path):
    path = tmp_path / "demos.npz"
    _box_demos().save(path)
    terminations = np.zeros(10)
    terminations[3] = np.nan
    _rewrite(path, terminations=terminations)
    with pytest.raises(DemoFormatError, match="'terminations' must be a bool array"):
        Demonstrations.load(path)
    _box_demos().save(path)
    successes = np.zeros(10, np.float32)
    successes[7] = np.nan
    _rewrite(path, successes=successes)
    with pytest.raises(DemoFormatError, match="successes at step 2 hold NaN"):
        Demonstrations.load(path)
    with pytest.raises(DemoError, match="terminations must be flags"):
        Episode(np.zeros((3, 4)), np.zeros((2, 2)), np.zeros(2), terminations=np.array([0.0, np.nan]))


def test_a_folder_and_an_unreadable_file_say_what_they_are(tmp_path, monkeypatch):
    with pytest.raises(DemoFileAccessError, match="is a folder, not a demo file"):
        Demonstrations.load(tmp_path)
    with pytest.raises(DemoFileAccessError, match="demo file not found"):
        Demonstrations.load(tmp_path / "missing.npz")
    path = tmp_path / "demos.npz"
    _box_demos().save(path)
    real_open = open

    def no_permission(file: Any, *args: Any, **kwargs: Any) -> Any:
        if os.fspath(file) == str(path):
            raise PermissionError(13, "Permission denied")
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr("builtins.open", no_permission)
    with pytest.raises(DemoFileAccessError, match=r"Permission denied.*check its permissions"):
        Demonstrations.load(path)


def test_pickled_entries_need_trust_and_single_arrays_are_not_archives(tmp_path):
    obs = np.empty((1, 2), dtype=object)
    obs[0, 0] = obs[0, 1] = np.zeros(3)
    np.savez(tmp_path / "surrol.npz", acs=np.zeros((1, 1, 2)), obs=obs)
    with pytest.raises(UntrustedDemoFileError, match="--trusted"):
        Demonstrations.load(tmp_path / "surrol.npz")
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(DemoFormatError, match="single array"):
        Demonstrations.load(tmp_path / "array.npy")


def test_the_demo_cache_heals_a_damaged_entry(tmp_path, caplog):
    demos, path, collected = cached_demonstrations(BOX, 1, seed=3, cache_dir=tmp_path, progress_bar=False)
    assert collected and path == cache_path(BOX, 1, seed=3, cache_dir=tmp_path)
    data = path.read_bytes()
    # damage inside the compressed arrays: zlib's error, which the cache used to let through
    path.write_bytes(data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:])
    with caplog.at_level(logging.WARNING, logger="sb3_dex.demos"):
        again, _, recollected = cached_demonstrations(BOX, 1, seed=3, cache_dir=tmp_path, progress_bar=False)
    assert recollected and "is damaged" in caplog.text and "collecting the demonstrations again" in caplog.text
    np.testing.assert_array_equal(again[0].actions, demos[0].actions)
    assert Demonstrations.load(path).n_transitions == demos.n_transitions


def test_demos_of_another_env_are_refused_unless_allowed(tmp_path):
    env = gym.make(BOX)
    demos = _box_demos(env_id="NeedleReach-v0")
    with pytest.raises(DemoEnvMismatchError, match=r"recorded on NeedleReach-v0, the env is PointTrack-v0.*any_env=True"):
        demos.check_spaces(env.observation_space, env.action_space, env_id=BOX)
    model = DEX("MlpPolicy", gym.make(BOX), demonstrations=demos)
    with pytest.raises(DemoEnvMismatchError, match="convert --env-id PointTrack-v0"):
        model.add_demonstrations(demos)
    demos.save(tmp_path / "reach.npz")
    model.add_demonstrations(Demonstrations.load(tmp_path / "reach.npz", any_env=True))
    assert model.replay_buffer.n_demo_transitions == demos.n_transitions
    # the same task in another namespace is the same task
    _box_demos(env_id=f"SurRoL/{BOX}").check_spaces(env.observation_space, env.action_space, env_id=BOX)


DOCUMENTED_DAMAGE = {DemoFileCorruptError, DemoFormatError}


def _damaged(data: bytes, arrays: dict[str, np.ndarray], rng: np.random.Generator) -> bytes:
    kind = rng.integers(3)
    if kind == 0:
        return data[: rng.integers(len(data))]
    if kind == 1:
        flipped = bytearray(data)
        for position in rng.integers(len(data), size=rng.integers(1, 6)):
            flipped[position] ^= 1 << int(rng.integers(8))
        return bytes(flipped)
    name = str(rng.choice(sorted(arrays)))
    original = arrays[name] if arrays[name].dtype.kind != "U" else np.zeros(2)
    wrong = [
        lambda: arrays[name].astype(str),
        lambda: arrays[name].astype(object),
        lambda: original.astype(np.complex64),
        lambda: original.astype(np.float64) * np.nan,
        lambda: np.zeros((1,) * int(rng.integers(0, 3))),
    ][rng.integers(5)]()
    buffer = io.BytesIO()
    np.savez(buffer, **{**arrays, name: wrong})
    return buffer.getvalue()


def test_randomly_damaged_demo_files_raise_only_the_documented_errors(tmp_path):
    path = tmp_path / "demos.npz"
    _box_demos().save(path)
    data, arrays = path.read_bytes(), _arrays(path)
    rng = np.random.default_rng(2026)
    seen: set[type] = set()
    for _ in range(400):
        path.write_bytes(_damaged(data, arrays, rng))
        try:
            Demonstrations.load(path)
        except Exception as exc:
            assert type(exc) in DOCUMENTED_DAMAGE, f"{type(exc).__name__}: {exc}"
            seen.add(type(exc))
    assert seen == DOCUMENTED_DAMAGE


# ---------------------------------------------------------------------------------------------- the demos CLI
def test_demos_cli_checks_before_collecting(tmp_path, monkeypatch, capsys):
    def must_not_run(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("collected although the arguments were wrong")

    monkeypatch.setattr(demos_cli, "collect_demonstrations", must_not_run)
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert demos_cli.main(["collect", "--env", BOX, "-n", "2", "-o", str(blocker / "demos.npz")]) == 2
    assert "cannot write to the folder" in capsys.readouterr().err
    assert demos_cli.main(["collect", "--env", "NoSuchTask-v0", "-o", str(tmp_path / "d.npz")]) == 2
    assert "--env must be a registered gymnasium id, got 'NoSuchTask-v0'" in capsys.readouterr().err
    assert demos_cli.main(["collect", "--env", BOX, "-o", str(tmp_path / "d.npz"), "--env-kwargs", '{"bogus": 1}']) == 2
    assert 'error: --env-kwargs {"bogus": 1} are not arguments of PointTrack-v0' in capsys.readouterr().err
    for bad in (["-n", "0"], ["--seed", "-1"], ["--env-kwargs", "[1]"]):
        with pytest.raises(SystemExit) as exit_:
            demos_cli.main(["collect", "--env", BOX, "-o", str(tmp_path / "d.npz"), *bad])
        assert exit_.value.code == 2


def test_demos_cli_exit_status_1_is_a_failed_collection(tmp_path, monkeypatch, capsys):
    def failing(*args: Any, **kwargs: Any) -> None:
        raise CollectionError("the scripted expert of PointTrack-v0 succeeded in only 0 of 20 episodes")

    monkeypatch.setattr(demos_cli, "collect_demonstrations", failing)
    assert demos_cli.main(["collect", "--env", BOX, "-n", "2", "-o", str(tmp_path / "d.npz")]) == 1
    assert "succeeded in only" in capsys.readouterr().err
    assert not (tmp_path / "d.npz").exists()


# --------------------------------------------------------------------------------------------- the export CLI
@pytest.fixture(scope="module")
def saved_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("export")
    model = DEX("MultiInputPolicy", gym.make(GOAL), demonstrations=collect_demonstrations(GOAL, 1, progress_bar=False))
    model.save(folder / "model.zip")
    TD3("MultiInputPolicy", gym.make(GOAL)).save(folder / "td3.zip")
    return folder


def test_export_cli_usage_errors_exit_2_before_anything_is_written(saved_model, tmp_path, capsys):
    model = str(saved_model / "model.zip")
    out = tmp_path / "policy.pt"
    (tmp_path / "notes.zip").write_text("not a model")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as archive:
        archive.writestr("readme.txt", "a zip, but not a model")
    blocker = tmp_path / "file"
    blocker.write_text("")
    cases = [
        ([str(tmp_path / "notes.zip"), "-o", str(out)], "is not a model saved with model.save()"),
        ([str(tmp_path / "other.zip"), "-o", str(out)], "is not a model saved with model.save()"),
        ([model, "-o", str(blocker / "policy.pt")], "cannot write to the folder"),
        ([model, "-o", str(out), "--check", "--env", BOX], "--env PointTrack-v0 does not fit the model"),
        ([model, "-o", str(out), "--check", "--env", "NoSuchTask-v0"], "must be a registered gymnasium id"),
        ([str(saved_model / "td3.zip"), "-o", str(out)], "--algo stable_baselines3:TD3"),
    ]
    for argv, message in cases:
        assert export_main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
        assert not out.exists(), argv
    for bad in (["--n-observations", "0"], ["--atol", "-1"], ["--atol", "nan"]):
        with pytest.raises(SystemExit) as exit_:
            export_main([model, "-o", str(out), *bad])
        assert exit_.value.code == 2
    assert export_main([str(saved_model / "td3.zip"), "-o", str(out), "--algo", "stable_baselines3:TD3"]) == 0


# ------------------------------------------------------------------------------------------ the benchmark CLI
SWEEP = ["run", "--algos", "dex", "--tasks", BOX, "--seeds", "0", "--steps", "100", "--gym-packages", "toy_envs"]


def _option(argv: list[str], option: str, value: str) -> list[str]:
    if option in argv:
        argv = list(argv)
        argv[argv.index(option) + 1] = value
        return argv
    return [*argv, option, value]


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--eval-every", "0", "argument --eval-every: must be an integer >= 1, got 0"),
        ("--eval-every", "-10", "argument --eval-every: must be an integer >= 1, got -10"),
        ("--jobs", "0", "argument --jobs: must be an integer >= 1, got 0"),
        ("--seeds", "-1", "--seeds must be seeds >= 0"),
        ("--algos", "dex,no_such_algo", "--algos: unknown algorithm no_such_algo"),
        ("--tasks", "NoSuchTask-v0", "--tasks must be a registered gymnasium id, got 'NoSuchTask-v0'"),
        ("--n-demos", "0", "--n-demos must be an integer >= 1, got 0"),
        ("--set", "no_such_argument=1", "--set no_such_argument: not an argument of dex"),
    ],
)
def test_benchmark_cli_refuses_bad_arguments_before_workers_start(tmp_path, monkeypatch, capsys, option, value, message):
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda *a, **k: pytest.fail("workers started"))
    with pytest.raises(SystemExit) as exit_:
        benchmark_cli.main([*_option(SWEEP, option, value), "--results", str(tmp_path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "preset, extra, message",
    [
        ("table2", ["--n-demos", "10"], "--n-demos cannot be combined with --preset: table2 sets the demo counts itself"),
        ("shard-a", ["--set", "k=3"], "--set k: not an argument of ddpgbc"),
    ],
)
def test_benchmark_cli_refuses_demo_counts_beside_a_preset_and_set_values_unknown_to_its_methods(
    tmp_path, monkeypatch, capsys, preset, extra, message
):
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda *a, **k: pytest.fail("workers started"))
    with pytest.raises(SystemExit) as exit_:
        benchmark_cli.main(["run", "--preset", preset, *extra, "--results", str(tmp_path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_benchmark_cli_lays_set_and_evaluation_options_over_a_preset(tmp_path, monkeypatch):
    """Each selected cell of the preset keeps its own settings and takes the options on top, none silently dropped."""
    ran: list = []
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda cells, results, **kwargs: ran.extend(cells) or [])
    argv = ["run", "--preset", "prodex-awr", "--tasks", "GauzeRetrieve-v0", "--seeds", "0", "--results", str(tmp_path)]
    extra = ["--set", 'policy_kwargs={"n_critics": 1}', "--set", "advantage_temperature=2.0", "--eval-episodes", "5"]
    assert benchmark_cli.main([*argv, *extra]) == 0
    (preset,) = [c for c in preset_cells("prodex-awr") if c.task == "GauzeRetrieve-v0" and c.seed == 0]
    (cell,) = ran
    settings = dict(preset.overrides) | {"policy_kwargs": {"n_critics": 1}, "advantage_temperature": 2.0}
    assert dict(cell.overrides) == settings and cell.eval_episodes == 5 and cell.eval_every == preset.eval_every
    ran.clear()
    assert (
        benchmark_cli.main(
            [
                "run",
                "--preset",
                "alpha",
                "--tasks",
                "NeedlePick-v0",
                "--seeds",
                "0",
                "--set",
                "alpha=1.0",
                "--results",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert [dict(c.overrides) for c in ran] == [{"alpha": 1.0}]


def test_a_preset_of_a_setting_runs_the_cells_its_set_options_ran(tmp_path, monkeypatch):
    """``--preset prodex`` runs ProDEX's defaults (cells that name no overrides, as ``--algos prodex`` does), and
    ``--preset prodex-awr`` the setting that ``--set`` options on the defaults give: the same cells, so either resumes
    and reads the published results instead of training them again."""
    ran: list = []
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda cells, results, **kwargs: ran.extend(cells) or [])
    select = ["--tasks", "all", "--seeds", "0-2", "--results", str(tmp_path)]

    def names(*options: str) -> list[str]:
        ran.clear()
        assert benchmark_cli.main(["run", *options, *select]) == 0
        return sorted(c.name for c in ran)

    defaults = names("--preset", "prodex")
    assert defaults == names("--algos", "prodex") and len(defaults) == 30
    assert all(name.endswith("__100demos") for name in defaults)
    awr = ["--set", "advantage_temperature=1.0", "--set", "target_clip=[-500.0, 0.0]"]
    assert names("--preset", "prodex-awr") == names("--algos", "prodex", *awr)
    assert all(cell.name.endswith("_b927d1") for cell in ran)


def test_benchmark_cli_refuses_an_unwritable_results_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda *a, **k: pytest.fail("workers started"))
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as exit_:
        benchmark_cli.main([*SWEEP, "--results", str(blocker / "results")])
    assert exit_.value.code == 2
    assert "cannot write to the folder" in capsys.readouterr().err


def test_benchmark_cli_exits_1_when_cells_failed(tmp_path, monkeypatch):
    def sweep(cells: list, results: Path, **kwargs: Any) -> list:
        for cell in cells:
            atomic_write_json(results / "failures" / f"{cell.name}.json", {"error": "ValueError: alpha must be >= 0"})
        return []

    monkeypatch.setattr(benchmark_cli, "run_sweep", sweep)
    assert benchmark_cli.main([*SWEEP, "--results", str(tmp_path)]) == 1
    monkeypatch.setattr(benchmark_cli, "run_sweep", lambda *a, **k: [])
    for failure in (tmp_path / "failures").iterdir():
        failure.unlink()
    assert benchmark_cli.main([*SWEEP, "--results", str(tmp_path)]) == 0


def test_benchmark_run_where_every_cell_fails_exits_1(tmp_path):
    """A cell that fails in its worker (here: a constructor argument only the model checks) is recorded, the sweep
    says so, and the exit status is 1, not the 0 of a finished sweep."""
    tests = Path(__file__).parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])}
    command = [
        sys.executable,
        "-m",
        "sb3_dex.benchmark",
        *SWEEP,
        "--set",
        "gamma=1.0",
        "--results",
        str(tmp_path),
        "--jobs",
        "1",
    ]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, check=False)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "FAILED dex__PointTrack-v0" in done.stdout and "gamma must be a finite number in [0, 1)" in done.stdout
    assert "1 cells failed" in done.stdout and "Traceback" not in done.stdout + done.stderr
    assert len(list((tmp_path / "failures").glob("*.json"))) == 1


def test_benchmark_report_needs_result_files(tmp_path, capsys):
    for results in (tmp_path / "missing", tmp_path):
        with pytest.raises(SystemExit) as exit_:
            benchmark_cli.main(["report", "--results", str(results), "--out", str(tmp_path / "report" / "results")])
        assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "no such folder" in err and "no result files" in err


MODEL_SAVER = """
import sys
import gymnasium as gym
import toy_envs
from sb3_dex import DEX
from sb3_dex.demos import collect_demonstrations

demos = collect_demonstrations("PointTrack-v0", 1, progress_bar=False)
model = DEX("MlpPolicy", gym.make("PointTrack-v0"), demonstrations=demos)
model.save(sys.argv[1])
print("saved", flush=True)
while True:
    model.save(sys.argv[1])
"""


@pytest.mark.parametrize("trial", range(2))
def test_a_model_save_killed_midway_leaves_a_complete_model(tmp_path, trial):
    tests = Path(__file__).parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tests), os.environ.get("PYTHONPATH", "")])}
    path = tmp_path / "model.zip"
    saver = subprocess.Popen([sys.executable, "-c", MODEL_SAVER, str(path)], stdout=subprocess.PIPE, text=True, env=env)
    assert saver.stdout is not None and saver.stdout.readline() == "saved\n"
    time.sleep(np.random.default_rng(trial).uniform(0.0, 0.5))
    saver.kill()
    saver.wait()
    with zipfile.ZipFile(path) as archive:
        assert archive.testzip() is None and "data" in archive.namelist()
    assert DEX.load(path).observation_space.shape == (4,)
    # what a kill can leave is the hidden temporary file, which the next save removes
    DEX.load(path).save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]


def test_run_sweep_refuses_cells_that_would_never_end(tmp_path):
    from sb3_dex.benchmark import Cell
    from sb3_dex.benchmark.runner import run_sweep

    with pytest.raises(ValueError, match=r"eval_every of cell dex__PointTrack-v0.* must be an integer >= 1, got 0"):
        run_sweep([Cell("dex", BOX, 0, eval_every=0)], tmp_path)
    with pytest.raises(ValueError, match="jobs must be an integer >= 1, got 0"):
        run_sweep([Cell("dex", BOX, 0)], tmp_path, jobs=0)
    assert not list(tmp_path.iterdir())


def test_a_damaged_checkpoint_starts_the_cell_over(tmp_path, caplog):
    from sb3_dex.benchmark import Cell
    from sb3_dex.benchmark.train import run_cell

    cell = Cell(
        "dex",
        BOX,
        0,
        steps=60,
        n_demos=1,
        eval_every=60,
        eval_episodes=1,
        overrides=(("gradient_steps", 1), ("learning_starts", 30)),
    )
    partial = tmp_path / "partial" / cell.name
    partial.mkdir(parents=True)
    (partial / "progress.json").write_text('{"curve": [[30, 0.5]], "wall_')
    (partial / "model.zip").write_bytes(b"PK\x03\x04 truncated")
    with caplog.at_level(logging.WARNING, logger="sb3_dex.benchmark"):
        record = run_cell(cell, tmp_path, tmp_path / "demos")
    assert "the checkpoint in" in caplog.text and "starting the cell over" in caplog.text
    assert [point[0] for point in record["curve"]] == [60]
    assert not partial.exists()
