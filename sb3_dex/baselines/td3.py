"""TD3 + HER and DDPG + HER with the policy's observation normaliser: the pure-RL deterministic baselines."""

from __future__ import annotations

from typing import Any, ClassVar, Literal, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_dex.common.ddpg_family import DDPGFamily
from sb3_dex.common.off_policy import TargetClip, UpdateLoop
from sb3_dex.common.policies import DEXPolicy

SelfNormalizedTD3 = TypeVar("SelfNormalizedTD3", bound="NormalizedTD3")


class NormalizedTD3(DDPGFamily):
    """
    TD3 (+ HER on goal envs) whose networks read the normalised ``observation ‖ desired_goal`` state.
    Paper: Fujimoto et al., "Addressing Function Approximation Error in Actor-Critic Methods", ICML 2018.

    The update is SB3's ``TD3.train`` step for step (with ``update_loop="reference"`` bit for bit, tested), plus two
    options of the DEX reference's DDPG, both off by default: an action penalty ``action_l2 · mean(π(s)²)`` in the
    actor loss and a clip of the critic target. The normaliser is the one DEX uses
    (:class:`~sb3_dex.common.policies.DEXPolicy`), with the same statistics (every stored transition, once per ``train``),
    so that the comparison with DEX is fair.
    Goal envs get a :class:`~stable_baselines3.HerReplayBuffer` (future, k = 4) unless told otherwise.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critics (constant or schedule)
    :param buffer_size: replay buffer capacity
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: minibatch size (reference: 128)
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the reference's), ``None``: none
    :param replay_buffer_class: ``None``: HerReplayBuffer for goal envs, SB3's default otherwise
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers)
    :param policy_delay: update the actor and the targets every ``policy_delay`` critic updates
    :param target_policy_noise: std of the target-policy smoothing noise
    :param target_noise_clip: clip of the target-policy smoothing noise
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (the DEX reference's DDPG: 1)
    :param target_clip: clip of the critic target: ``"auto"`` uses ``[-1/(1-γ), 0]`` when all rewards seen before the
        first update are sparse in {-1, 0}, and no clip otherwise; a ``(low, high)`` pair; or ``None``
    :param update_loop: ``"fast"``: every minibatch of a ``train()`` call drawn in one go, fused optimiser and target
        updates; ``"reference"``: SB3's own sampling and update calls, bit for bit (see
        :mod:`sb3_dex.common.ddpg_family`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.DEXPolicy`; two critics unless
        ``n_critics`` is given)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    #: rl-zoo3 name (``td3`` is SB3's own TD3)
    zoo_name: ClassVar[str | None] = "td3_norm"

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": DEXPolicy, "MultiInputPolicy": DEXPolicy}
    policy: DEXPolicy

    def __init__(
        self,
        policy: str | type[DEXPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 50,
        gradient_steps: int = 40,
        action_noise: ActionNoise | Literal["auto"] | None = "auto",
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        action_l2: float = 0.0,
        target_clip: TargetClip = None,
        update_loop: UpdateLoop = "fast",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            action_l2=action_l2,
            update_loop=update_loop,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            target_clip=target_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if _init_setup_model:
            self._setup_model()

    def learn(
        self: SelfNormalizedTD3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfNormalizedTD3:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name or type(self).__name__,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


class NormalizedDDPG(NormalizedTD3):
    """
    DDPG + HER as in the DEX reference's ``ddpg`` agent.
    Paper: Lillicrap et al., "Continuous control with deep reinforcement learning", ICLR 2016.

    :class:`NormalizedTD3` with DDPG's settings fixed, as SB3's ``DDPG`` fixes them (one critic, no target-policy
    smoothing, no policy delay), and the reference's two additions that SB3's DDPG lacks switched on: the action
    penalty ``mean(π(s)²)`` (weight 1) in the actor loss and the critic-target clip ``[-1/(1-γ), 0] = [-100, 0]`` for
    sparse {-1, 0} rewards. With ``action_l2=0`` and ``target_clip=None`` the update is SB3's DDPG step for step.
    It learns without demonstrations; DEX-AC (``DEX(guidance="none")``) is the same update with the demos in replay.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critic (reference: 1e-3)
    :param buffer_size: replay buffer capacity
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: minibatch size (reference: 128)
    :param tau: soft target update coefficient (reference: 0.005)
    :param gamma: discount factor (reference: 0.99)
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the reference's), ``None``: none
    :param replay_buffer_class: ``None``: HerReplayBuffer for goal envs, SB3's default otherwise
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (reference: future strategy, k = 4)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers)
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (reference: 1)
    :param target_clip: clip of the critic target (``"auto"``: ``[-1/(1-γ), 0]`` for sparse rewards, see
        :class:`NormalizedTD3`)
    :param update_loop: ``"fast"`` or ``"reference"`` (SB3's DDPG bit for bit, see :class:`NormalizedTD3`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.DEXPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    zoo_name: ClassVar[str | None] = "ddpg_norm"
    default_n_critics: ClassVar[int] = 1

    def __init__(
        self,
        policy: str | type[DEXPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 50,
        gradient_steps: int = 40,
        action_noise: ActionNoise | Literal["auto"] | None = "auto",
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        action_l2: float = 1.0,
        target_clip: TargetClip = "auto",
        update_loop: UpdateLoop = "fast",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            # SB3's DDPG settings: its smoothing noise is drawn and then clipped to 0
            policy_delay=1,
            target_policy_noise=0.1,
            target_noise_clip=0.0,
            action_l2=action_l2,
            target_clip=target_clip,
            update_loop=update_loop,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )
