"""DDPGBC: DDPG + HER with a Q-filtered behaviour-cloning term on demonstration batches (the DEX reference's ``ddpgbc``)."""

from __future__ import annotations

from typing import Any, Literal

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_dex.baselines.td3 import NormalizedDDPG
from sb3_dex.common.critics import q_values
from sb3_dex.common.ddpg_family import Minibatch
from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import TargetClip, UpdateLoop
from sb3_dex.common.policies import DEXPolicy
from sb3_dex.common.training import TrainLog
from sb3_dex.estimators import action_distance


class DDPGBC(DemoLearningMixin, NormalizedDDPG):
    """
    DDPGBC: DDPG + HER learning from demonstrations with a Q-filtered behaviour-cloning loss.
    Paper: Nair et al., "Overcoming Exploration in Reinforcement Learning with Demonstrations", ICRA 2018,
    https://arxiv.org/abs/1709.10089

    Every gradient step has two rounds, as in the DEX reference, followed by one soft target update:

    1. the replay batch (agent transitions and, by default, the demos: the reference pre-fills its replay buffer
       with them): a critic step and a plain DDPG actor step;
    2. a demo batch (HER-relabelled like agent data): a critic step on the demo transitions, and an actor step whose
       loss adds ``bc_weight · mean(𝟙[Q'(s, a_d) ≥ Q'(s, π(s))] · ‖π(s) - a_d‖² / dim_a)``: behaviour cloning only
       where the demo action looks at least as good as the policy's to the *target* critic (the Q-filter).

    Both actor losses carry the action penalty ``mean(π(s)²)``; the critic target is clipped to ``[-1/(1-γ), 0]``
    for sparse {-1, 0} rewards (the reference's [-100, 0]).

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critic (reference: 1e-3)
    :param buffer_size: replay buffer capacity (agent transitions)
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: replay minibatch size (reference: 128)
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the reference's), ``None``: none
    :param replay_buffer_class: ``None`` picks :class:`~sb3_dex.buffers.DemoHerReplayBuffer` for goal envs and
        :class:`~sb3_dex.buffers.DemoReplayBuffer` otherwise
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param bc_weight: weight λ of the behaviour-cloning term (reference: 5)
    :param q_filter: apply BC only where the target critic prefers the demo action (reference: True)
    :param demo_batch_size: size of the demo minibatch drawn per gradient step (reference: 128)
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None (reference: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (reference: 1)
    :param target_clip: clip of the critic target (``"auto"``: ``[-1/(1-γ), 0]`` for sparse rewards)
    :param update_loop: ``"fast"`` (every minibatch of a ``train()`` call drawn in one go, fused updates) or
        ``"reference"`` (SB3's calls, one minibatch at a time); see :mod:`sb3_dex.common.ddpg_family`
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
        bc_weight: float = 5.0,
        q_filter: bool = True,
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
            action_l2=action_l2,
            target_clip=target_clip,
            update_loop=update_loop,
            demo_batch_size=demo_batch_size,
            demonstrations=demonstrations,
            n_demos=n_demos,
            demo_seed=demo_seed,
            demo_cache_dir=demo_cache_dir,
            trust_demo_file=trust_demo_file,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if not bc_weight >= 0:
            raise ValueError(f"bc_weight must be >= 0, got {bc_weight}")
        self.bc_weight = bc_weight
        self.q_filter = q_filter
        if _init_setup_model:
            self._setup_model()

    def _draw_minibatches(self, n_batches: int, batch_size: int) -> Minibatch:
        batch = super()._draw_minibatches(n_batches, batch_size)
        batch.demo = self._sample_demos(n_batches, self.demo_batch_size, next_actions=False)
        return batch

    def _gradient_step(self, batch: Minibatch, target_clip: tuple[float, float] | None, log: TrainLog) -> None:
        # round 1: the replay batch, plain DDPG
        log.add(critic_loss=self._critic_step(batch.replay, target_clip, log))
        log.add(actor_loss=self._actor_step(batch.replay))
        # round 2: the demo batch, DDPG plus the Q-filtered behaviour cloning
        demo = batch.demo
        log.add(demo_critic_loss=self._critic_step(demo, target_clip, log))

        def behaviour_cloning(actions_pi: th.Tensor) -> th.Tensor:
            bc_loss, kept = self._bc_loss(demo.observations, demo.actions, actions_pi)
            log.add(bc_loss=bc_loss, q_filter_kept=kept)
            return self.bc_weight * bc_loss

        log.add(demo_actor_loss=self._actor_step(demo, behaviour_cloning))
        self._update_targets()

    def _bc_loss(
        self, states: th.Tensor, demo_actions: th.Tensor, actions_pi: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor | float]:
        """``mean(mask · ‖π(s) - a_d‖² / dim_a)`` and the fraction of the batch the mask keeps."""
        distance = action_distance(actions_pi, demo_actions)
        if not self.q_filter:
            return distance.mean(), 1.0
        mask = self.q_filter_mask(states, demo_actions, actions_pi.detach())
        return (mask * distance).mean(), mask.mean()

    def q_filter_mask(self, states: th.Tensor, demo_actions: th.Tensor, policy_actions: th.Tensor) -> th.Tensor:
        """1 where the target critic values the demo action at least as much as the policy's, else 0 (shape ``(B,)``).

        :param states: the normalised states (the networks' input, ``policy.state(observations)``)
        :param demo_actions: the demonstrated actions
        :param policy_actions: the policy's actions
        """
        with th.no_grad():
            q_demo = q_values(self.critic_target, states, demo_actions, first_only=True)[0]
            q_policy = q_values(self.critic_target, states, policy_actions, first_only=True)[0]
        return (q_demo >= q_policy).float().squeeze(1)
