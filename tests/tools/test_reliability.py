"""Files survive being killed mid-write, and concurrent processes share the demo cache safely."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_dex.demos import DemoError, Demonstrations
from sb3_dex.fileio import atomic_write

TESTS = Path(__file__).parents[1]

# Rewrites `path` forever; version v has v episodes whose actions all equal v, and metadata recording v.
DEMO_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from sb3_dex.demos import Demonstrations, Episode
    path = sys.argv[1]
    version = 1
    while True:
        episodes = [Episode(np.full((41, 6), version, np.float32), np.full((40, 2), version, np.float32), np.zeros(40))
                    for _ in range(version % 7 + 1)]
        Demonstrations(episodes, {"writer_version": version}).save(path)
        print(version, flush=True)
        version += 1
    """
)

RESULT_WRITER = textwrap.dedent(
    """
    import sys
    from sb3_dex.fileio import atomic_write_json
    path = sys.argv[1]
    version = 1
    while True:
        atomic_write_json(path, {"version": version, "curve": [version] * (1000 * (version % 5 + 1))})
        print(version, flush=True)
        version += 1
    """
)


def _run_and_kill(script: str, path: Path, rng: np.random.Generator) -> None:
    process = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    process.stdout.readline()  # at least one complete write happened
    time.sleep(rng.uniform(0.0, 0.3))
    process.send_signal(signal.SIGKILL)
    process.wait()


@pytest.mark.parametrize("trial", range(4))
def test_demo_file_killed_mid_write_is_old_or_new(tmp_path, trial):
    rng = np.random.default_rng(trial)
    path = tmp_path / "demos.npz"
    _run_and_kill(DEMO_WRITER, path, rng)
    demos = Demonstrations.load(path)
    version = demos.metadata["writer_version"]
    assert len(demos) == version % 7 + 1
    assert all(np.all(ep.actions == version) and np.all(ep.observations == version) for ep in demos)
    # a SIGKILL can leave the hidden temporary file, never a visible half-written one
    assert all(p.name == "demos.npz" or (p.name.startswith(".demos.npz.") and p.suffix == ".tmp") for p in tmp_path.iterdir())


@pytest.mark.parametrize("trial", range(4))
def test_result_file_killed_mid_write_is_old_or_new(tmp_path, trial):
    rng = np.random.default_rng(100 + trial)
    path = tmp_path / "result.json"
    _run_and_kill(RESULT_WRITER, path, rng)
    record = json.loads(path.read_text())
    assert record["curve"] == [record["version"]] * (1000 * (record["version"] % 5 + 1))


def test_atomic_write_leaves_old_file_on_error(tmp_path):
    path = tmp_path / "file.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(path, "w") as handle:
        handle.write("partial new content")
        raise RuntimeError("crash while writing")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.txt"]


RACER = textwrap.dedent(
    """
    import sys, json
    import toy_envs
    from sb3_dex.demos import cached_demonstrations
    demos, path, collected = cached_demonstrations("PointPickPlace-v0", 30, seed=5, cache_dir=sys.argv[1], progress_bar=False)
    print(json.dumps({"collected": collected, "path": str(path), "checksum": float(sum(ep.actions.sum() for ep in demos))}))
    """
)


def test_two_processes_racing_for_the_demo_cache(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    racers = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        for _ in range(2)
    ]
    outputs = []
    for racer in racers:
        out, err = racer.communicate(timeout=300)
        assert racer.returncode == 0, err
        outputs.append(json.loads(out.strip().splitlines()[-1]))
    assert sorted(o["collected"] for o in outputs) == [False, True], "exactly one process collects"
    assert outputs[0]["checksum"] == outputs[1]["checksum"]
    assert outputs[0]["path"] == outputs[1]["path"]
    demos = Demonstrations.load(outputs[0]["path"])
    assert len(demos) == 30


def test_demo_file_for_another_env_is_refused(tmp_path):
    import gymnasium as gym

    from sb3_dex.demos import collect_demonstrations

    collect_demonstrations("PointTrack-v0", 1, progress_bar=False).save(tmp_path / "track.npz")
    env = gym.make("PointPickPlace-v0")
    with pytest.raises(DemoError, match="Dict observations"):
        Demonstrations.load(tmp_path / "track.npz").check_spaces(env.observation_space, env.action_space)
