"""rl-zoo3 integration: the start-up hook, the packaged YAML files, the Optuna sampler/converter and objective, and
rl-zoo3's own commands run literally (``python -m rl_zoo3.train --algo dex ...``) from a wheel installed in a venv.

The surgical tasks are exercised through their ids only; the runs use the toy goal task PointPickPlace-v0.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import inspect
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from small_models import small_dex
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env

import surgical_envs
from sb3_dex import DEX
from sb3_dex.zoo import hyperparams_dir, register_all
from sb3_dex.zoo.__main__ import rewrite_record_video_call
from sb3_dex.zoo.callbacks import SuccessTrialEvalCallback
from sb3_dex.zoo.plugin import EXTENSIONS
from sb3_dex.zoo.tuning import TuningBase, convert_params, merge_tuned, sample_params, tuning

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
GOAL_TASKS = sorted(set(surgical_envs.TASKS) - {"ActiveTrack-v0"})
#: keys that rl-zoo3 consumes itself (the rest go to the algorithm's constructor)
ZOO_KEYS = {
    "n_timesteps",
    "n_envs",
    "normalize",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "frame_stack",
    "monitor_kwargs",
    "env_kwargs",
    "noise_type",
    "noise_std",
    "policy",
}
TOY_CONF = {
    "PointPickPlace-v0": {
        "n_timesteps": 300,
        "policy": "MultiInputPolicy",
        "n_demos": 2,
        "learning_starts": 50,
        "batch_size": 32,
        "demo_batch_size": 32,
        "train_freq": 25,
        "gradient_steps": 5,
        "buffer_size": 5000,
        "policy_kwargs": "dict(net_arch=[32, 32])",
        "replay_buffer_class": "DemoHerReplayBuffer",
        "replay_buffer_kwargs": "dict(n_sampled_goal=4, goal_selection_strategy='future')",
        "monitor_kwargs": "dict(info_keywords=('is_success',))",
    }
}
TUNE = ["-optimize", "--n-evaluations", "2", "--eval-episodes", "2", "--pruner", "median", "--no-optim-plots"]
RENDERING_TOY = """
import numpy as np
from gymnasium.envs.registration import register, registry
from toy_envs import PointPickPlace


class RenderedPointPickPlace(PointPickPlace):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode=None):
        super().__init__()
        self.render_mode = render_mode

    def render(self):
        image = np.zeros((32, 32, 3), dtype=np.uint8)
        for channel, point in enumerate((self.gripper, self.puck, self.goal)):
            u, v = np.clip((point + 1) * 16, 0, 31).astype(int)
            image[v, u, channel] = 255
        return image


del registry["PointPickPlace-v0"]
register("PointPickPlace-v0", entry_point=RenderedPointPickPlace, max_episode_steps=20)
"""


# ------------------------------------------------------------------------------------------------- helpers
def run(python: Path | str, *args: str, cwd: Path, env: dict[str, str], check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([str(python), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    if check:
        assert result.returncode == 0, f"{args} exited {result.returncode}\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}"
    return result


def zoo_args(conf: Path, *extra: str) -> list[str]:
    """rl-zoo3 train arguments for a short DEX run on the toy task."""
    toy = "--algo dex --env PointPickPlace-v0 --gym-packages toy_envs --num-threads 1".split()
    return [*toy, "--conf-file", str(conf), *extra]


def train_args(conf: Path, *extra: str) -> list[str]:
    return ["-m", "rl_zoo3.train", *zoo_args(conf, *extra)]


def demo_report(stderr: str) -> tuple[str, str]:
    """(how, cache file) from DEX's log line about the demonstrations it collected or loaded."""
    found = re.search(
        r"(collected|loaded cached) 2 episodes of the scripted expert of PointPickPlace-v0 \(seed \d+\): (\S+)", stderr
    )
    assert found, stderr[-3000:]
    return found.group(1), found.group(2)


def tune_in_parallel(python: Path, env: dict[str, str], cwd: Path, args: list[str], workers: int = 2) -> None:
    """Run ``workers`` tuning processes at once and wait for them (each must succeed)."""
    processes = [
        subprocess.Popen(
            [str(python), *args, "--verbose", "0"],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(workers)
    ]
    outputs = [process.communicate(timeout=300)[0] for process in processes]
    assert [process.returncode for process in processes] == [0] * workers, "\n".join(out[-3000:] for out in outputs)


def journal(path: Path) -> optuna.storages.JournalStorage:
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))


def run_folders(logs: Path) -> list[Path]:
    return sorted((logs / "dex").glob("PointPickPlace-v0_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))


def saved_config(run_folder: Path) -> dict:
    return dict(yaml.load((run_folder / "PointPickPlace-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader))


def _load_hook() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_sb3_dex_zoo_hook_under_test", ROOT / "_sb3_dex_zoo_hook.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("zoo")


@pytest.fixture(scope="module")
def wheel(workdir: Path) -> Path:
    """A wheel of the repository, built from a clean copy (a stale build/ folder cannot leak into it)."""
    source, env = workdir / "source", dict(os.environ)
    shutil.copytree(
        ROOT,
        source,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "venv", "build", "dist", "*.egg-info", "logs", "runs", "__pycache__", ".*_cache", ".cache"
        ),
    )
    setuptools_version = importlib.util.find_spec("setuptools") and __import__("setuptools").__version__
    # bdist_wheel is built into setuptools >= 70.1; older environments build in an isolated env with current tools
    recent = bool(setuptools_version) and tuple(int(p) for p in setuptools_version.split(".")[:2]) >= (70, 1)
    isolation = ["--no-build-isolation"] if recent else []
    wheel_dir = workdir / "dist"
    build = ["-m", "pip", "wheel", "--no-deps", "-q", *isolation, "-w", str(wheel_dir), str(source)]
    run(sys.executable, *build, cwd=workdir, env=env)
    (built,) = wheel_dir.glob("sb3_dex-*.whl")
    return built


@pytest.fixture(scope="module")
def zoo_python(workdir: Path, wheel: Path) -> Path:
    """The interpreter of a fresh venv with the wheel installed (non-editable) and the test environment's packages."""
    # without the caller's PYTHONPATH: a source tree on it (with build metadata) would make pip skip the install
    venv, env = workdir / "venv", {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run(sys.executable, "-m", "venv", "--without-pip", str(venv), cwd=workdir, env=env)
    python = venv / "bin" / "python"
    where = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    purelib = Path(run(python, "-c", where, cwd=workdir, env=env).stdout.strip())
    # installed before the parent environment becomes visible: pip would otherwise find an sb3-dex installed there
    # (as on CI) and skip the wheel
    run(sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel), cwd=workdir, env=env)
    # the venv sees this environment's packages (rl-zoo3, torch, ...) after its own site-packages
    (purelib / "_test_parent_env.pth").write_text(f"import site; site.addsitedir({sysconfig.get_paths()['purelib']!r})\n")
    return python


@pytest.fixture(scope="module")
def zoo_env(workdir: Path) -> dict[str, str]:
    """Subprocess environment: the installed package (not the source tree), the toy tasks, a private demo cache."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SB3_DEX_ZOO_HOOK")}
    env.update(PYTHONPATH=str(TESTS), SB3_DEX_CACHE_DIR=str(workdir / "demo_cache"), MPLBACKEND="Agg", PYTHONNOUSERSITE="1")
    return env


@pytest.fixture(scope="module")
def toy_conf(workdir: Path) -> Path:
    path = workdir / "toy.yml"
    path.write_text(yaml.safe_dump(TOY_CONF))
    return path


@pytest.fixture(scope="module")
def trained(
    workdir: Path, zoo_python: Path, zoo_env: dict[str, str], toy_conf: Path
) -> tuple[Path, subprocess.CompletedProcess]:
    """``python -m rl_zoo3.train --algo dex`` (literally), a few hundred steps with one evaluation."""
    cwd = workdir / "train"
    cwd.mkdir()
    arguments = train_args(toy_conf, "--eval-freq", "150", "--eval-episodes", "2", "-params", "alpha:2.5")
    result = run(zoo_python, *arguments, cwd=cwd, env=zoo_env)
    return cwd, result


# ------------------------------------------------------------------------------- the start-up hook, in-process
@pytest.fixture
def hook(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    """The hook module, watching a stand-in target module `fake_zoo_target` (sys.meta_path restored afterwards)."""
    module = _load_hook()
    (tmp_path / "fake_zoo_target.py").write_text("VALUE = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "meta_path", list(sys.meta_path))
    monkeypatch.setattr(module, "TARGETS", ("fake_zoo_target",))
    monkeypatch.delitem(sys.modules, "fake_zoo_target", raising=False)
    monkeypatch.delenv("SB3_DEX_ZOO_HOOK", raising=False)
    yield module
    sys.modules.pop("fake_zoo_target", None)


def test_hook_targets_are_the_plugins_extensions():
    assert tuple(EXTENSIONS) == _load_hook().TARGETS


def test_hook_extends_a_target_after_it_runs_and_leaves_its_loader(hook, monkeypatch):
    seen = []
    monkeypatch.setitem(EXTENSIONS, "fake_zoo_target", lambda module: seen.append(module.VALUE))
    hook.install()
    hook.install()
    assert sum(isinstance(finder, hook.ZooFinder) for finder in sys.meta_path) == 1
    import fake_zoo_target

    assert seen == [1]
    assert type(fake_zoo_target.__loader__).__name__ == "SourceFileLoader"
    assert fake_zoo_target.__spec__.loader is fake_zoo_target.__loader__
    import json  # noqa: F401  (a module that is not a target is left to the normal machinery)

    assert seen == [1]


def test_hook_reports_a_failing_extension_and_the_import_succeeds(hook, monkeypatch, capsys):
    def broken(module: ModuleType) -> None:
        raise RuntimeError("boom")

    monkeypatch.setitem(EXTENSIONS, "fake_zoo_target", broken)
    hook.install()
    import fake_zoo_target

    assert fake_zoo_target.VALUE == 1
    assert "sb3-dex: could not extend fake_zoo_target (RuntimeError: boom)" in capsys.readouterr().err


def test_hook_can_be_switched_off(hook, monkeypatch):
    monkeypatch.setenv("SB3_DEX_ZOO_HOOK", "0")
    hook.install()
    assert not any(isinstance(finder, hook.ZooFinder) for finder in sys.meta_path)


# ------------------------------------------------------------------------------------- hyperparameter files
def _entries(algo: str) -> dict:
    return yaml.safe_load((hyperparams_dir() / f"{algo}.yml").read_text())


def _accepted(algorithm: type) -> set[str]:
    return set(inspect.signature(algorithm.__init__).parameters) - {"self", "env"}


def test_dex_yml_has_the_papers_settings_for_the_ten_tasks():
    entries = _entries("dex")
    assert set(entries) == set(surgical_envs.TASKS)
    for env_id, entry in entries.items():
        assert set(entry) <= ZOO_KEYS | _accepted(DEX), env_id
        assert (entry["n_timesteps"], entry["n_demos"], entry["alpha"], entry["k"]) == (100_000, 100, 5.0, 5), env_id
        assert "normalize" not in entry, env_id
    for env_id in GOAL_TASKS:
        entry = entries[env_id]
        assert entry["policy"] == "MultiInputPolicy"
        assert entry["replay_buffer_class"] == "DemoHerReplayBuffer"
        assert eval(entry["replay_buffer_kwargs"]) == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
        assert eval(entry["monitor_kwargs"]) == {"info_keywords": ("is_success",)}
    active = entries["ActiveTrack-v0"]
    assert active["policy"] == "MlpPolicy" and active["replay_buffer_class"] == "DemoReplayBuffer"
    assert "replay_buffer_kwargs" not in active and "monitor_kwargs" not in active


@pytest.mark.parametrize(
    ("algo", "algorithm", "learning_rate"), [("ddpg", DDPG, 1e-3), ("td3", TD3, 1e-3), ("sac", SAC, 1e-4)]
)
def test_baseline_ymls_have_the_references_pure_rl_settings(algo, algorithm, learning_rate):
    entries = _entries(algo)
    assert set(entries) == set(surgical_envs.TASKS)
    for env_id, entry in entries.items():
        assert set(entry) <= ZOO_KEYS | _accepted(algorithm), env_id
        assert entry["learning_rate"] == learning_rate and entry["batch_size"] == 128, env_id
        assert (entry["train_freq"], entry["gradient_steps"], entry["learning_starts"]) == (50, 40, 1000), env_id
        assert eval(entry["policy_kwargs"]) == {"net_arch": [256, 256, 256]}, env_id
        assert eval(entry["normalize"]) == {"norm_obs": True, "norm_reward": False, "clip_obs": 5.0}, env_id
        assert entry.get("noise_std") == (None if algo == "sac" else 0.1), env_id
        her = entry.get("replay_buffer_class") == "HerReplayBuffer"
        assert her == (env_id != "ActiveTrack-v0"), env_id


#: the packaged files of sb3-dex's own algorithms (dex.yml above; ddpg/td3/sac.yml are for SB3's classes)
OWN_FILES = ["amp", "awac", "bc", "col", "ddpg_norm", "ddpgbc", "prodex", "sac_norm", "sqil", "td3_norm", "vinn"]


def test_every_algorithm_that_sb3_dex_registers_has_a_packaged_file():
    from sb3_dex.zoo.registry import registered_algorithms

    assert set(registered_algorithms()) == {"dex", *OWN_FILES}
    packaged = {path.stem for path in hyperparams_dir().glob("*.yml")}
    assert packaged == {"dex", "ddpg", "td3", "sac", *OWN_FILES}


@pytest.mark.parametrize("algo", OWN_FILES)
def test_baseline_files_have_the_reference_settings_and_every_entry_builds_through_the_zoo(algo, tmp_path):
    """Each entry goes through rl-zoo3's own reading and pre-processing and builds its model on its task, made cheap by
    overrides (one demonstration, a small buffer, small nets) that leave the file's own settings as they are."""
    from sb3_dex.zoo.registry import registered_algorithms

    algorithm = registered_algorithms()[algo]
    entries = _entries(algo)
    assert set(entries) == set(surgical_envs.TASKS)
    takes_demos = "n_demos" in _accepted(algorithm)
    # VINN has no network to shrink
    cheap: dict[str, Any] = {} if algo == "vinn" else {"policy_kwargs": "dict(net_arch=[8])"}
    if takes_demos:
        cheap.update(n_demos=1, demo_cache_dir=str(tmp_path / "demos"))
    if "buffer_size" in _accepted(algorithm):
        cheap["buffer_size"] = 1000
    for env_id, entry in entries.items():
        assert set(entry) <= ZOO_KEYS | _accepted(algorithm), env_id
        assert entry["n_timesteps"] == 100_000 and entry.get("n_demos") == (100 if takes_demos else None), env_id
        assert "normalize" not in entry, env_id
        goal = env_id != "ActiveTrack-v0"
        assert entry["policy"] == ("MultiInputPolicy" if goal else "MlpPolicy"), env_id
        if "buffer_size" in entry:
            assert entry["buffer_size"] == 100_000
            her = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
            if algo == "prodex":
                her["demo_ratio"] = 0.5
            assert eval(entry.get("replay_buffer_kwargs", "None")) == (her if goal else None), env_id

        manager = _manager(tmp_path / env_id, None, algo=algo, env_id=env_id, hyperparams=cheap, device="cpu", verbose=0)
        assert manager.config == str(hyperparams_dir() / f"{algo}.yml")
        model, saved = manager.setup_experiment()
        assert type(model) is algorithm, env_id
        # what the run records: the file's entry with the overrides on top
        assert saved == {**entry, **cheap}, env_id
        if goal and "buffer_size" in entry:
            assert type(model.replay_buffer).__name__ == entry["replay_buffer_class"], env_id
        model.env.close()


# ------------------------------------------------------------------------------------- sampler and converter
def _trial(study: optuna.Study | None = None) -> optuna.Trial:
    return (study or optuna.create_study(direction="maximize", sampler=optuna.samplers.RandomSampler(seed=0))).ask()


def test_sampler_tunes_alpha_on_a_log_scale_and_k_within_the_demo_batch():
    base = TuningBase(
        {"demo_batch_size": 4, "policy_kwargs": {"input_keys": "all"}, "replay_buffer_kwargs": {"demo_in_replay": False}},
        her=True,
    )
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(20):
        trial = study.ask()
        with tuning(base):
            sampled = sample_params(trial, 3, {}, DEX)
        assert 0.1 <= sampled["alpha"] <= 20.0 and 1 <= sampled["k"] <= 4
        assert sampled["policy_kwargs"]["input_keys"] == "all" and len(sampled["policy_kwargs"]["net_arch"]) == 3
        assert sampled["replay_buffer_kwargs"]["demo_in_replay"] is False
        assert 1 <= sampled["replay_buffer_kwargs"]["n_sampled_goal"] <= 8
        assert sampled["action_noise"]._sigma.shape == (3,)
        study.tell(trial, 0.0)
    assert study.trials[0].distributions["alpha"].log
    assert {"learning_rate", "batch_size", "net_arch", "noise_std", "alpha", "k", "n_sampled_goal"} == set(
        study.trials[0].params
    )


def test_sampler_reads_her_from_rl_zoo3s_arguments_and_skips_what_an_algorithm_lacks():
    her_args = {"using_her_replay_buffer": False, "her_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"}}
    trial = _trial()
    sampled = sample_params(trial, 2, her_args, DEX)
    assert sampled["replay_buffer_kwargs"]["goal_selection_strategy"] == "future"
    assert "n_sampled_goal" in trial.params
    trial = _trial()
    sample_params(trial, 2, {"using_her_replay_buffer": False, "her_kwargs": {}}, TD3)
    assert "n_sampled_goal" not in trial.params and "alpha" not in trial.params and "k" not in trial.params


def test_converter_rebuilds_what_the_sampler_sampled():
    base = TuningBase({"policy_kwargs": {"input_keys": "all"}, "replay_buffer_kwargs": {"demo_in_replay": False}}, her=True)
    trial = _trial()
    with tuning(base):
        sampled = sample_params(trial, 3, {}, DEX)
    rebuilt = merge_tuned(base.hyperparams, convert_params(trial.params))
    noise = sampled.pop("action_noise")
    assert rebuilt.pop("noise_type") == "normal" and rebuilt.pop("noise_std") == pytest.approx(noise._sigma[0])
    assert {key: rebuilt[key] for key in sampled} == sampled


def test_merge_tuned_evaluates_yaml_strings_and_keeps_their_keys():
    merged = merge_tuned(
        {"policy_kwargs": "dict(net_arch=[8], input_keys='all')", "alpha": 5.0},
        {"policy_kwargs": {"net_arch": [64, 64, 64]}, "alpha": 1.0},
    )
    assert merged == {"policy_kwargs": {"net_arch": [64, 64, 64], "input_keys": "all"}, "alpha": 1.0}


# ------------------------------------------------------------------------------- the objective and pruning
class _AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> bool:
        return True


@pytest.mark.parametrize("ours", [True, False])
def test_trial_callback_reports_the_success_rate_in_sb3_dex_trials_and_prunes(ours):
    study = optuna.create_study(direction="maximize", pruner=_AlwaysPrune())
    trial = study.ask()
    model = small_dex(gym.make("PointPickPlace-v0"), n_demos=2)
    eval_env = make_vec_env(lambda: gym.make("PointPickPlace-v0"))
    callback = SuccessTrialEvalCallback(eval_env, trial, n_eval_episodes=2, eval_freq=100)
    with tuning(TuningBase({}, her=True)) if ours else contextlib.nullcontext():
        model.learn(400, callback=callback)
    assert callback.is_pruned and model.num_timesteps == 100
    (reported,) = study.trials[0].intermediate_values.values()
    if ours:
        assert reported == callback.last_mean_reward == np.mean(callback._is_success_buffer)
        assert study.trials[0].user_attrs["objective"] == "success_rate"
        assert study.trials[0].user_attrs["last_mean_reward"] <= -10  # 20-step episodes, reward -1 until success
        assert study.trials[0].user_attrs["worker"].endswith(f":{os.getpid()}")
    else:
        assert reported == callback.last_mean_reward <= -10
        assert "objective" not in study.trials[0].user_attrs


# --------------------------------------------------------------------- ExperimentManager, in this process
def _manager(tmp_path: Path, conf: Path | None, algo: str = "dex", env_id: str = "PointPickPlace-v0", **kwargs: object) -> Any:
    register_all()
    from rl_zoo3.exp_manager import ExperimentManager

    return ExperimentManager(
        argparse.Namespace(),
        algo,
        env_id,
        str(tmp_path / "logs"),
        config=None if conf is None else str(conf),
        **kwargs,
    )


def test_packaged_dex_yml_is_the_default_config(tmp_path):
    assert _manager(tmp_path, None).config == str(hyperparams_dir() / "dex.yml")


def test_trial_zero_is_loaded_with_yaml_dicts_extended_and_cli_values_on_top(tmp_path, toy_conf):
    storage = tmp_path / "study.log"
    study = optuna.create_study(storage=journal(storage), study_name="s", direction="maximize")
    trial = study.ask()
    with tuning(TuningBase({}, her=True)):
        sample_params(trial, 3, {}, DEX)
    study.tell(trial, 0.5)
    manager = _manager(tmp_path, toy_conf, storage=str(storage), study_name="s", trial_id=0, hyperparams={"k": 3})
    hyperparams, saved = manager.read_hyperparameters()
    params = study.trials[0].params
    assert hyperparams["alpha"] == params["alpha"] and hyperparams["k"] == 3
    assert hyperparams["policy_kwargs"] == {"net_arch": [int(params["net_arch"].split("x")[0])] * 3}
    assert hyperparams["replay_buffer_kwargs"] == {
        "n_sampled_goal": params["n_sampled_goal"],
        "goal_selection_strategy": "future",
    }
    assert (hyperparams["noise_type"], hyperparams["noise_std"]) == ("normal", params["noise_std"])
    assert list(saved) == sorted(hyperparams)


def test_a_missing_trial_is_a_clear_error(tmp_path, toy_conf):
    storage = tmp_path / "study.log"
    optuna.create_study(storage=journal(storage), study_name="empty", direction="maximize")
    manager = _manager(tmp_path, toy_conf, storage=str(storage), study_name="empty", trial_id=3)
    with pytest.raises(ValueError, match=r"study 'empty' in .* has no trial 3"):
        manager.read_hyperparameters()


def test_reward_normalisation_is_warned_about(tmp_path, caplog):
    conf = tmp_path / "normalized.yml"
    conf.write_text(yaml.safe_dump({"PointPickPlace-v0": {**TOY_CONF["PointPickPlace-v0"], "normalize": True}}))
    with caplog.at_level("WARNING", logger="sb3_dex.zoo"):
        _manager(tmp_path, conf).read_hyperparameters()
    assert "also normalises rewards" in caplog.text
    caplog.clear()
    conf.write_text(
        yaml.safe_dump(
            {"PointPickPlace-v0": {**TOY_CONF["PointPickPlace-v0"], "normalize": "dict(norm_obs=True, norm_reward=False)"}}
        )
    )
    with caplog.at_level("WARNING", logger="sb3_dex.zoo"):
        _manager(tmp_path, conf).read_hyperparameters()
    assert "normalises rewards" not in caplog.text


def test_record_training_runs_record_video_in_this_interpreter():
    assert rewrite_record_video_call(["python", "-m", "rl_zoo3.record_video", "--algo", "dex"]) == [
        sys.executable,
        "-m",
        "sb3_dex.zoo",
        "record_video",
        "--algo",
        "dex",
    ]
    assert rewrite_record_video_call(["ffmpeg", "-i", "x"]) == ["ffmpeg", "-i", "x"]


# ------------------------------------------------------------------------- the installed wheel, literally
def test_wheel_ships_the_startup_files_and_the_yaml_files(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        record = next(name for name in names if name.endswith(".dist-info/RECORD"))
        recorded = {line.split(",")[0] for line in archive.read(record).decode().splitlines()}
        assert archive.read("sb3_dex_zoo.pth").decode() == "import _sb3_dex_zoo_hook; _sb3_dex_zoo_hook.install()\n"
        assert archive.read("sb3_dex_zoo.start").decode() == "_sb3_dex_zoo_hook:install\n"
        for name in (path.stem for path in hyperparams_dir().glob("*.yml")):
            assert (
                archive.read(f"sb3_dex/zoo_hyperparams/{name}.yml") == (ROOT / "zoo_hyperparams" / f"{name}.yml").read_bytes()
            )
    expected = {"sb3_dex_zoo.pth", "sb3_dex_zoo.start", "_sb3_dex_zoo_hook.py", "sb3_dex/zoo/plugin.py"}
    assert expected <= names and expected <= recorded


def test_startup_is_light_and_rl_zoo3_gets_the_algorithms_on_import(zoo_python, zoo_env, workdir):
    probe = (
        "import sys; start = set(sys.modules); finders = [type(f).__name__ for f in sys.meta_path]\n"
        "import rl_zoo3.exp_manager as em, rl_zoo3.hyperparams_opt as ho, gymnasium, sb3_dex\n"
        "print(sorted(m for m in start if m.split('.')[0] in ('torch', 'rl_zoo3', 'sb3_dex', 'stable_baselines3')))\n"
        "print(finders[0], em.ALGOS['dex'].__name__, 'NeedlePick-v0' in gymnasium.registry,\n"
        "      ho.HYPERPARAMS_SAMPLER['dex'].__name__, em.DemoHerReplayBuffer.__name__, em.TrialEvalCallback.__name__,\n"
        "      sb3_dex.__file__.startswith(sys.prefix))\n"
    )
    lines = run(zoo_python, "-c", probe, cwd=workdir, env=zoo_env).stdout.splitlines()
    assert lines[-2] == "[]"
    assert lines[-1] == "ZooFinder DEX True sample_dex_params DemoHerReplayBuffer SuccessTrialEvalCallback True"


def test_packaged_hyperparams_are_found_by_the_cli(zoo_python, zoo_env, workdir):
    path = Path(run(zoo_python, "-m", "sb3_dex.zoo", "hyperparams", "dex", cwd=workdir, env=zoo_env).stdout.strip())
    assert (
        path.is_relative_to(zoo_python.parent.parent)
        and path.read_bytes() == (ROOT / "zoo_hyperparams" / "dex.yml").read_bytes()
    )


def test_rl_zoo3_train_runs_dex(trained):
    cwd, result = trained
    (folder,) = run_folders(cwd / "logs")
    assert (folder / "PointPickPlace-v0.zip").is_file() and (folder / "best_model.zip").is_file()
    assert saved_config(folder)["alpha"] == 2.5
    assert demo_report(result.stderr)[0] == "collected"
    assert "guidance_distance" in result.stdout and "success_rate" in result.stdout


def test_rl_zoo3_enjoy_runs_the_trained_dex(trained, zoo_python, zoo_env):
    cwd, _ = trained
    enjoy = "-m rl_zoo3.enjoy --algo dex --env PointPickPlace-v0 --gym-packages toy_envs -f logs --no-render -n 60"
    result = run(zoo_python, *enjoy.split(), cwd=cwd, env=zoo_env)
    assert "Success rate:" in result.stdout and "3 Episodes" in result.stdout


def test_rl_zoo3_train_continues_a_dex_model_with_its_demonstrations(trained, zoo_python, zoo_env, toy_conf):
    cwd, first = trained
    model = run_folders(cwd / "logs")[0] / "PointPickPlace-v0.zip"
    result = run(zoo_python, *train_args(toy_conf, "-i", str(model), "-n", "100", "--eval-freq", "-1"), cwd=cwd, env=zoo_env)
    assert "Loading pretrained agent" in result.stdout
    # the same demonstrations come back (from the cache), although rl-zoo3 reseeds the continued run
    assert demo_report(result.stderr) == ("loaded cached", demo_report(first.stderr)[1])
    assert (run_folders(cwd / "logs")[-1] / "PointPickPlace-v0.zip").is_file()


def test_rl_zoo3_record_video_records_the_trained_dex(trained, zoo_python, zoo_env):
    if importlib.util.find_spec("moviepy") is None:
        pytest.skip("rl_zoo3.record_video needs moviepy, which is not installed")
    cwd, _ = trained
    (cwd / "rendering").mkdir(exist_ok=True)
    # rl-zoo3's own seam for extra envs in record_video (it has no --gym-packages): a `custom_envs` module
    (cwd / "rendering" / "custom_envs.py").write_text(RENDERING_TOY)
    env = {**zoo_env, "PYTHONPATH": f"{cwd / 'rendering'}{os.pathsep}{TESTS}"}
    videos = cwd / "videos"
    record = f"-m rl_zoo3.record_video --algo dex --env PointPickPlace-v0 -f logs --exp-id 1 -o {videos} -n 20 --no-render"
    run(zoo_python, *record.split(), cwd=cwd, env=env)
    assert list(videos.glob("final-model-dex-PointPickPlace-v0-*.mp4"))


def test_default_dex_config_is_the_packaged_one_for_a_surgical_task(zoo_python, zoo_env, workdir):
    """``--env NeedlePick-v0`` without ``--gym-packages`` or ``--conf-file`` reads the packaged dex.yml entry."""
    cwd = workdir / "needle_pick"
    cwd.mkdir()
    train = "-m rl_zoo3.train --algo dex --env NeedlePick-v0 -n 100 --eval-freq -1 --num-threads 1 -params n_demos:1"
    result = run(zoo_python, *train.split(), cwd=cwd, env=zoo_env, check=False)
    packaged = next(zoo_python.parent.parent.glob("lib/python*/site-packages/sb3_dex/zoo_hyperparams/dex.yml"))
    assert f"Loading hyperparameters from: {packaged}" in result.stdout
    assert "('alpha', 5.0)" in result.stdout and "('replay_buffer_class', 'DemoHerReplayBuffer')" in result.stdout
    if importlib.util.find_spec("surgical_envs.tasks.needle_pick") is None:
        # the task's implementation is not part of this checkout yet: everything up to making the env worked
        assert "No module named 'surgical_envs.tasks.needle_pick'" in result.stderr
    else:
        assert result.returncode == 0, result.stderr[-4000:]


def test_two_workers_share_one_study_on_a_journal_file_and_a_trial_reloads(workdir, zoo_python, zoo_env, toy_conf):
    cwd = workdir / "journal"
    cwd.mkdir()
    storage = cwd / "study.log"
    tune = "--sampler tpe --n-startup-trials 2 --n-trials 2 --max-total-trials 4 --study-name shared".split()
    tune_in_parallel(zoo_python, zoo_env, cwd, train_args(toy_conf, *TUNE, *tune, "--storage", str(storage)))
    trials = optuna.load_study(study_name="shared", storage=journal(storage)).trials
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert len(trials) == 4 and all(t.state in finished for t in trials)
    assert len({t.user_attrs["worker"] for t in trials}) == 2
    assert all(t.user_attrs["objective"] == "success_rate" and 0.0 <= t.value <= 1.0 for t in trials if t.value is not None)

    reload = "--study-name shared --trial-id 0 -n 60 --eval-freq -1".split()
    run(zoo_python, *train_args(toy_conf, *reload, "--storage", str(storage)), cwd=cwd, env=zoo_env)
    config = saved_config(run_folders(cwd / "logs")[-1])
    assert (config["alpha"], config["k"]) == (trials[0].params["alpha"], trials[0].params["k"])


@pytest.fixture(scope="module")
def postgres_url() -> str:
    """A PostgreSQL server started for these tests by scripts/start_postgres.sh (skipped where it cannot run)."""
    if importlib.util.find_spec("psycopg2") is None:
        pytest.skip("PostgreSQL storage test: psycopg2 is not installed (pip install psycopg2-binary)")
    script = str(ROOT / "scripts" / "start_postgres.sh")
    result = subprocess.run(["bash", script, "start"], capture_output=True, text=True, timeout=120)
    if result.returncode == 3:
        pytest.skip(f"PostgreSQL storage test: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    settings = dict(line.split("=", 1) for line in result.stdout.splitlines() if "=" in line)
    yield settings["DATABASE_URL"]
    subprocess.run(["bash", script, "stop", settings["PGDATA"]], check=True, timeout=120)


def test_two_workers_share_one_study_on_postgresql(postgres_url, workdir, zoo_python, zoo_env, toy_conf):
    cwd = workdir / "postgres"
    cwd.mkdir()
    # created once up front, as docs/zoo.md says: workers creating the schema at the same moment race
    optuna.create_study(storage=postgres_url, study_name="cluster", direction="maximize")
    tune = "--sampler random --n-trials 1 --study-name cluster".split()
    tune_in_parallel(zoo_python, zoo_env, cwd, train_args(toy_conf, *TUNE, *tune, "--storage", postgres_url))
    trials = optuna.load_study(study_name="cluster", storage=postgres_url).trials
    assert len(trials) == 2 and len({t.user_attrs["worker"] for t in trials}) == 2
    assert all(t.user_attrs["objective"] == "success_rate" for t in trials)


def test_sb3_dex_zoo_wrapper_trains_from_the_source_tree_without_the_hook(workdir, zoo_env, toy_conf):
    """``python -m sb3_dex.zoo train`` (editable installs, ``-S``): same arguments, explicit registration."""
    cwd = workdir / "wrapper"
    cwd.mkdir()
    env = {**zoo_env, "SB3_DEX_ZOO_HOOK": "0", "PYTHONPATH": os.pathsep.join(map(str, (ROOT, ROOT / "envs", TESTS)))}
    arguments = zoo_args(toy_conf, "-n", "100", "--eval-freq", "-1")
    result = run(sys.executable, "-m", "sb3_dex.zoo", "train", *arguments, cwd=cwd, env=env)
    assert "Saving to logs/dex/PointPickPlace-v0_1" in result.stdout
    # rl-zoo3 records sys.orig_argv, which starts with this interpreter's path (python, python3, ...)
    command = (run_folders(cwd / "logs")[0] / "PointPickPlace-v0" / "command.txt").read_text()
    assert command.startswith(f"{sys.executable} -m sb3_dex.zoo train --algo dex")


def test_baselines_are_registered_under_their_own_names():
    from sb3_dex.baselines import AMP, DDPGBC, NormalizedSAC
    from sb3_dex.zoo.registry import registered_algorithms

    names = registered_algorithms()
    assert names["ddpgbc"] is DDPGBC and names["amp"] is AMP and names["sac_norm"] is NormalizedSAC
    # rl-zoo3's own ddpg/td3/sac stay SB3's; abstract bases are not algorithms
    assert not {"ddpg", "td3", "sac", "imitationalgorithm"} & set(names)
