"""Recording demonstrations: the keyboard logic without a GUI, the --controller path, and (slow) the real GUI under Xvfb.

The slow test needs Debian's ``xvfb`` and ``xdotool`` (``apt-get install -y xvfb xdotool``); it is skipped where
they are missing. Run it with ``pytest -m slow tests/demos/test_record.py``. With ``SB3_DEX_RECORD_SCREENSHOT=PATH`` it
also saves its screenshot of the window there (how docs/images/record_teleop.png is made).
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import surgical_envs  # noqa: F401  (registers the tasks)
from sb3_dex.demos import Demonstrations
from sb3_dex.demos.__main__ import main
from sb3_dex.demos.record import (
    KEY_IS_DOWN,
    KEY_WAS_RELEASED,
    KEY_WAS_TRIGGERED,
    Command,
    KeyboardTeleop,
    KeyMap,
    load_controller,
    record_demonstrations,
)

KEYS = KeyMap()
(X_UP, X_DOWN), (Y_UP, Y_DOWN), (Z_UP, Z_DOWN), (YAW_UP, YAW_DOWN) = KEYS.axes
# a key pressed and released between two reads of PyBullet's events: it reports the release alone
TAP = KEY_WAS_RELEASED
STEP = 0.01 * 5.0 * 0.3  # world units per step of a PSM task at the default speed


def reach_controller(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A controller that is not an env's expert: proportional steps of the tip to the goal (NeedleReach)."""
    delta = (obs["desired_goal"] - obs["achieved_goal"]) / 0.05
    return np.array([*np.clip(delta, -1.0, 1.0), 0.0, 0.0], dtype=np.float32)


class Script:
    """Keyboard events from a list, one entry per read; empty once the list is used up."""

    def __init__(self, *events: dict[int, int]):
        self.events = list(events)

    def __call__(self) -> dict[int, int]:
        return self.events.pop(0) if self.events else {}


def teleop(events, shape=(5,), **kwargs) -> KeyboardTeleop:
    return KeyboardTeleop(spaces.Box(-1, 1, shape), events, sleep=lambda s: None, **kwargs)


def test_keys_become_actions_and_commands():
    keys = teleop(
        Script(
            {X_UP: KEY_IS_DOWN, Z_DOWN: TAP},
            {X_UP: KEY_WAS_RELEASED},  # the end of a hold is not one more step
            {KEYS.jaw: KEY_WAS_TRIGGERED | KEY_WAS_RELEASED},
            {YAW_UP: KEY_WAS_TRIGGERED | KEY_IS_DOWN},
        )
    )
    np.testing.assert_allclose(keys.act(None), [0.3, 0.0, -0.3, 0.0, 1.0])
    assert keys.act(None) is Command.WAIT  # nothing held: the env does not step
    np.testing.assert_allclose(keys.act(None), [0, 0, 0, 0, -1.0])  # the jaw toggle alone is an action
    np.testing.assert_allclose(keys.act(None), [0, 0, 0, 0.3, -1.0])  # the jaw stays closed
    for key, command in ((KEYS.finish, Command.FINISH), (KEYS.discard, Command.DISCARD), (KEYS.quit, Command.QUIT)):
        assert teleop(Script({key: TAP, X_UP: KEY_IS_DOWN})).act(None) is command


def test_two_arms_and_arms_without_jaw():
    keys = teleop(Script({KEYS.arms[1]: TAP, Y_UP: KEY_IS_DOWN}, {KEYS.jaw: TAP}), shape=(10,))
    np.testing.assert_allclose(keys.act(None), [0, 0, 0, 0, 1, 0, 0.3, 0, 0, 1])
    np.testing.assert_allclose(keys.act(None), [0, 0, 0, 0, 1, 0, 0, 0, 0, -1])
    assert "driving arm 2" in keys.describe()
    ecm = teleop(Script({Z_UP: KEY_IS_DOWN, KEYS.jaw: TAP}), shape=(3,))
    np.testing.assert_allclose(ecm.act(None), [0, 0, 0.3])


def test_actions_are_paced():
    now, slept = [0.0], []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        now[0] += seconds

    held = {X_UP: KEY_IS_DOWN}
    keys = KeyboardTeleop(spaces.Box(-1, 1, (5,)), lambda: held, step_interval=0.2, sleep=sleep, clock=lambda: now[0])
    keys.act(None)
    now[0] += 0.05
    keys.act(None)
    assert slept == [pytest.approx(0.15)]


class Driver:
    """Presses the keys a person would to bring NeedleReach's tip to the goal, from the observation on screen."""

    def __init__(self, discard_first: bool = False):
        self.obs: dict[str, np.ndarray] = {}
        self.discard_first = discard_first
        self.episode = -1
        self.steps = 0

    def __call__(self) -> dict[int, int]:
        if not self.obs:
            return {}
        if self.discard_first and self.episode == 0 and self.steps == 3:
            return {KEYS.discard: TAP}
        delta = self.obs["desired_goal"] - self.obs["achieved_goal"]
        axes = zip(KEYS.axes, delta, strict=False)
        keys = {(up if d > 0 else down): KEY_IS_DOWN for (up, down), d in axes if abs(d) > STEP / 2}
        if not keys:
            # as close as steps of this size get: within the success threshold
            return {KEYS.finish: TAP}
        self.steps += 1
        return keys


class Watched:
    """Gives the driver the observation the person would see."""

    def __init__(self, driver: Driver):
        self.driver = driver
        self.teleop = teleop(driver)

    def reset(self, obs):
        self.driver.obs, self.driver.episode, self.driver.steps = {}, self.driver.episode + 1, 0
        self.teleop.reset(obs)
        self.driver.obs = obs

    def act(self, obs):
        self.driver.obs = obs
        return self.teleop.act(obs)


def test_keyboard_recording_keeps_successes_and_honours_discard():
    env = gym.make("NeedleReach-v0")
    progress = []
    demos = record_demonstrations(env, Watched(Driver(discard_first=True)), 2, seed=0, on_episode=progress.append)
    assert [p.outcome for p in progress] == ["discarded", "kept", "kept"]
    assert str(progress[0]) == "episode 1: discarded after 3 steps; kept 0/2"
    assert len(demos) == 2 and all(ep.succeeded for ep in demos)
    # ended with Enter before the time limit: marked truncated, not terminal
    assert len(demos[0]) < 50 and demos[0].truncations[-1] and not demos[0].terminations.any()
    assert demos.metadata["produced_by"] == {
        "source": "controller",
        "seed": 0,
        "attempts": 3,
        "discarded": 1,
        "require_success": True,
    }
    demos.check_spaces(env.observation_space, env.action_space)


class Scripted:
    """A controller that answers from a list."""

    def __init__(self, *decisions):
        self.decisions = list(decisions)

    def reset(self, obs):
        pass

    def act(self, obs):
        return self.decisions.pop(0) if self.decisions else np.zeros(5, dtype=np.float32)


def test_failures_are_not_kept_and_quit_returns_what_was_kept():
    env = gym.make("NeedleReach-v0")
    progress = []
    # episode 1 idles until the time limit (fails), episode 2 stops the recording at once
    with pytest.raises(Exception, match="before any episode was kept"):
        record_demonstrations(env, Scripted(*[np.zeros(5)] * 50, Command.QUIT), 3, on_episode=progress.append)
    assert [p.outcome for p in progress] == ["failed", "stopped"]
    demos = record_demonstrations(env, Scripted(*[np.zeros(5)] * 50, Command.QUIT), 3, require_success=False)
    assert len(demos) == 1 and len(demos[0]) == 50


def test_record_with_a_controller_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "reach.npz"
    spec = f"{Path(__file__).stem}:reach_controller"
    assert main(["record", "--env", "NeedleReach-v0", "-n", "2", "-o", str(out), "--controller", spec]) == 0
    demos = Demonstrations.load(out)
    assert len(demos) == 2 and all(ep.succeeded for ep in demos)
    assert demos.metadata["produced_by"]["source"] == f"controller {spec}"
    assert "saved 2 episodes" in capsys.readouterr().out


def test_bad_controllers_are_refused(tmp_path, capsys):
    for spec in ("no_colon", "json:nothing_here", "sys:version"):
        assert main(["record", "--env", "NeedleReach-v0", "-o", str(tmp_path / "x.npz"), "--controller", spec]) == 2
    assert "not a callable controller" in capsys.readouterr().err
    assert load_controller("numpy:zeros") is np.zeros


# ------------------------------------------------------------------------------------------ the GUI, for real
def _xvfb():
    if not (shutil.which("Xvfb") and shutil.which("xdotool")):
        pytest.skip("needs Xvfb and xdotool: apt-get install -y xvfb xdotool")
    read, write = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as handle:
        display = ":" + handle.readline().strip()
    return server, display


XDOTOOL_KEYS = (("Up", "Down"), ("Left", "Right"), ("equal", "minus"))


class Window:
    """The recorder's window, driven with xdotool; its --verbose output tells where the tip and the goal are."""

    def __init__(self, display: str, recorder: subprocess.Popen):
        self.env = {**os.environ, "DISPLAY": display}
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, args=(recorder,), daemon=True).start()

    def _read(self, recorder: subprocess.Popen) -> None:
        for line in recorder.stdout:
            self.output.append(line)
            self.lines.put(line)

    def tap(self, *keys: str) -> None:
        subprocess.run(["xdotool", "key", "--delay", "100", *keys], env=self.env, check=True)

    def next_step(self, timeout: float = 2.0) -> tuple[np.ndarray, np.ndarray] | None:
        """The goals of the next step line, or None if no step was made in time (a tap the X server lost)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            if line.startswith("step "):
                achieved = line.split("achieved_goal ")[1].split(" desired_goal")[0]
                desired = line.split("desired_goal ")[1].split(" success")[0]
                return np.array(json.loads(achieved)), np.array(json.loads(desired))
        return None

    def wait_for(self, text: str, timeout: float = 10.0) -> None:
        """Read the output up to the line that holds ``text``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if text in self.lines.get(timeout=0.1):
                    return
            except queue.Empty:
                continue
        raise AssertionError(f"the recorder did not print {text!r}: {''.join(self.output)}")

    def drive_to_goal(self, achieved: np.ndarray, desired: np.ndarray, max_taps: int = 150) -> None:
        """Tap the key of the axis farthest from the goal until every axis is within half a step."""
        for _ in range(max_taps):
            delta = desired - achieved
            axis = int(np.argmax(np.abs(delta)))
            if abs(delta[axis]) <= STEP / 2:
                return
            self.tap(XDOTOOL_KEYS[axis][0 if delta[axis] > 0 else 1])
            goals = self.next_step()
            if goals is not None:
                achieved, desired = goals


def _start_goals(seed: int) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make("NeedleReach-v0")
    obs, _ = env.reset(seed=seed)
    env.close()
    return obs["achieved_goal"].astype(float), obs["desired_goal"].astype(float)


@pytest.mark.slow
def test_keyboard_recording_in_the_pybullet_window(tmp_path):
    from PIL import Image, ImageGrab

    server, display = _xvfb()
    out = tmp_path / "teleop.npz"
    cmd = [
        sys.executable,
        "-m",
        "sb3_dex.demos",
        "record",
        "--env",
        "NeedleReach-v0",
        "-n",
        "1",
        "-o",
        str(out),
        "--step-interval",
        "0.05",
        "--verbose",
    ]
    recorder = subprocess.Popen(
        cmd, env={**os.environ, "DISPLAY": display}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    window = Window(display, recorder)
    try:
        subprocess.run(
            ["xdotool", "search", "--sync", "--name", "Bullet"], env=window.env, check=True, timeout=60, capture_output=True
        )
        window.wait_for("recording 1 episodes", timeout=60)
        # episode 1 (seed 0): a few moves, then z throws it away. Keys pressed while the first episode is
        # still being set up wait in PyBullet's event queue
        window.tap("Up", "Up", "equal")
        assert window.next_step(timeout=30) is not None
        window.tap("z")
        window.wait_for("episode 1: discarded")
        # episode 2 (seed 1): drive the tip to the needle, take the screenshot, keep the episode with Enter
        window.drive_to_goal(*_start_goals(1))
        time.sleep(1.0)
        shot = ImageGrab.grab(xdisplay=display)
        window.tap("Return")
        recorder.wait(timeout=30)
    finally:
        recorder.kill()
        server.terminate()
        server.wait()
    output = "".join(window.output)
    assert recorder.returncode == 0, output
    assert "episode 1: discarded" in output and "episode 2: kept" in output and "kept 1/1" in output, output
    demos = Demonstrations.load(out)
    assert len(demos) == 1 and demos[0].succeeded
    assert demos.metadata["produced_by"]["source"] == "keyboard teleoperation"
    # the window shows the scene, not a blank or wireframe picture: the table and floor give many grey levels
    window_area = shot.crop((0, 0, 1024, 768))
    assert np.asarray(window_area.convert("L"), dtype=float).std() > 20
    if os.environ.get("SB3_DEX_RECORD_SCREENSHOT"):
        window_area.resize((768, 576), Image.LANCZOS).save(os.environ["SB3_DEX_RECORD_SCREENSHOT"])


def test_keyboard_recording_without_a_display_says_so(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("DISPLAY is how Linux finds the X server")
    assert main(["record", "--env", "NeedleReach-v0", "-o", str(tmp_path / "x.npz")]) == 2
    assert "needs a display" in capsys.readouterr().err
