"""The benchmark's Ray backend on a real one-node Ray cluster: a tiny sweep of single cells and a lockstep group is
killed, resumes without redoing finished cells, and writes result files of the same format as the local backend."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from small_models import TINY

pytest.importorskip("ray")

TESTS = Path(__file__).parents[1]
#: dex with seeds 0-2 and --lockstep 2: a lockstep group (seeds 0 and 1) and a single cell (seed 2)
SWEEP = ["--algos", "dex", "--seeds", "0-2", "--lockstep", "2", "--jobs", "2", *TINY]


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]), **extra}


def _runner(cwd: Path, results: str, env: dict[str, str], *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "sb3_dex.benchmark", "run", "--results", results, *SWEEP, *extra]
    return subprocess.Popen(
        command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True
    )


def _results(folder: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime for p in folder.glob("*.json")}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _stop_group(process: subprocess.Popen, timeout: float = 30.0) -> None:
    """Stop ``process`` and every process of its process group (it was started in a session of its own)."""
    for signum in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, signum)
        except ProcessLookupError:
            return
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue
        if signum == signal.SIGTERM:
            time.sleep(1.0)  # then the node's processes that outlive their parent


@pytest.fixture
def ray_cluster(tmp_path: Path) -> Iterator[dict[str, str]]:
    """A one-node Ray cluster of 2 CPUs of its own (own port, token and temp folder), started in a folder other
    than the driver's; stopped, all its processes, when the test ends. Yields the environment of a driver."""
    ray = Path(sys.executable).with_name("ray")
    if not ray.exists():
        pytest.skip("the ray command is not installed beside this Python")
    node = tmp_path / "node"
    node.mkdir()
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: it holds the node's Unix sockets
    port = _free_port()
    env = _env(RAY_AUTH_TOKEN=secrets.token_hex(32), RAY_ADDRESS=f"127.0.0.1:{port}")
    log = (tmp_path / "ray_head.log").open("w")
    command = [str(ray), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port)]
    command += ["--num-cpus", "2", "--temp-dir", str(temp), "--disable-usage-stats", "--include-dashboard", "false"]
    head = subprocess.Popen(command, cwd=node, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.time() + 120
        while "Ray runtime started" not in (tmp_path / "ray_head.log").read_text():
            assert head.poll() is None and time.time() < deadline, (tmp_path / "ray_head.log").read_text()
            time.sleep(0.2)
        yield env
    finally:
        _stop_group(head)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def _shape(value: Any) -> Any:
    """The keys and value types of a record, recursively (the format, not the numbers)."""
    if isinstance(value, dict):
        return {key: _shape(item) for key, item in value.items()}
    return type(value).__name__


def test_ray_sweep_is_killed_resumes_and_writes_the_local_format(tmp_path, ray_cluster):
    # the same sweep on the local backend, meanwhile: the reference format
    local = _runner(tmp_path, str(tmp_path / "local"), _env(), "--backend", "local")

    results = tmp_path / "results"  # given relative to the driver's folder, which is not the Ray node's
    first = _runner(tmp_path, "results", ray_cluster, "--backend", "ray")
    deadline = time.time() + 300
    while not _results(results) and first.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert _results(results), first.communicate()[0] if first.poll() is not None else "no cell finished in time"
    os.killpg(first.pid, signal.SIGKILL)  # the driver, as when its login session or batch job ends
    first.wait()
    done_before = _results(results)
    assert 1 <= len(done_before) < 3

    second = _runner(tmp_path, "results", ray_cluster, "--backend", "ray")
    output, _ = second.communicate(timeout=300)
    assert second.returncode == 0, output
    done_after = _results(results)
    assert len(done_after) == 3, output
    for name, mtime in done_before.items():  # finished cells were skipped, not run again
        assert done_after[name] == mtime, name
    assert f"starting {3 - len(done_before)} cells" in output
    assert "[done 3/3" in output and "sweep finished" in output and "Traceback" not in output
    # the workers wrote their checkpoints and demos in the driver's results folder, not under the node's folder
    assert (results / "partial").is_dir() and (results / "demos").is_dir()
    assert not (tmp_path / "node" / "results").exists()

    local_output, _ = local.communicate(timeout=300)
    assert local.returncode == 0, local_output
    assert sorted(_results(tmp_path / "local")) == sorted(done_after)
    for name in done_after:
        ray_record = json.loads((results / name).read_text())
        local_record = json.loads((tmp_path / "local" / name).read_text())
        assert _shape(ray_record) == _shape(local_record), name
        assert ray_record["cell"] == local_record["cell"]
        assert ("lockstep" in ray_record) == ("seed2" not in name), name
