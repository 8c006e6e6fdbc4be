"""Recording demonstrations by hand (keyboard teleoperation in the PyBullet GUI) or from any controller.

CLI: ``python -m sb3_dex.demos record --env NeedlePick-v0 -n 20 -o demos.npz`` opens the task's PyBullet window
and records what you do with the keyboard; ``--controller module:function`` records a controller instead.

The recorder is split so that its logic runs without a display: :func:`record_demonstrations` runs episodes with
any :class:`Controller` (keep only successful ones, discard on request, stop on request), and
:class:`KeyboardTeleop` turns PyBullet keyboard events, from any source, into actions and commands. Only
:func:`record_with_keyboard` needs the GUI.

Default key map (:class:`KeyMap`; axes in the task's world frame, one press moves one env step, holding repeats):

=================  ==============================================
key                effect
=================  ==============================================
Up / Down          +x / -x (action 0 of the active arm)
Left / Right       +y / -y (action 1)
``=`` / ``-``      up / down, +z / -z (action 2)
``[`` / ``]``      yaw + / - (action 3)
space              open / close the jaw (PSM action 4)
``1``, ``2``       drive arm 1 or arm 2 (two-arm tasks)
Enter              end the episode now (kept if it succeeded)
``z``              discard the episode and start the next
``x``              stop recording (the episodes kept so far are saved)
=================  ==============================================

Letters such as ``w`` or ``a`` are avoided: the PyBullet window toggles its wireframe and bounding-box views on
them whatever ``COV_ENABLE_KEYBOARD_SHORTCUTS`` says. Backspace, Delete and Page Up/Down never reach
``getKeyboardEvents`` from PyBullet's X11 window, and Escape closes it. The simulation waits while no key is held,
so time limits count your moves, not your thinking.
"""

from __future__ import annotations

import argparse
import enum
import importlib
import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_dex.demos.collect import _env_name, _jsonable, _progress, _versions
from sb3_dex.demos.dataset import DemoError, Demonstrations, Episode, _as_observations, space_description

#: PyBullet's keyboard event flags (``pybullet.KEY_IS_DOWN`` etc.), repeated so that the logic needs no pybullet
KEY_IS_DOWN, KEY_WAS_TRIGGERED, KEY_WAS_RELEASED = 1, 2, 4
#: PyBullet's key codes of the keys that are not characters (``pybullet.B3G_UP_ARROW`` etc.)
UP, DOWN, LEFT, RIGHT, RETURN = 65297, 65298, 65295, 65296, 65309


class Command(enum.Enum):
    """What a controller may answer instead of an action."""

    #: no action yet (no key held): ask again, the env does not step
    WAIT = "wait"
    #: end the episode now; it is kept if it succeeded
    FINISH = "finish"
    #: throw the episode away
    DISCARD = "discard"
    #: stop recording; the episodes kept so far are returned
    QUIT = "quit"


class Controller(Protocol):
    """Drives the env while recording."""

    def reset(self, obs: Any) -> None:
        """Called with the first observation of every episode."""

    def act(self, obs: Any) -> np.ndarray | Command:
        """The action for ``obs`` (the observation the env last returned), or a :class:`Command`."""


class CallableController:
    """Adapts a plain callable ``fn(obs) -> action`` to :class:`Controller`.

    If ``fn`` has a ``reset()`` method (e.g. an instance of a class with ``__call__``), it is called before every
    episode, so stateful controllers can clear their plan.

    :param fn: the controller
    """

    def __init__(self, fn: Callable[[Any], Any]):
        self.fn = fn

    def reset(self, obs: Any) -> None:
        reset = getattr(self.fn, "reset", None)
        if callable(reset):
            reset()

    def act(self, obs: Any) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=np.float32)


def load_controller(spec: str) -> Callable[[Any], Any]:
    """Import ``"package.module:name"`` (``name`` may be dotted: ``module:Class.method`` or ``module:instance``)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"a controller is given as module:function, got {spec!r}")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"{spec} is a {type(obj).__name__}, not a callable controller")
    return obj


# -------------------------------------------------------------------------------------------------- recording
@dataclass
class Progress:
    """Where the recording stands, reported after every episode.

    :param kept: episodes kept so far
    :param wanted: episodes asked for
    :param attempts: episodes started so far
    :param outcome: what happened to the last episode: ``"kept"``, ``"failed"`` (not successful, not kept),
        ``"discarded"`` or ``"stopped"``
    :param steps: steps of the last episode
    """

    kept: int
    wanted: int
    attempts: int
    outcome: str
    steps: int

    def __str__(self) -> str:
        return f"episode {self.attempts}: {self.outcome} after {self.steps} steps; kept {self.kept}/{self.wanted}"


def record_demonstrations(
    env: gym.Env,
    controller: Controller,
    n_episodes: int,
    seed: int = 0,
    require_success: bool | None = None,
    max_attempts: int | None = None,
    on_episode: Callable[[Progress], None] | None = None,
    on_step: Callable[[int, Any, dict[str, Any]], None] | None = None,
    source: str = "controller",
) -> Demonstrations:
    """Run episodes with ``controller`` and keep ``n_episodes`` of them.

    Episode ``i`` resets with ``seed + i``. An episode ends when the env terminates or truncates, or when the
    controller answers :attr:`Command.FINISH`; it is kept unless the controller answered :attr:`Command.DISCARD`
    or it never succeeded (where the env reports ``info["is_success"]`` and ``require_success`` allows).

    :param env: the env (with a time limit)
    :param controller: what drives the env
    :param n_episodes: episodes to keep
    :param seed: seed of the first episode
    :param require_success: keep only episodes that succeeded at some step; ``None``: if the env reports success
    :param max_attempts: stop with :class:`DemoError` after this many episodes (default: no limit)
    :param on_episode: called after every episode (progress display)
    :param on_step: called after every env step with the episode's step count, the observation and the info
    :param source: recorded as ``produced_by.source`` in the metadata
    :return: the kept episodes (fewer than asked if the controller answered :attr:`Command.QUIT`)
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    kept: list[Episode] = []
    attempts = discarded = 0
    stopped = False
    while len(kept) < n_episodes and not stopped:
        if max_attempts is not None and attempts >= max_attempts:
            raise DemoError(
                f"only {len(kept)} of {attempts} recorded episodes were kept, fewer than the {n_episodes} asked for"
            )
        episode, ending = _run_episode(env, controller, seed + attempts, on_step)
        attempts += 1
        stopped = ending is Command.QUIT
        if require_success is None and episode is not None:
            require_success = episode.successes is not None
        if episode is None or ending is Command.DISCARD:
            outcome = "stopped" if stopped else "discarded"
            discarded += ending is Command.DISCARD
        elif require_success and not episode.succeeded:
            outcome = "failed"
        else:
            kept.append(episode)
            outcome = "kept"
        if on_episode is not None:
            on_episode(Progress(len(kept), n_episodes, attempts, outcome, 0 if episode is None else len(episode)))
    if not kept:
        raise DemoError("recording stopped before any episode was kept")
    spec = env.spec
    metadata = {
        "env_id": spec.id if spec is not None else None,
        "env_kwargs": _jsonable(spec.kwargs if spec is not None else {}),
        "observation_space": space_description(env.observation_space),
        "action_space": space_description(env.action_space),
        "produced_by": {
            "source": source,
            "seed": seed,
            "attempts": attempts,
            "discarded": discarded,
            "require_success": bool(require_success),
        },
        "versions": _versions(),
    }
    return Demonstrations(kept, metadata)


def _run_episode(
    env: gym.Env, controller: Controller, seed: int, on_step: Callable[[int, Any, dict[str, Any]], None] | None
) -> tuple[Episode | None, Command | None]:
    """One episode; the episode is None if no step was made, the command is what ended it (None: the env)."""
    obs, info = env.reset(seed=seed)
    controller.reset(obs)
    observations, actions, rewards, terms, truncs, successes = [obs], [], [], [], [], []
    reports_success = "is_success" in info
    ending: Command | None = None
    while True:
        decision = controller.act(obs)
        if decision is Command.WAIT:
            continue
        if isinstance(decision, Command):
            ending = decision
            break
        obs, reward, terminated, truncated, info = env.step(decision)
        observations.append(obs)
        actions.append(np.asarray(decision, dtype=np.float32))
        rewards.append(reward)
        terms.append(terminated)
        truncs.append(truncated)
        reports_success = reports_success or "is_success" in info
        successes.append(float(info.get("is_success", 0.0)))
        if on_step is not None:
            on_step(len(actions), obs, info)
        if terminated or truncated:
            break
    if not actions:
        return None, ending
    if ending is Command.FINISH:
        # cut short by the user: like a time limit, not a terminal state
        truncs[-1] = True
    episode = Episode(
        # the list of observations stacked as Episode itself would (dicts of arrays for goal envs)
        _as_observations(observations),
        np.stack(actions),
        np.array(rewards),
        np.array(terms),
        np.array(truncs),
        np.array(successes) if reports_success else None,
    )
    return episode, ending


# --------------------------------------------------------------------------------------------------- keyboard
@dataclass(frozen=True)
class KeyMap:
    """Keys of :class:`KeyboardTeleop`, as PyBullet key codes (``ord(char)`` for characters).

    :param axes: (increase, decrease) keys of each motion action of an arm, in action order (Δx, Δy, Δz, yaw)
    :param jaw: toggles the jaw between open and closed
    :param arms: select arm 1, arm 2, ... of multi-arm tasks
    :param finish: end the episode now
    :param discard: discard the episode
    :param quit: stop recording
    """

    axes: tuple[tuple[int, int], ...] = ((UP, DOWN), (LEFT, RIGHT), (ord("="), ord("-")), (ord("["), ord("]")))
    jaw: int = ord(" ")
    arms: tuple[int, ...] = (ord("1"), ord("2"))
    finish: int = RETURN
    discard: int = ord("z")
    quit: int = ord("x")


class KeyboardTeleop:
    """Turns keyboard events into actions: a :class:`Controller` for :func:`record_demonstrations`.

    Each :meth:`act` reads the events once. A motion key that is held, or was pressed since the last read (a tap
    between two reads arrives as a release alone), drives its action at ``±speed``; without motion or a jaw toggle
    the answer is :attr:`Command.WAIT`. Actions are paced to one per ``step_interval`` seconds, so holding a key
    moves the arm at a steady rate.

    :param action_space: the env's action space
    :param events: returns the keyboard events since the last call, ``{key code: flags}`` as
        ``pybullet.getKeyboardEvents`` does
    :param keymap: the keys
    :param arm_dim: actions per arm (default: 5, a PSM's Δx, Δy, Δz, yaw, jaw, when the action size is a multiple
        of 5, else the whole action, e.g. an ECM's)
    :param speed: magnitude of a motion action (0.3: 3 mm per step on the PSM tasks, finer than their 5 mm success
        threshold)
    :param step_interval: seconds between actions while a key is held
    :param poll_interval: seconds to sleep while waiting for a key
    :param sleep: the sleep function (replaced in tests)
    :param clock: the clock (replaced in tests)
    """

    def __init__(
        self,
        action_space: spaces.Box,
        events: Callable[[], Mapping[int, int]],
        keymap: KeyMap | None = None,
        arm_dim: int | None = None,
        speed: float = 0.3,
        step_interval: float = 0.2,
        poll_interval: float = 0.02,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.action_dim = int(np.prod(action_space.shape))
        self.arm_dim = arm_dim or (5 if self.action_dim % 5 == 0 else self.action_dim)
        if self.action_dim % self.arm_dim:
            raise ValueError(f"arm_dim {self.arm_dim} does not divide the action size {self.action_dim}")
        self.n_arms = self.action_dim // self.arm_dim
        self.has_jaw = self.arm_dim == 5
        self.events = events
        self.keymap = keymap or KeyMap()
        self.speed = speed
        self.step_interval = step_interval
        self.poll_interval = poll_interval
        self.sleep = sleep
        self.clock = clock
        self.arm = 0
        self.jaw_open = [True] * self.n_arms
        self._last_step = -np.inf
        self._down: set[int] = set()

    def reset(self, obs: Any) -> None:
        self.arm = 0
        self.jaw_open = [True] * self.n_arms

    def act(self, obs: Any) -> np.ndarray | Command:
        events = self.events()
        tapped = {key for key, flags in events.items() if flags & KEY_WAS_RELEASED and key not in self._down}
        pressed = {key for key, flags in events.items() if flags & KEY_WAS_TRIGGERED} | tapped
        held = {key for key, flags in events.items() if flags & (KEY_IS_DOWN | KEY_WAS_TRIGGERED)} | tapped
        self._down = {key for key, flags in events.items() if flags & KEY_IS_DOWN}
        km = self.keymap
        for key, command in ((km.quit, Command.QUIT), (km.discard, Command.DISCARD), (km.finish, Command.FINISH)):
            if key in pressed:
                return command
        for i, key in enumerate(km.arms[: self.n_arms]):
            if key in pressed:
                self.arm = i
        toggled = self.has_jaw and km.jaw in pressed
        if toggled:
            self.jaw_open[self.arm] = not self.jaw_open[self.arm]
        action = np.zeros(self.action_dim, dtype=np.float32)
        n_motion = self.arm_dim - 1 if self.has_jaw else self.arm_dim
        offset = self.arm * self.arm_dim
        for i, (plus, minus) in enumerate(km.axes[:n_motion]):
            action[offset + i] = self.speed * ((plus in held) - (minus in held))
        if self.has_jaw:
            for arm in range(self.n_arms):
                action[arm * self.arm_dim + 4] = 1.0 if self.jaw_open[arm] else -1.0
        if not toggled and not np.any(action[offset : offset + n_motion]):
            self.sleep(self.poll_interval)
            return Command.WAIT
        wait = self._last_step + self.step_interval - self.clock()
        if wait > 0:
            self.sleep(wait)
        self._last_step = self.clock()
        return action

    def describe(self) -> str:
        """A one-line state summary for the display."""
        jaws = [f"arm {i + 1} jaw {'open' if o else 'closed'}" for i, o in enumerate(self.jaw_open)] if self.has_jaw else []
        active = f"driving arm {self.arm + 1}" if self.n_arms > 1 else ""
        return " | ".join(part for part in (active, *jaws) if part)


KEY_HELP = (
    "keys: Up/Down +x/-x | Left/Right +y/-y | =/- up/down | [/] yaw | space jaw | 1/2 arm | "
    "Enter end episode | z discard | x stop"
)


def record_with_keyboard(
    env_id: str,
    n_episodes: int,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    require_success: bool | None = None,
    step_interval: float = 0.2,
    speed: float = 0.3,
    keymap: KeyMap | None = None,
    verbose: bool = False,
    out: Any = sys.stdout,
) -> Demonstrations:
    """Open the task in the PyBullet GUI and record keyboard teleoperation (key map: see the module docstring).

    Needs a display (on Linux, ``DISPLAY``; else a RuntimeError). PyBullet's own keyboard shortcuts are switched off
    where PyBullet allows it, and the key map avoids the letters it keeps. Progress is printed and shown in the
    window.

    :param env_id: a task id (made with ``render_mode="human"``)
    :param n_episodes: episodes to keep
    :param seed: seed of the first episode
    :param env_kwargs: keyword arguments of ``gym.make``
    :param require_success: keep only successful episodes (default: if the env reports success)
    :param step_interval: seconds per env step while a key is held
    :param speed: magnitude of a motion action
    :param keymap: the keys
    :param verbose: also print every step (goal envs: the achieved and desired goals)
    :param out: where progress is printed
    :return: the kept episodes
    """
    import pybullet as pb

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        # PyBullet's GUI ends the whole process when it finds no X server: say so first
        raise RuntimeError(
            "keyboard recording opens a PyBullet window and needs a display (DISPLAY is not set): run it on a desktop "
            "or under xvfb-run, or record a controller with --controller module:function"
        )
    env = gym.make(env_id, render_mode="human", **(env_kwargs or {}))
    try:
        client = _gui_client(env)
        pb.configureDebugVisualizer(pb.COV_ENABLE_KEYBOARD_SHORTCUTS, 0, physicsClientId=client)
        assert isinstance(env.action_space, spaces.Box)
        teleop = KeyboardTeleop(
            env.action_space,
            lambda: pb.getKeyboardEvents(physicsClientId=client),
            keymap=keymap,
            speed=speed,
            step_interval=step_interval,
        )
        overlay = _Overlay(pb, client, env)
        status = {"kept": 0}

        def on_step(step: int, obs: Any, info: dict[str, Any]) -> None:
            parts = [f"kept {status['kept']}/{n_episodes}", f"step {step}"]
            goals = _goals(obs)
            if goals is not None:
                parts.append(f"goal distance {np.linalg.norm(goals[1] - goals[0]):.3f}")
            success = "SUCCESS: Enter keeps it" if info.get("is_success") else ""
            overlay.show(" | ".join(parts), " | ".join(part for part in (success, teleop.describe()) if part))
            if verbose:
                where = "" if goals is None else f" achieved_goal {goals[0].tolist()} desired_goal {goals[1].tolist()}"
                print(f"step {step}:{where} success {float(info.get('is_success', 0.0))}", file=out, flush=True)

        def on_episode(progress: Progress) -> None:
            status["kept"] = progress.kept
            print(progress, file=out, flush=True)
            overlay.show(f"kept {progress.kept}/{n_episodes} | last episode {progress.outcome} | press a key to go on")

        print(f"recording {n_episodes} episodes of {_env_name(env)} in the PyBullet window; {KEY_HELP}", file=out, flush=True)
        overlay.show(f"kept 0/{n_episodes} | press a key to start (key map: see the terminal)")
        return record_demonstrations(
            env,
            teleop,
            n_episodes,
            seed=seed,
            require_success=require_success,
            on_episode=on_episode,
            on_step=on_step,
            source="keyboard teleoperation",
        )
    finally:
        env.close()


def _goals(obs: Any) -> tuple[np.ndarray, np.ndarray] | None:
    if isinstance(obs, dict) and "achieved_goal" in obs and "desired_goal" in obs:
        return np.asarray(obs["achieved_goal"], dtype=float), np.asarray(obs["desired_goal"], dtype=float)
    return None


def _gui_client(env: gym.Env) -> int:
    sim = getattr(env.unwrapped, "sim", None)
    client = getattr(sim, "client", None)
    if client is None or not getattr(sim, "gui", False):
        raise DemoError(f"{_env_name(env)} has no PyBullet GUI world (render_mode='human'): keyboard recording needs one")
    return int(client)


class _Overlay:
    """Two lines of text in the PyBullet window, above the goal, and a camera that looks at the goal."""

    def __init__(self, pb: Any, client: int, env: gym.Env):
        self.pb, self.client, self.items = pb, client, [-1, -1]
        obs, _ = env.reset()
        goal = obs.get("desired_goal") if isinstance(obs, dict) else None
        scale = float(getattr(env.unwrapped, "scaling", 1.0))
        anchor = np.array([0.0, 0.0, 0.5 * scale])
        if goal is not None and np.shape(goal) == (3,):
            anchor = np.asarray(goal, dtype=float)
            pb.resetDebugVisualizerCamera(0.32 * scale, 90.0, -30.0, anchor.tolist(), physicsClientId=client)
        self.anchors = [(anchor + np.array([0.0, 0.0, h * scale])).tolist() for h in (0.12, 0.105)]

    def show(self, text: str, detail: str = "") -> None:
        for i, line in enumerate((text, detail)):
            self.items[i] = self.pb.addUserDebugText(
                line,
                self.anchors[i],
                textColorRGB=[0.1, 0.1, 0.1],
                textSize=1.3,
                replaceItemUniqueId=self.items[i],
                physicsClientId=self.client,
            )


# -------------------------------------------------------------------------------------------------------- CLI
def add_record_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``record`` command to ``python -m sb3_dex.demos``."""
    record = subparsers.add_parser(
        "record",
        help="record demonstrations by keyboard teleoperation in the PyBullet GUI, or from a controller",
        description=f"Keyboard teleoperation (needs a display): {KEY_HELP}. Only successful episodes are kept.",
    )
    record.add_argument("--env", required=True, help="gymnasium id, e.g. NeedlePick-v0")
    record.add_argument("-n", "--n-episodes", type=int, default=20, help="episodes to keep (default 20)")
    record.add_argument("-o", "--output", required=True, help="output .npz file")
    record.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    record.add_argument("--env-kwargs", type=json.loads, default={}, help="JSON dict of gym.make keyword arguments")
    record.add_argument(
        "--controller", default=None, help="module:function called as function(obs) -> action, instead of the keyboard"
    )
    record.add_argument("--keep-failures", action="store_true", help="keep episodes that never succeeded")
    record.add_argument(
        "--step-interval", type=float, default=0.2, help="keyboard: seconds per env step while a key is held (default 0.2)"
    )
    record.add_argument("--speed", type=float, default=0.3, help="keyboard: magnitude of a motion action (default 0.3)")
    record.add_argument("-v", "--verbose", action="store_true", help="keyboard: print every step")
    record.add_argument("--gym-packages", nargs="*", default=[], help="extra modules to import (they register envs)")
    return record


def run_record(args: argparse.Namespace) -> int:
    """Run the ``record`` command; the exit status is 2 for bad usage or data."""
    import surgical_envs  # noqa: F401  (registers the tasks)

    try:
        for module in args.gym_packages:
            importlib.import_module(module)
        if args.n_episodes < 1:
            raise ValueError(f"-n must be at least 1, got {args.n_episodes}")
        require_success = False if args.keep_failures else None
        if args.controller is None:
            demos = record_with_keyboard(
                args.env,
                args.n_episodes,
                seed=args.seed,
                env_kwargs=args.env_kwargs,
                require_success=require_success,
                step_interval=args.step_interval,
                speed=args.speed,
                verbose=args.verbose,
            )
        else:
            controller = CallableController(load_controller(args.controller))
            env = gym.make(args.env, **args.env_kwargs)
            try:
                bar = _progress(args.n_episodes, f"record {args.env}", True)
                demos = record_demonstrations(
                    env,
                    controller,
                    args.n_episodes,
                    seed=args.seed,
                    require_success=require_success,
                    max_attempts=10 * args.n_episodes,
                    on_episode=lambda progress: bar.update(progress.outcome == "kept"),
                    source=f"controller {args.controller}",
                )
                bar.close()
            finally:
                env.close()
        demos.save(args.output)
    except (DemoError, ValueError, ImportError, RuntimeError, gym.error.Error) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"saved {demos.describe()} to {args.output}")
    return 0
