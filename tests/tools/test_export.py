"""Exported policies (TorchScript, ONNX) reproduce ``model.predict(obs, deterministic=True)``, normalisation included."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnxruntime as ort
import pytest
import torch as th
from small_models import small_dex
from stable_baselines3 import SAC

from sb3_dex.export import FORMATS, ExportedPolicy, ExportError, check_export, export_onnx, export_policy
from sb3_dex.export.cli import main

ROOT = Path(__file__).parents[2]


def _importable(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


ENVS = [
    pytest.param("PointPickPlace-v0", id="dict"),
    pytest.param("PointTrack-v0", id="box"),
    pytest.param(
        "NeedlePick-v0",
        id="needle_pick",
        marks=pytest.mark.skipif(
            not _importable("surgical_envs.tasks.needle_pick"), reason="surgical_envs.tasks.needle_pick is not available yet"
        ),
    ),
]


@pytest.fixture(scope="module", params=ENVS)
def trained(request, tmp_path_factory):
    """(env id, a DEX model trained briefly on it)."""
    env_id = request.param
    model = small_dex(gym.make(env_id), n_demos=2, demo_cache_dir=str(tmp_path_factory.mktemp("demos")))
    model.learn(150)
    return env_id, model


@pytest.mark.parametrize("file_format", FORMATS)
def test_export_reproduces_predict_within_1e_5(trained, file_format, tmp_path):
    env_id, model = trained
    assert all(stat.count > 0 for stat in model.policy.normalizer.stats.values())  # a real normaliser to carry over
    path = export_policy(model, tmp_path / f"policy.{file_format}", file_format)
    result = check_export(path, model, env=env_id, n_observations=1000)
    assert result.n_observations == 1000
    assert result.max_abs_error < 1e-5, str(result)
    assert result.passed
    from_buffer = check_export(path, model)
    assert from_buffer.source == "the replay buffer" and from_buffer.passed


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated")
def test_inputs_are_the_keys_the_policy_reads(trained, tmp_path):
    env_id, model = trained
    env = gym.make(env_id)
    obs, _ = env.reset(seed=5)
    expected, _ = model.predict(obs, deterministic=True)
    torchscript = ExportedPolicy(export_policy(model, tmp_path / "policy.pt", "torchscript"))
    onnx_file = export_policy(model, tmp_path / "policy.onnx", "onnx")
    session = ort.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    if isinstance(obs, dict):
        assert torchscript.input_names == ("observation", "desired_goal")
        assert torchscript.metadata["ignored_keys"] == ["achieved_goal"]
        read = {key: obs[key] for key in ("observation", "desired_goal")}
        np.testing.assert_allclose(torchscript(read), expected, atol=1e-6)
        with pytest.raises(ExportError, match="lacks"):
            torchscript({"observation": obs["observation"]})
    else:
        assert torchscript.input_names == ("observation",)
        read = {"observation": obs}
    # the files run without sb3_dex: named ONNX inputs, positional TorchScript inputs, batch axis first
    outputs = session.run(["action"], {key: value[None].astype(np.float32) for key, value in read.items()})
    np.testing.assert_allclose(outputs[0][0], expected, atol=1e-5)
    module = th.jit.load(str(tmp_path / "policy.pt"))
    raw = module(*[th.as_tensor(read[name][None], dtype=th.float32) for name in torchscript.input_names])
    np.testing.assert_allclose(raw[0].numpy(), expected, atol=1e-6)
    # single and batched calls agree; bad input fails clearly
    batch = {key: np.repeat(np.asarray(value)[None], 4, axis=0) for key, value in read.items()}
    np.testing.assert_allclose(torchscript(batch if isinstance(obs, dict) else batch["observation"])[2], expected, atol=1e-6)
    bad = dict(read, observation=np.zeros(read["observation"].shape[0] + 1))
    with pytest.raises(ExportError, match="must have shape"):
        torchscript(bad if isinstance(obs, dict) else bad["observation"])
    nan = dict(read, observation=np.full_like(read["observation"], np.nan))
    with pytest.raises(ExportError, match="NaN"):
        torchscript(nan if isinstance(obs, dict) else nan["observation"])


def test_the_check_fails_when_the_export_is_stale(trained, tmp_path):
    """The exported file carries the normaliser's statistics of export time: changing the model afterwards shows."""
    env_id, model = trained
    path = export_policy(model, tmp_path / "policy.onnx", "onnx")
    mean = model.policy.normalizer.mean
    saved = mean.clone()
    try:
        mean += 0.5
        result = check_export(path, model, env=env_id, n_observations=200)
    finally:
        mean.copy_(saved)
    assert not result.passed and result.max_abs_error > 1e-3


def test_all_keys_and_no_normaliser(tmp_path):
    model = small_dex(
        gym.make("PointPickPlace-v0"),
        n_demos=2,
        policy_kwargs=dict(net_arch=[32, 32], input_keys="all", normalize_observations=False),
    )
    model.learn(120)
    for file_format in FORMATS:
        path = export_policy(model, tmp_path / f"policy.{file_format}", file_format)
        exported = ExportedPolicy(path)
        assert exported.input_names == ("achieved_goal", "desired_goal", "observation")
        assert exported.metadata["normalizer_inside"] is False
        assert check_export(path, model, env="PointPickPlace-v0", n_observations=1000).max_abs_error < 1e-5


def test_cli_exports_and_checks(trained, tmp_path, capsys):
    env_id, model = trained
    model.save(tmp_path / "model.zip")
    out = tmp_path / "policy.onnx"
    assert main([str(tmp_path / "model.zip"), "--format", "onnx", "-o", str(out), "--check", "--env", env_id]) == 0
    printed = capsys.readouterr().out
    assert "max abs error" in printed and "over 1000 observations" in printed and "OK" in printed
    assert main([str(tmp_path / "model.zip"), "-o", str(tmp_path / "policy.pt"), "--check"]) == 2
    assert "--env ID" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.zip"), "-o", str(tmp_path / "x.pt")]) == 2
    assert "no model file" in capsys.readouterr().err


def test_python_dash_m_entry_point(tmp_path):
    model = small_dex(gym.make("PointTrack-v0"), n_demos=2, learning_starts=20)
    model.learn(40)
    model.save(tmp_path / "model.zip")
    env = {**os.environ, "PYTHONPATH": f"{ROOT}:{ROOT / 'envs'}:{ROOT / 'tests'}", "SB3_DEX_CACHE_DIR": str(tmp_path)}
    command = [
        sys.executable,
        "-m",
        "sb3_dex.export",
        str(tmp_path / "model.zip"),
        "-o",
        str(tmp_path / "policy.pt"),
        "--check",
        "--env",
        "PointTrack-v0",
        "--gym-packages",
        "toy_envs",
        "--n-observations",
        "200",
    ]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "inputs observation[4] -> action[2] in env units" in done.stdout
    assert "over 200 observations" in done.stdout


def test_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(ExportError, match="deterministic-actor"):
        export_policy(SAC("MlpPolicy", "Pendulum-v1"), tmp_path / "sac.pt")
    model = small_dex(gym.make("PointTrack-v0"), n_demos=2)
    with pytest.raises(ExportError, match="file_format"):
        export_policy(model, tmp_path / "policy.tflite", "tflite")
    monkeypatch.setitem(sys.modules, "onnx", None)
    with pytest.raises(ImportError, match=r"pip install 'sb3-dex\[onnx\]'"):
        export_onnx(model, tmp_path / "policy.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ExportError, match="cannot read"):
        ExportedPolicy(tmp_path / "junk.onnx")
    with pytest.raises(ExportError, match="no observations"):
        check_export(tmp_path / "junk.onnx", small_dex(gym.make("PointTrack-v0"), n_demos=2))


class _NeedleReachSpaces(gym.Env):
    """Only the spaces of NeedleReach (observation 7, goal 3, action 5), for the deployment guide's example."""

    def __init__(self) -> None:
        box = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {"observation": gym.spaces.Box(-np.inf, np.inf, (7,), np.float32), "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -np.ones(np.shape(achieved_goal)[:-1], dtype=np.float32)


def _guide_code(heading: str) -> str:
    section = (ROOT / "docs" / "deployment.md").read_text().split(f"## {heading}\n", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_deployment_guide_s_control_loop_runs(tmp_path):
    model = small_dex(_NeedleReachSpaces())
    path = export_policy(model, tmp_path / "needle_reach.onnx", "onnx")
    namespace: dict = {}
    exec(compile(_guide_code("A minimal control loop"), "deployment.md", "exec"), namespace)
    namespace["PERIOD"] = 0.0
    pose = (np.array([0.55, 0.01, 0.72]), np.array([-np.pi / 2, 0.0, 0.3]), 0.4)
    commands = []
    namespace["control_loop"](path, lambda: pose, lambda *command: commands.append(command), [0.56, 0.0, 0.70], n_steps=3)
    observation = np.concatenate([pose[0] * 5.0, pose[1], [pose[2]]])
    expected, _ = model.predict(
        {"observation": observation, "achieved_goal": np.zeros(3), "desired_goal": np.array([0.56, 0.0, 0.70]) * 5.0},
        deterministic=True,
    )
    assert len(commands) == 3
    delta_m, delta_yaw, close_jaw = commands[0]
    np.testing.assert_allclose(delta_m, 0.01 * expected[:3], atol=1e-6)
    assert np.all(np.abs(delta_m) <= 0.01)
    np.testing.assert_allclose(delta_yaw, np.deg2rad(30.0) * expected[3], atol=1e-6)
    assert close_jaw == bool(expected[4] < 0)
