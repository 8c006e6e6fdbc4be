"""The base of the imitation baselines that learn from the demonstrations alone (BC, VINN)."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, ClassVar, TypeVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource

SelfImitation = TypeVar("SelfImitation", bound="ImitationAlgorithm")


class ImitationAlgorithm(DemoLearningMixin, OffPolicyAlgorithm):
    """An algorithm that never acts in the env while learning: it fits a policy to the demonstrations.

    It reuses the off-policy machinery for what it needs: the demo store (a demo-holding replay buffer that keeps no
    agent data), demonstrations given or collected with the env's scripted expert, the normaliser's statistics (of
    the demo states), save/load with or without an env, ``predict``. The env is needed to collect demos and to
    evaluate. Subclasses implement :meth:`_fit`.

    :param policy: policy class or alias
    :param env: the environment (gymnasium id, env or VecEnv), or None for a model loaded for prediction
    :param learning_rate: learning rate (constant or schedule of the remaining progress)
    :param batch_size: minibatch size
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    """

    #: a base class, not an algorithm of its own: not registered with rl-zoo3
    zoo_name: ClassVar[str | None] = None

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule,
        batch_size: int,
        demonstrations: DemoSource,
        n_demos: int,
        demo_seed: int | None,
        demo_cache_dir: str | None,
        trust_demo_file: bool,
        stats_window_size: int,
        tensorboard_log: str | None,
        policy_kwargs: dict[str, Any] | None,
        verbose: int,
        seed: int | None,
        device: th.device | str,
    ):
        # before the constructor's shared checks, which would refuse it first in their own words
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            # the buffer only holds the demos: one agent row keeps SB3's buffer bookkeeping valid
            buffer_size=1,
            learning_starts=0,
            batch_size=batch_size,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
            demonstrations=demonstrations,
            n_demos=n_demos,
            demo_seed=demo_seed,
            demo_cache_dir=demo_cache_dir,
            trust_demo_file=trust_demo_file,
        )

    def learn(
        self: SelfImitation,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfImitation:
        """Fit the policy to the demonstrations (loaded or collected first); see the class for ``total_timesteps``.

        :param total_timesteps: learning steps (the subclass says what one is)
        :param callback: callback(s) called after every learning step (e.g. an ``EvalCallback``)
        :param log_interval: dump the logs every ``log_interval`` learning steps
        :param tb_log_name: name of the tensorboard run (default: the class name)
        :param reset_num_timesteps: start counting steps from 0
        :param progress_bar: show a progress bar
        :return: the trained model
        """
        total_timesteps, callbacks = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        callbacks.on_training_start(locals(), globals())
        self._fit(total_timesteps, callbacks, log_interval)
        callbacks.on_training_end()
        return self

    @abstractmethod
    def _fit(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
        """Learn until ``num_timesteps`` reaches ``total_timesteps``, calling ``callback.on_step()`` after each step."""

    def _step_done(self, callback: BaseCallback, log_interval: int) -> bool:
        """Count one learning step, dump the logs when due, tell the callback; False if the callback stops learning."""
        self.num_timesteps += 1
        if log_interval > 0 and self.num_timesteps % log_interval == 0:
            self.dump_logs()
        return callback.on_step()
