"""AWAC: advantage-weighted actor-critic, as the DEX reference's ``awac`` agent (offline on demos, then online)."""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_dex.baselines.sac import NormalizedSAC
from sb3_dex.common.critics import q_values, smallest
from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import UpdateLoop
from sb3_dex.common.policies import NormalizedSACPolicy
from sb3_dex.common.training import TrainLog, optimize

#: clip of the actor's log-likelihoods (the reference's): demo actions at the action bounds have huge negative ones
LOG_PROB_CLIP = 30.0


class AWAC(DemoLearningMixin, NormalizedSAC):
    """
    AWAC: offline pre-training on demonstrations, then online fine-tuning, with an advantage-weighted actor.
    Paper: Nair et al., "AWAC: Accelerating Online Reinforcement Learning with Offline Datasets", 2020,
    https://arxiv.org/abs/2006.09359

    Every update (on a batch of transitions ``(s, a, r, s')``):

    * critics: ``y = r + γ·min Q'(s', a')`` with ``a' ~ π(s')`` (no entropy term, no clip);
    * actor: ``L = -mean(w · clip(log π(a|s), ±30))`` with weights ``w = N · softmax_batch((Q(s, a) - V(s)) / λ)``,
      ``V(s) = Q(s, a_π)`` for one sampled ``a_π ~ π(s)``, ``Q = min`` of the twin critics. A step whose actor loss
      is not finite is skipped (counted in ``train/skipped_actor_steps``).

    ``offline_steps`` updates on HER-relabelled demo batches come first, when learning starts (before any env step),
    then the online updates on replay batches (agent transitions and, by default, the demos). The stochastic actor
    of SAC explores; there is no entropy coefficient. The reference also adds ``mean(a²)`` of the *buffer* actions to
    the actor loss, a constant without gradient, which is left out.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critics (reference: 1e-4)
    :param buffer_size: replay buffer capacity (agent transitions)
    :param learning_starts: random-action warm-up steps before online learning (reference: 0)
    :param batch_size: replay minibatch size (reference: 128)
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: online gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: extra exploration noise on top of the stochastic policy (reference: none)
    :param replay_buffer_class: ``None`` picks the demo-holding buffer that fits the env
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param target_update_interval: update the target critics every ``target_update_interval`` gradient steps
    :param temperature: the advantage temperature λ (reference: 1)
    :param offline_steps: updates on demo batches before online learning (reference: 25 000)
    :param update_loop: ``"fast"`` or ``"reference"`` (see :class:`~sb3_dex.baselines.NormalizedSAC`)
    :param demo_batch_size: size of the offline demo minibatches (reference: 128)
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None (reference: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.NormalizedSACPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    def __init__(
        self,
        policy: str | type[NormalizedSACPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 0,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 50,
        gradient_steps: int = 40,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 1,
        temperature: float = 1.0,
        offline_steps: int = 25_000,
        update_loop: UpdateLoop = "fast",
        demo_batch_size: int = 128,
        demonstrations: DemoSource = None,
        n_demos: int = 100,
        demo_seed: int | None = None,
        demo_cache_dir: str | None = None,
        trust_demo_file: bool = False,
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
            ent_coef=0.0,
            target_update_interval=target_update_interval,
            action_l2=0.0,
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
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        if offline_steps < 0:
            raise ValueError(f"offline_steps must be >= 0, got {offline_steps}")
        self.temperature = temperature
        self.offline_steps = offline_steps
        self._offline_done = False
        if _init_setup_model:
            self._setup_model()

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if not self._offline_done:
            self.train_offline(self.offline_steps)
        return result

    def train_offline(self, n_steps: int) -> None:
        """``n_steps`` updates (critics, actor, targets) on demo batches; ``learn`` runs them once, first.

        :param n_steps: gradient steps
        """
        self._start_training(self._optimizers())
        log = TrainLog(prefix="offline_")
        for (demo,) in self._step_rounds(n_steps, self._offline_batches):
            self._update_step(demo, log)
            self._update_targets()
        self._n_updates += n_steps
        self._offline_done = True
        log.record(self.logger, n_updates=self._n_updates)

    def _offline_batches(self, n_batches: int) -> list[Any]:
        """The demo batches of ``n_batches`` offline steps, stacked along the rows (one round per step)."""
        return [self._sample_demos(n_batches, self.demo_batch_size, next_actions=False)]

    def _update_step(self, data: Any, log: TrainLog) -> None:
        """One AWAC update on a batch: critics towards the entropy-free target, then the advantage-weighted actor."""
        with th.no_grad():
            next_actions, _ = self._action_log_prob(data.next_observations)
            next_q_values = smallest(q_values(self.critic_target, data.next_observations, next_actions))
            target_q_values = self._td_target(data, next_q_values)
        log.add(critic_loss=self._critic_step(data, target_q_values))

        weights = self.advantage_weights(data.observations, data.actions)
        log_prob = self._log_prob(data.observations, data.actions).clamp(-LOG_PROB_CLIP, LOG_PROB_CLIP)
        actor_loss = -(log_prob * weights).mean()
        if th.isfinite(actor_loss):
            log.add(actor_loss=optimize(self.actor.optimizer, actor_loss), skipped_actor_steps=0)
        else:
            log.add(skipped_actor_steps=1)
        log.add(advantage_weight_max=weights.max())

    def advantage_weights(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``N · softmax_batch((Q(s, a) - V(s)) / λ)`` for a batch, shape ``(N,)`` (they sum to N).

        :param states: the normalised states (``model.policy.state(observations)``)
        :param actions: the batch's actions, scaled to [-1, 1]
        """
        with th.no_grad():
            action_values = smallest(q_values(self.critic, states, actions)).squeeze(1)
            actions_pi, _ = self._action_log_prob(states)
            values = smallest(q_values(self.critic, states, actions_pi)).squeeze(1)
            return len(action_values) * th.softmax((action_values - values) / self.temperature, dim=0)

    def _log_prob(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``log π(a|s)`` of given (buffer) actions under the tanh-squashed Gaussian policy, shape ``(N,)``."""
        mean_actions, log_std, kwargs = self._action_dist_params(states)
        distribution = self.actor.action_dist.proba_distribution(mean_actions, log_std, **kwargs)
        return distribution.log_prob(actions)
