"""What every off-policy algorithm of the project shares: the normaliser's statistics and the buffer handling.

:class:`NormalizedOffPolicyMixin` sits in front of an SB3 off-policy algorithm whose policy has the built-in
observation normaliser (:class:`~sb3_dex.normalization.NormalizedInputMixin`, e.g. the policies of
:mod:`sb3_dex.common.policies`) and adds: the normaliser's statistics (updated from the replay buffer once per
``train``, as the reference does once per episode), a HER buffer for goal envs by default, the sparse-reward clip of
the critic target, a buffer that waits for an env when the model is loaded without one, saying out loud what it does
on the user's behalf (e.g. running on the CPU when CUDA was asked for), the shared SB3 hyperparameters checked at
construction (one-line ``ValueError``), and ``save``/``save_replay_buffer`` written atomically (a killed save leaves
the previous file).

It also holds what the two update loops of both algorithm families share (``update_loop``):

* ``"fast"`` (default) draws the minibatches of many gradient steps in one go (one index draw, one HER relabelling,
  one ``compute_reward``, one normalisation; each minibatch has the distribution SB3 would draw it from, but the
  random stream differs), uses the fused Adam kernel and one fused Polyak update, and picks exploration actions
  without SB3's ``predict`` (:meth:`NormalizedOffPolicyMixin._sample_action`).
* ``"reference"`` draws each minibatch when its step comes, with SB3's own sampling calls, optimiser settings and
  Polyak update, and acts through ``predict``: with the same seed and no extra terms it reproduces SB3's TD3, DDPG
  and SAC (+ HER) bit for bit.

Both loops compute the normalised state of a minibatch once (:meth:`NormalizedOffPolicyMixin._as_states`); the
networks read it directly (:mod:`sb3_dex.common.critics`), not through their features extractor at every call.

The set-up at construction has one path. Every class between an algorithm and SB3's (this mixin,
:class:`~sb3_dex.common.demo_learning.DemoLearningMixin`, ...) takes its own keyword arguments in its ``__init__``,
passes the others on with ``super().__init__``, and sets up and checks its part when SB3's constructor has run; an
algorithm passes all its arguments to ``super().__init__`` (with ``_init_setup_model=False``, SB3's convention for a
subclass with attributes of its own) and calls ``_setup_model`` at the end of its ``__init__``. The MRO runs each part
once, and no class needs to know what its bases set up.
"""

from __future__ import annotations

import inspect
import logging
import os
import pathlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import obs_as_tensor, polyak_update
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
from torch.utils._foreach_utils import _get_fused_kernels_supported_devices

from sb3_dex.buffers import Samples, check_goal_space, sample_minibatches
from sb3_dex.common.checks import check_choice, check_int, check_real, check_seed
from sb3_dex.fileio import atomic_write

TargetClip = Literal["auto"] | tuple[float, float] | None
UpdateLoop = Literal["fast", "reference"]
#: what the minibatches of one or more gradient steps are drawn as (a ``Minibatch``, a list of sample batches)
Drawn = TypeVar("Drawn")
#: the most gradient steps whose minibatches the fast loop draws in one go (AWAC's 25 000 offline steps come in
#: pieces of this many, so that their rows fit in memory)
DRAW_CHUNK = 1000

logger = logging.getLogger("sb3_dex")
_said = {"cpu": False}


def is_goal_space(observation_space: spaces.Space | None) -> bool:
    """Whether the observations are goal dicts (HER applies)."""
    return isinstance(observation_space, spaces.Dict) and "desired_goal" in observation_space.spaces


class NormalizedOffPolicyMixin:
    """Normaliser statistics, target clip and buffer handling for SB3 off-policy algorithms.

    Put it before the SB3 algorithm in the bases (``class NormalizedSAC(NormalizedOffPolicyMixin, SAC)``); its
    ``__init__`` takes the arguments below and passes the others to the algorithm's constructor (see the module
    docstring). ``train`` first calls :meth:`_start_training` (or at least :meth:`_update_normalizer`).
    Its policy must have a ``normalizer`` (:class:`~sb3_dex.normalization.NormalizedInputMixin`).

    :param args: the positional arguments of the SB3 algorithm's constructor (``policy``, ``env``, ...)
    :param target_clip: clip of the critic target: ``"auto"`` uses ``[-target_bound/(1-γ), 0]`` when all rewards seen
        before the first update are sparse in {-1, 0}, and no clip otherwise; a ``(low, high)`` pair; or ``None``
    :param update_loop: ``"fast"`` or ``"reference"`` (see the module docstring)
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"`` (a CUDA device asked for but missing is reported)
    :param kwargs: the keyword arguments of the SB3 algorithm's constructor
    """

    #: the sparse-reward clip of the critic target is ``[-target_bound / (1 - γ), 0]``: 1 is the range of returns of
    #: rewards in {-1, 0} (the reference's DDPG); DEX widens it to 5 for its guidance penalty
    target_bound: ClassVar[float] = 1.0

    # attributes of the SB3 algorithm this mixin is combined with
    policy: Any
    replay_buffer: Any
    replay_buffer_class: type | None
    replay_buffer_kwargs: dict[str, Any]
    env: Any
    observation_space: spaces.Space
    action_space: spaces.Space
    _vec_normalize_env: VecNormalize | None
    gamma: float
    tau: float
    batch_size: int
    learning_starts: int
    gradient_steps: int
    seed: int | None
    verbose: int
    device: th.device
    buffer_size: int
    n_envs: int
    optimize_memory_usage: bool
    _online_parameters: list[th.Tensor]
    _target_parameters: list[th.Tensor]

    def __init__(
        self,
        *args: Any,
        target_clip: TargetClip = None,
        update_loop: UpdateLoop = "fast",
        device: th.device | str = "auto",
        **kwargs: Any,
    ) -> None:
        if update_loop not in ("fast", "reference"):
            raise ValueError(f"update_loop must be 'fast' or 'reference', got {update_loop!r}")
        self.update_loop = update_loop
        super().__init__(*args, device=device, **kwargs)  # type: ignore[call-arg]
        self._check_off_policy_arguments()
        self.target_clip = _checked_target_clip(target_clip)
        self._target_clip_range: tuple[float, float] | None = None
        self._target_clip_decided = False
        self._normalized_upto = 0
        _report_device(device, type(self).__name__)

    def _check_off_policy_arguments(self) -> None:
        """The SB3 hyperparameters every algorithm of the project shares, checked before anything is built: SB3
        itself accepts most bad values and fails (or silently misbehaves) only at the first update."""
        check_real("gamma", self.gamma, 0.0, 1.0, high_open=True)
        check_real("tau", self.tau, 0.0, 1.0, low_open=True)
        check_int("buffer_size", self.buffer_size, minimum=1)
        check_int("batch_size", self.batch_size, minimum=1)
        check_int("learning_starts", self.learning_starts, minimum=0)
        check_int("gradient_steps", self.gradient_steps, minimum=1, also=(-1,))
        check_int("n_steps", getattr(self, "n_steps", 1), minimum=1)
        check_int("stats_window_size", self._stats_window_size, minimum=1)  # type: ignore[attr-defined]
        check_seed("seed", self.seed)
        _check_train_freq(self.train_freq)  # type: ignore[attr-defined]
        # only where the user sets it: an algorithm without gradient steps (VINN) passes 0 itself
        if not callable(self.learning_rate) and "learning_rate" in inspect.signature(type(self).__init__).parameters:  # type: ignore[attr-defined]
            check_real("learning_rate", self.learning_rate, 0.0, low_open=True)  # type: ignore[attr-defined]
        # TD3-family arguments, where the algorithm has them
        if hasattr(self, "policy_delay"):
            check_int("policy_delay", self.policy_delay, minimum=1)
        for name in ("target_policy_noise", "target_noise_clip"):
            if hasattr(self, name):
                check_real(name, getattr(self, name), 0.0)

    # ------------------------------------------------------------------------------------------- buffers
    def _default_replay_buffer_class(self, goal_env: bool) -> type[ReplayBuffer] | None:
        """The buffer used when ``replay_buffer_class=None``: HER for goal envs, else SB3's choice."""
        return HerReplayBuffer if goal_env else None

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None and self.observation_space is not None:
            self.replay_buffer_class = self._default_replay_buffer_class(is_goal_space(self.observation_space))
        if self.replay_buffer_class is not None and issubclass(self.replay_buffer_class, HerReplayBuffer):
            check_goal_space(self.observation_space)
        # A HER buffer needs the env: without one (e.g. `DEX.load(path)` for prediction), defer it to `set_env`
        deferred = self.env is None and self.replay_buffer is None
        if deferred:
            self.replay_buffer = _DEFERRED
        super()._setup_model()  # type: ignore[misc]
        if deferred:
            self.replay_buffer = None

    def save(
        self,
        path: str | pathlib.Path | Any,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """SB3's ``save``, written atomically: a crash or kill while saving leaves the previous file intact.

        :param path: file (``.zip`` is added when it has no suffix, as SB3 does) or binary file object
        :param exclude: names of parameters to leave out, in addition to the default ones
        :param include: names of parameters to keep that are left out by default
        """
        if not isinstance(path, (str, os.PathLike)):
            super().save(path, exclude, include)  # type: ignore[misc]
            return
        with atomic_write(_with_suffix(path, "zip")) as handle:
            super().save(handle, exclude, include)  # type: ignore[misc]

    def save_replay_buffer(self, path: str | pathlib.Path | Any) -> None:
        """SB3's ``save_replay_buffer``, written atomically (``.pkl`` is added when the path has no suffix).

        :param path: file or binary file object
        """
        if not isinstance(path, (str, os.PathLike)):
            super().save_replay_buffer(path)  # type: ignore[misc]
            return
        with atomic_write(_with_suffix(path, "pkl")) as handle:
            super().save_replay_buffer(handle)  # type: ignore[misc]

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)  # type: ignore[misc]
        if self.replay_buffer is None:
            self.replay_buffer = self._make_replay_buffer()
        elif isinstance(self.replay_buffer, HerReplayBuffer) and self.replay_buffer.env is None:
            self.replay_buffer.set_env(self.env)

    def _make_replay_buffer(self) -> ReplayBuffer:
        kwargs = dict(self.replay_buffer_kwargs)
        assert self.replay_buffer_class is not None
        if issubclass(self.replay_buffer_class, HerReplayBuffer):
            kwargs["env"] = self.env
        return self.replay_buffer_class(
            self.buffer_size,
            self.observation_space,
            self.action_space,
            device=self.device,
            n_envs=self.n_envs,
            optimize_memory_usage=self.optimize_memory_usage,
            **kwargs,
        )

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        if self._vec_normalize_env is not None and bool(self.policy.normalizer.enabled):
            self.policy.normalizer.set_enabled(False)
            logger.info("%s: the env is wrapped in VecNormalize, so the policy's own normaliser is off.", type(self).__name__)
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_online_parameters", "_target_parameters"]  # type: ignore[misc]

    # ------------------------------------------------------------------------------------------ training
    def _start_training(self, optimizers: list[th.optim.Optimizer]) -> None:
        """What every ``train()`` does first: training mode, learning-rate schedule, normaliser statistics, and in
        the fast loop the fused Adam kernel."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(optimizers)  # type: ignore[attr-defined]
        self._update_normalizer()
        if self.update_loop == "fast":
            self._use_fused_optimizers(optimizers)

    def _use_fused_optimizers(self, optimizers: list[th.optim.Optimizer]) -> None:
        """Switch fresh Adam optimisers to the fused kernel (one call for all parameters instead of a loop over them).

        Only before their first step: the state of a loaded, unfused optimiser keeps its own layout.
        """
        if self.device.type not in _get_fused_kernels_supported_devices():
            return
        for optimizer in optimizers:
            if not isinstance(optimizer, (th.optim.Adam, th.optim.AdamW)) or optimizer.state:
                continue
            for group in optimizer.param_groups:
                if group.get("foreach") is None and group.get("fused") is None and not group.get("differentiable"):
                    group["fused"] = True

    def _soft_update(self) -> None:
        """Polyak-average ``_online_parameters`` into ``_target_parameters`` (listed once by the algorithm: walking
        the modules for them at every soft update costs more than the update itself)."""
        if self.update_loop == "reference":
            polyak_update(self._online_parameters, self._target_parameters, self.tau)
        else:
            with th.no_grad():
                th._foreach_lerp_(self._target_parameters, self._online_parameters, self.tau)

    def _minibatches(
        self,
        n_steps: int,
        draw: Callable[[int], Drawn],
        take: Callable[[Drawn, int, int], Drawn],
    ) -> Iterator[Drawn]:
        """The data of each of ``n_steps`` gradient steps: ``draw(n)`` gives that of ``n`` steps stacked along the rows,
        ``take(drawn, n, i)`` the ``i``-th step's part of it. Drawn for all steps in one go (fast; at most
        :data:`DRAW_CHUNK` steps at a time), or one step at a time as SB3 draws it (reference)."""
        size = DRAW_CHUNK if self.update_loop == "fast" else 1
        for start in range(0, n_steps, size):
            n_batches = min(size, n_steps - start)
            drawn = draw(n_batches)
            for index in range(n_batches):
                yield take(drawn, n_batches, index) if n_batches > 1 else drawn

    def _sample_replay(self, n_batches: int, batch_size: int) -> Samples:
        """``n_batches`` replay minibatches stacked along the rows: all drawn in one go (fast), or SB3's one
        ``sample()`` call (reference, ``n_batches`` = 1)."""
        assert self.replay_buffer is not None
        if self.update_loop == "reference":
            return self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[no-any-return]
        return sample_minibatches(self.replay_buffer, n_batches, batch_size, self._vec_normalize_env)

    def _as_states(self, samples: Any) -> Any:
        """``samples`` with observations and next observations replaced by the networks' input, the normalised
        ``observation ‖ desired_goal`` state: normalised once for every step, not in each network call."""
        with th.no_grad():
            states = self.policy.state(samples.observations), self.policy.state(samples.next_observations)
        return samples._replace(observations=states[0], next_observations=states[1])

    # --------------------------------------------------------------------------------------------- acting
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's exploration action (the actor's action, or SAC's sample, plus noise, clipped) without ``predict``'s
        per-step costs: it walks every module to set evaluation mode and deep-copies the observation at each env step,
        and it unscales the actor's output only for this method to scale it back."""
        warm_up = self.num_timesteps < learning_starts  # type: ignore[attr-defined]
        if self.update_loop == "reference" or warm_up or not isinstance(self.action_space, spaces.Box):
            return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc,no-any-return]
        if self.policy.training:
            self.policy.set_training_mode(False)
        with th.no_grad():
            observations = obs_as_tensor(self._last_obs, self.device)  # type: ignore[attr-defined]
            scaled_action = self._acting_actor()(observations).cpu().numpy()
        return self._with_noise(scaled_action, action_noise)

    def _acting_actor(self) -> Any:
        """The network that explores: the actor, or the one its policy acts with (:attr:`DEXPolicy.acting_actor`)."""
        return getattr(self.policy, "acting_actor", self.actor)  # type: ignore[attr-defined]

    def _with_noise(self, scaled_action: np.ndarray, action_noise: ActionNoise | None) -> tuple[np.ndarray, np.ndarray]:
        """The exploration action around ``scaled_action`` (in [-1, 1]): noise added and clipped, and unscaled."""
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled_action), scaled_action

    def _update_normalizer(self) -> None:
        """Add the observations stored since the last call to the statistics (call once per ``train``: the reference
        updates its normaliser once per episode, before the gradient steps)."""
        buffer = self.replay_buffer
        assert buffer is not None
        n_new = (buffer.pos - self._normalized_upto) % buffer.buffer_size
        if n_new:
            rows = (self._normalized_upto + np.arange(n_new)) % buffer.buffer_size
            obs = buffer.next_observations
            if isinstance(obs, dict):
                self.policy.normalizer.update({key: value[rows].reshape(-1, *value.shape[2:]) for key, value in obs.items()})
            else:
                self.policy.normalizer.update(obs[rows].reshape(-1, *obs.shape[2:]))
        self._normalized_upto = buffer.pos

    def _critic_target_clip(self) -> tuple[float, float] | None:
        """The clip of the critic target, decided once at the first update (see ``target_clip``)."""
        if not self._target_clip_decided:
            self._target_clip_range = self.target_clip if self.target_clip != "auto" else self._sparse_clip()  # type: ignore[assignment]
            self._target_clip_decided = True
        return self._target_clip_range

    def _sparse_clip(self) -> tuple[float, float] | None:
        buffer = self.replay_buffer
        assert buffer is not None
        rewards = [buffer.rewards[: buffer.size()].ravel()]
        demo_store = getattr(buffer, "demo_store", None)
        if demo_store is not None:
            rewards.append(demo_store.rewards[: demo_store.size()].ravel())
        seen = np.unique(np.concatenate(rewards))
        sparse = bool(np.isin(seen, (-1.0, 0.0)).all())
        # without discount (gamma set to 1 after construction) the returns have no bound to clip to
        clip = (-self.target_bound / (1.0 - self.gamma), 0.0) if sparse and self.gamma < 1.0 else None
        logger.info(
            "%s: rewards seen so far are %s, so the critic target is %s.",
            type(self).__name__,
            "sparse in {-1, 0}" if sparse else f"not sparse (e.g. {seen[:5].tolist()})",
            f"clipped to [{clip[0]:.1f}, 0]" if clip else "not clipped",
        )
        return clip


def _report_device(requested: th.device | str, name: str) -> None:
    """SB3 falls back to the CPU silently when CUDA is missing: say so."""
    if th.cuda.is_available():
        return
    if str(requested).startswith("cuda"):
        logger.warning("%s: device=%r was asked for but CUDA is not available; running on the CPU.", name, str(requested))
    elif str(requested) == "auto" and not _said["cpu"]:
        logger.info("%s: no CUDA device found; running on the CPU.", name)
        _said["cpu"] = True


def _checked_target_clip(target_clip: Any) -> TargetClip:
    """``"auto"``, ``None`` or a finite ``(low, high)`` pair with ``low < high`` (a list from a YAML file too)."""
    if target_clip is None or target_clip == "auto":
        return target_clip
    if isinstance(target_clip, (tuple, list)) and len(target_clip) == 2:
        low, high = (check_real(f"target_clip[{i}]", bound) for i, bound in enumerate(target_clip))
        if low < high:
            return (low, high)
    raise ValueError(f"target_clip must be 'auto', None or (low, high) with low < high, got {target_clip!r}")


def _check_train_freq(train_freq: Any) -> None:
    """An int ``>= 1`` or ``(n, "step" | "episode")``, as SB3 reads it (or the ``TrainFreq`` it makes of it)."""
    if isinstance(train_freq, (tuple, list)) and len(train_freq) == 2:
        check_int("train_freq[0]", train_freq[0], minimum=1)
        check_choice("train_freq[1]", getattr(train_freq[1], "value", train_freq[1]), ("step", "episode"))
        return
    if isinstance(train_freq, (tuple, list)):
        raise ValueError(f"train_freq must be an integer >= 1 or (n, 'step' | 'episode'), got {train_freq!r}")
    check_int("train_freq", train_freq, minimum=1)


def _with_suffix(path: str | os.PathLike[str], suffix: str) -> pathlib.Path:
    """The file SB3 writes for ``path``: ``.suffix`` added when the name has none."""
    target = pathlib.Path(path)
    return target if target.suffix else target.with_name(f"{target.name}.{suffix}")


class _Deferred:
    """Placeholder that keeps SB3 from building a HER buffer without an env (see ``NormalizedOffPolicyMixin._setup_model``)."""


_DEFERRED = _Deferred()
