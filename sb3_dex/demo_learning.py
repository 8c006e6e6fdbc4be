"""What every algorithm of the project shares with DEX.

:class:`NormalizedOffPolicyMixin` sits in front of an SB3 off-policy algorithm whose policy has the built-in
observation normaliser (:class:`~sb3_dex.normalization.NormalizedInputMixin`) and adds: the normaliser's
statistics (updated from the replay buffer once per ``train``, as the reference does once per episode), a HER
buffer for goal envs by default, the sparse-reward clip of the critic target, a buffer that waits for an env when
the model is loaded without one, and saying out loud what it does on the user's behalf.

:class:`DemoLearningMixin` (``class DEX(DemoLearningMixin, TD3)``) adds the demonstrations: a demo-holding replay
buffer, and the demonstrations themselves (given, or collected once with the env's scripted expert and cached),
whose states also enter the normaliser's statistics.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.envs.registration import registry as gym_registry
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer, check_goal_space
from sb3_dex.demos import DemoError, Demonstrations, as_demonstrations, cached_demonstrations, collect_demonstrations

DemoSource = Demonstrations | str | os.PathLike[str] | Iterable[Any] | None
TargetClip = Literal["auto"] | tuple[float, float] | None

logger = logging.getLogger("sb3_dex")
_said = {"cpu": False}


def is_goal_space(observation_space: spaces.Space | None) -> bool:
    """Whether the observations are goal dicts (HER applies)."""
    return isinstance(observation_space, spaces.Dict) and "desired_goal" in observation_space.spaces


class NormalizedOffPolicyMixin:
    """Normaliser statistics, target clip and buffer handling for SB3 off-policy algorithms.

    The algorithm's ``__init__`` calls :meth:`_init_normalized` after the SB3 constructor (with
    ``_init_setup_model=False``) and before ``_setup_model``; ``train`` first calls :meth:`_start_training` (or at
    least :meth:`_update_normalizer`).
    Its policy must have a ``normalizer`` (:class:`~sb3_dex.normalization.NormalizedInputMixin`).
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
    seed: int | None
    verbose: int
    device: th.device
    buffer_size: int
    n_envs: int
    optimize_memory_usage: bool

    def _init_normalized(self, target_clip: TargetClip, device: th.device | str) -> None:
        if isinstance(target_clip, tuple):
            low, high = target_clip
            if not low < high:
                raise ValueError(f"target_clip must be (low, high) with low < high, got {target_clip}")
        self.target_clip = target_clip
        self._target_clip_range: tuple[float, float] | None = None
        self._target_clip_decided = False
        self._normalized_upto = 0
        _report_device(device, type(self).__name__)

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

    # ------------------------------------------------------------------------------------------ training
    def _start_training(self, optimizers: list[th.optim.Optimizer]) -> None:
        """What every ``train()`` does first: training mode, learning-rate schedule, normaliser statistics."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(optimizers)  # type: ignore[attr-defined]
        self._update_normalizer()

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
        clip = (-self.target_bound / (1.0 - self.gamma), 0.0) if sparse else None
        logger.info(
            "%s: rewards seen so far are %s, so the critic target is %s.",
            type(self).__name__,
            "sparse in {-1, 0}" if sparse else f"not sparse (e.g. {seen[:5].tolist()})",
            f"clipped to [{clip[0]:.1f}, 0]" if clip else "not clipped",
        )
        return clip


class DemoLearningMixin(NormalizedOffPolicyMixin):
    """:class:`NormalizedOffPolicyMixin` plus demonstrations held in the replay buffer's demo store.

    The algorithm's ``__init__`` calls :meth:`_init_demo_learning` after the SB3 constructor (with
    ``_init_setup_model=False``) and before ``_setup_model`` (or :meth:`_init_demos` if its base class already
    called :meth:`_init_normalized`). Its policy must have a ``normalizer``
    (:class:`~sb3_dex.normalization.NormalizedInputMixin`).
    """

    def _init_demo_learning(
        self,
        demonstrations: DemoSource,
        n_demos: int,
        demo_seed: int | None,
        demo_cache_dir: str | None,
        trust_demo_file: bool,
        target_clip: TargetClip,
        device: th.device | str,
    ) -> None:
        self._init_demos(demonstrations, n_demos, demo_seed, demo_cache_dir, trust_demo_file)
        self._init_normalized(target_clip, device)

    def _init_demos(
        self,
        demonstrations: DemoSource,
        n_demos: int,
        demo_seed: int | None,
        demo_cache_dir: str | None,
        trust_demo_file: bool,
    ) -> None:
        if n_demos < 1:
            raise ValueError(f"n_demos must be >= 1, got {n_demos}")
        self.demonstrations = demonstrations
        self.n_demos = n_demos
        self.demo_seed = demo_seed
        self.demo_cache_dir = demo_cache_dir
        self.trust_demo_file = trust_demo_file
        self._demo_origin: str | None = None

    # ------------------------------------------------------------------------------------------- buffers
    def _default_replay_buffer_class(self, goal_env: bool) -> type[ReplayBuffer] | None:
        return DemoHerReplayBuffer if goal_env else DemoReplayBuffer

    def _setup_model(self) -> None:
        if self.replay_buffer_class is not None and not hasattr(self.replay_buffer_class, "add_demonstrations"):
            raise TypeError(
                f"{type(self).__name__} needs a replay buffer that holds demonstrations (DemoHerReplayBuffer or "
                f"DemoReplayBuffer), got {self.replay_buffer_class.__name__}"
            )
        super()._setup_model()

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        self._ensure_demonstrations()
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    # ------------------------------------------------------------------------------------ demonstrations
    def add_demonstrations(self, demonstrations: DemoSource) -> None:
        """Check ``demonstrations`` against the env's spaces and put them in the replay buffer's demo store.

        Their observations also enter the normaliser's statistics (as in the reference).
        """
        demos = as_demonstrations(demonstrations, trusted=self.trust_demo_file)  # type: ignore[arg-type]
        demos.check_spaces(self.observation_space, self.action_space)
        if self.replay_buffer is None:
            raise RuntimeError(f"{type(self).__name__} has no replay buffer yet: pass an env (load(path, env=env) or set_env)")
        self.replay_buffer.add_demonstrations(demos, scale_action=self.policy.scale_action)
        vec_normalize = self._vec_normalize_env
        for episode in demos:
            self.policy.normalizer.update(episode.observations)
            if vec_normalize is not None and vec_normalize.training and vec_normalize.norm_obs:
                _update_vec_normalize(vec_normalize, episode.observations)

    def _ensure_demonstrations(self) -> None:
        if self.replay_buffer is not None and self.replay_buffer.n_demo_transitions > 0:
            return
        name = type(self).__name__
        if self.demonstrations is not None:
            self.add_demonstrations(self.demonstrations)
            in_memory = not isinstance(self.demonstrations, (str, os.PathLike))
            self._demo_origin = "in-memory episodes" if in_memory else os.fspath(self.demonstrations)  # type: ignore[arg-type]
            assert self.replay_buffer is not None
            logger.info(
                "%s: using %d demonstration transitions from %s.",
                name,
                self.replay_buffer.n_demo_transitions,
                self._demo_origin,
            )
            return
        if self._demo_origin == "in-memory episodes":
            raise DemoError(
                "this model was trained with in-memory demonstrations, which are not stored in the model file: pass them "
                "again with model.add_demonstrations(episodes), or load the replay buffer saved with save_replay_buffer()"
            )
        self.add_demonstrations(self._collect_demonstrations())
        self._demo_origin = "scripted expert"

    def _collect_demonstrations(self) -> Demonstrations:
        seed = self.demo_seed if self.demo_seed is not None else (self.seed if self.seed is not None else 0)
        # kept in the model file: a reloaded model (e.g. `rl_zoo3.train -i`, which reseeds it) gets the same demos back
        self.demo_seed = seed
        name = type(self).__name__
        assert self.env is not None
        spec = self.env.get_attr("spec", indices=[0])[0]
        if spec is not None and spec.id in gym_registry:
            kwargs = dict(spec.kwargs or {})
            kwargs.pop("render_mode", None)
            demos, path, collected = cached_demonstrations(
                spec.id, self.n_demos, seed, kwargs, self.demo_cache_dir, self.verbose > 0, self._single_instance_env(spec)
            )
            logger.info(
                "%s: no demonstrations were given; %s %d episodes of the scripted expert of %s (seed %d): %s",
                name,
                "collected" if collected else "loaded cached",
                len(demos),
                spec.id,
                seed,
                path,
            )
            return demos
        base = self.env.unwrapped
        if isinstance(base, DummyVecEnv):
            logger.info(
                "%s: no demonstrations were given; collecting %d episodes with the env's scripted expert.", name, self.n_demos
            )
            return collect_demonstrations(base.envs[0], self.n_demos, seed=seed, progress_bar=self.verbose > 0)
        raise DemoError(
            f"{name} needs demonstrations: pass demonstrations=<file or episodes>, or use a registered env with a "
            "scripted expert (expert_action(obs)) so they can be collected automatically"
        )

    def _single_instance_env(self, spec: EnvSpec) -> gym.Env | None:
        """The training env itself, to collect with, when its class allows one instance per process (SurRoL's):
        making a second one would be refused. It is re-wrapped in a time limit only, so Monitor does not count demos."""
        base = self.env.unwrapped
        if not isinstance(base, DummyVecEnv):
            return None
        env = base.envs[0].unwrapped
        if not getattr(env, "single_instance_per_process", False):
            return None
        return TimeLimit(env, spec.max_episode_steps) if spec.max_episode_steps else env

    def _sample_demo_batch(self) -> Any:
        """A HER-relabelled batch of ``demo_batch_size`` transitions drawn from every demo transition."""
        assert self.replay_buffer is not None
        return self.replay_buffer.sample_demos(
            self.demo_batch_size,  # type: ignore[attr-defined]
            env=self._vec_normalize_env,
            next_actions=False,
        )

    def _excluded_save_params(self) -> list[str]:
        excluded = super()._excluded_save_params()  # type: ignore[misc]
        if not isinstance(self.demonstrations, (str, os.PathLike, type(None))):
            # in-memory episodes live in the replay buffer (save_replay_buffer), not in the model file
            excluded = [*excluded, "demonstrations"]
        return excluded


def _report_device(requested: th.device | str, name: str) -> None:
    """SB3 falls back to the CPU silently when CUDA is missing: say so."""
    if th.cuda.is_available():
        return
    if str(requested).startswith("cuda"):
        logger.warning("%s: device=%r was asked for but CUDA is not available; running on the CPU.", name, str(requested))
    elif str(requested) == "auto" and not _said["cpu"]:
        logger.info("%s: no CUDA device found; running on the CPU.", name)
        _said["cpu"] = True


def _update_vec_normalize(vec_normalize: VecNormalize, observations: np.ndarray | dict[str, np.ndarray]) -> None:
    """Let VecNormalize's statistics see the demo states too (the reference includes demos in its statistics)."""
    if isinstance(observations, dict):
        for key in vec_normalize.norm_obs_keys or []:
            vec_normalize.obs_rms[key].update(observations[key])  # type: ignore[index]
    else:
        vec_normalize.obs_rms.update(observations)  # type: ignore[union-attr]


class _Deferred:
    """Placeholder that keeps SB3 from building a HER buffer without an env (see ``NormalizedOffPolicyMixin._setup_model``)."""


_DEFERRED = _Deferred()
