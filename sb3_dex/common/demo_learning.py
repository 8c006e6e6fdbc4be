"""What the algorithms that learn from demonstrations share: the demo store and the demonstrations themselves.

:class:`DemoLearningMixin` (``class DEX(DemoLearningMixin, DDPGFamily)``) adds to
:class:`~sb3_dex.common.off_policy.NormalizedOffPolicyMixin` a demo-holding replay buffer, and the demonstrations
themselves (given, or collected once with the env's scripted expert and cached), whose states also enter the
normaliser's statistics (and VecNormalize's, when the env is wrapped in it). Its ``__init__`` takes the demo
parameters and checks them, once for every algorithm (see :mod:`sb3_dex.common.off_policy` for the set-up path).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.envs.registration import registry as gym_registry
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer
from sb3_dex.common.checks import check_choice, check_int, check_seed
from sb3_dex.common.off_policy import NormalizedOffPolicyMixin, is_goal_space
from sb3_dex.demos import (
    DemoError,
    Demonstrations,
    NoExpertError,
    as_demonstrations,
    cached_demonstrations,
    collect_demonstrations,
    find_expert,
)

DemoSource = Demonstrations | str | os.PathLike[str] | Iterable[Any] | None

logger = logging.getLogger("sb3_dex")


class DemoLearningMixin(NormalizedOffPolicyMixin):
    """:class:`~sb3_dex.common.off_policy.NormalizedOffPolicyMixin` plus demonstrations held in the replay buffer's
    demo store.

    Put it first in the bases (``class SQIL(DemoLearningMixin, NormalizedSAC)``); its ``__init__`` takes the demo
    parameters below and passes the others on (see :mod:`sb3_dex.common.off_policy`). Its policy must have a
    ``normalizer`` (:class:`~sb3_dex.normalization.NormalizedInputMixin`).

    :param args: the positional arguments of the algorithm's constructor (``policy``, ``env``, ...)
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        them with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param demo_batch_size: size of the demo minibatches (:meth:`_sample_demos`)
    :param kwargs: the keyword arguments of the algorithm's constructor
    """

    def __init__(
        self,
        *args: Any,
        demonstrations: DemoSource = None,
        n_demos: int = 100,
        demo_seed: int | None = None,
        demo_cache_dir: str | None = None,
        trust_demo_file: bool = False,
        demo_batch_size: int = 128,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        check_int("n_demos", n_demos, minimum=1)
        check_seed("demo_seed", demo_seed)
        check_choice("trust_demo_file", trust_demo_file, (True, False))
        if demo_cache_dir is not None and not isinstance(demo_cache_dir, (str, os.PathLike)):
            raise ValueError(f"demo_cache_dir must be a folder (str or path) or None, got {demo_cache_dir!r}")
        if not isinstance(demonstrations, (Demonstrations, str, os.PathLike, Iterable, type(None))) or isinstance(
            demonstrations, (bytes, dict)
        ):
            raise ValueError(
                "demonstrations must be a demo file path, a Demonstrations, a list of episodes or None (collect them), "
                f"got {type(demonstrations).__name__}"
            )
        if demo_batch_size < 1:
            raise ValueError(f"demo_batch_size must be >= 1, got {demo_batch_size}")
        self.demonstrations = demonstrations
        self.n_demos = n_demos
        self.demo_seed = demo_seed
        self.demo_cache_dir = demo_cache_dir
        self.trust_demo_file = trust_demo_file
        self.demo_batch_size = demo_batch_size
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
        self._check_demo_source()
        super()._setup_model()

    def _check_demo_source(self) -> None:
        """Refuse now, not when ``learn`` starts, a Box-observation env that can give no demonstrations when none
        were given.

        Runs in ``_setup_model``, so a loaded model is checked with the attributes of its file (a model trained with
        in-memory demos gets them again through ``add_demonstrations``). Goal envs are checked when ``learn`` starts:
        a goal-env model is also built on a stand-in env that has only the task's spaces, to export it for
        deployment (docs/deployment.md)."""
        if (
            self.demonstrations is not None
            or self._demo_origin == "in-memory episodes"
            or self.env is None
            or is_goal_space(self.observation_space)
        ):
            return
        base = self.env.unwrapped
        if isinstance(base, DummyVecEnv):
            find_expert(base.envs[0])  # its NoExpertError says what to pass instead
            return
        spec = self.env.get_attr("spec", indices=[0])[0]
        if spec is None or spec.id not in gym_registry:
            raise self._no_demo_source()

    def _no_demo_source(self) -> NoExpertError:
        return NoExpertError(
            f"{type(self).__name__} needs demonstrations: pass demonstrations=<file or episodes>, or use a registered "
            "env with a scripted expert (expert_action(obs)) so they can be collected automatically"
        )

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
        demos.check_spaces(self.observation_space, self.action_space, env_id=self._env_id())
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
        raise self._no_demo_source()

    def _env_id(self) -> str | None:
        """The gymnasium id of the training env, if it has one."""
        if self.env is None:
            return None
        spec = self.env.get_attr("spec", indices=[0])[0]
        return spec.id if spec is not None else None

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

    def _sample_demos(self, n_batches: int, batch_size: int, next_actions: bool) -> Any:
        """``n_batches`` demo minibatches stacked along the rows, HER-relabelled like agent data (with the next demo
        actions if ``next_actions``), as normalised states: all drawn in one go (fast), or SB3-style one ``sample_demos``
        call (reference, ``n_batches`` = 1)."""
        buffer: Any = self.replay_buffer
        if self.update_loop == "reference":
            demos = buffer.sample_demos(batch_size, env=self._vec_normalize_env, next_actions=next_actions)
        else:
            demos = buffer.sample_demo_minibatches(n_batches, batch_size, self._vec_normalize_env, next_actions=next_actions)
        return self._as_states(demos)

    def _sample_agent(self, n_batches: int, batch_size: int) -> Any:
        """``n_batches`` minibatches of agent transitions only (no demos), as normalised states (see
        :meth:`_sample_demos`)."""
        buffer: Any = self.replay_buffer
        if self.update_loop == "reference":
            agent = buffer.sample_agent(batch_size, self._vec_normalize_env)
        else:
            agent = buffer.sample_agent_minibatches(n_batches, batch_size, self._vec_normalize_env)
        return self._as_states(agent)

    def _excluded_save_params(self) -> list[str]:
        excluded = super()._excluded_save_params()  # type: ignore[misc]
        if not isinstance(self.demonstrations, (str, os.PathLike, type(None))):
            # in-memory episodes live in the replay buffer (save_replay_buffer), not in the model file
            excluded = [*excluded, "demonstrations"]
        return excluded


def _update_vec_normalize(vec_normalize: VecNormalize, observations: np.ndarray | dict[str, np.ndarray]) -> None:
    """Let VecNormalize's statistics see the demo states too (the reference includes demos in its statistics)."""
    if isinstance(observations, dict):
        for key in vec_normalize.norm_obs_keys or []:
            vec_normalize.obs_rms[key].update(observations[key])  # type: ignore[index]
    else:
        vec_normalize.obs_rms.update(observations)  # type: ignore[union-attr]
