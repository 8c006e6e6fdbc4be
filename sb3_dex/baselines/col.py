"""CoL: Cycle-of-Learning, as the DEX reference's ``col`` agent (DDPGBC without Q-filter, after BC pre-training)."""

from __future__ import annotations

import functools
from typing import Any, Literal

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_dex.baselines.ddpgbc import DDPGBC
from sb3_dex.buffers import minibatch_rows
from sb3_dex.common.demo_learning import DemoSource
from sb3_dex.common.off_policy import TargetClip, UpdateLoop
from sb3_dex.common.policies import DEXPolicy
from sb3_dex.common.training import optimize
from sb3_dex.estimators import action_distance


class CoL(DDPGBC):
    """
    CoL: Cycle-of-Learning, behaviour-cloning pre-training followed by DDPG with a behaviour-cloning term.
    Paper: Goecks et al., "Integrating Behavior Cloning and Reinforcement Learning for Improved Performance in Dense
    and Sparse Reward Environments", AAMAS 2020, https://arxiv.org/abs/1910.04281

    As in the DEX reference: before the first update, ``pretrain_steps`` actor-only steps of behaviour cloning on demo
    batches (loss ``mean ‖π(s) - a_d‖² / dim_a``), then the actor target is set to the actor (the critic is not
    pre-trained); afterwards :class:`~sb3_dex.baselines.DDPGBC` without the Q-filter. The original CoL also
    pre-trains the critic and uses an L2 weight penalty; the reference does neither and neither does this class.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critic, also for pre-training (reference: 1e-3)
    :param buffer_size: replay buffer capacity (agent transitions)
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: replay minibatch size (reference: 128)
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the reference's), ``None``: none
    :param replay_buffer_class: ``None`` picks the demo-holding buffer that fits the env
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param pretrain_steps: behaviour-cloning steps of the actor before the first update (reference: 2000)
    :param bc_weight: weight λ of the behaviour-cloning term (reference: 5)
    :param demo_batch_size: size of the demo minibatches (reference: 128)
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect)
    :param n_demos: episodes to collect when ``demonstrations`` is None (reference: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (reference: 1)
    :param target_clip: clip of the critic target (``"auto"``: ``[-1/(1-γ), 0]`` for sparse rewards)
    :param update_loop: ``"fast"`` or ``"reference"`` (see :class:`~sb3_dex.baselines.DDPGBC`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.DEXPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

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
        pretrain_steps: int = 2000,
        bc_weight: float = 5.0,
        demo_batch_size: int = 128,
        demonstrations: DemoSource = None,
        n_demos: int = 100,
        demo_seed: int | None = None,
        demo_cache_dir: str | None = None,
        trust_demo_file: bool = False,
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
            bc_weight=bc_weight,
            q_filter=False,
            demo_batch_size=demo_batch_size,
            demonstrations=demonstrations,
            n_demos=n_demos,
            demo_seed=demo_seed,
            demo_cache_dir=demo_cache_dir,
            trust_demo_file=trust_demo_file,
            action_l2=action_l2,
            target_clip=target_clip,
            update_loop=update_loop,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if pretrain_steps < 0:
            raise ValueError(f"pretrain_steps must be >= 0, got {pretrain_steps}")
        self.pretrain_steps = pretrain_steps
        self._pretrained = False
        if _init_setup_model:
            self._setup_model()

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        if not self._pretrained:
            # pre-train in the normalised space of the first update (the warm-up states included)
            self._update_normalizer()
            self.pretrain_actor(self.pretrain_steps)
        super().train(gradient_steps, batch_size)

    def pretrain_actor(self, n_steps: int) -> float | th.Tensor:
        """Behaviour-clone the actor on ``n_steps`` demo batches, then copy it into the actor target.

        :param n_steps: gradient steps
        :return: the last BC loss, a detached scalar tensor (the float ``nan`` if ``n_steps`` is 0)
        """
        self.policy.set_training_mode(True)
        loss: float | th.Tensor = float("nan")
        draw = functools.partial(self._sample_demos, batch_size=self.demo_batch_size, next_actions=False)
        for demo in self._minibatches(n_steps, draw, minibatch_rows):
            loss = optimize(self.actor.optimizer, action_distance(self.actor.mu(demo.observations), demo.actions).mean())
        self.actor_target.load_state_dict(self.actor.state_dict())
        self._pretrained = True
        self.logger.record("train/pretrain_bc_loss", loss)
        return loss
