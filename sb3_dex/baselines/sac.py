"""SAC + HER with the policy's observation normaliser: the pure-RL stochastic baseline, and the base of SQIL, AMP, AWAC."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN
from stable_baselines3.sac.sac import SAC
from torch.nn import functional as F

from sb3_dex.buffers import minibatch_rows
from sb3_dex.common.critics import q_values, smallest
from sb3_dex.common.off_policy import NormalizedOffPolicyMixin, UpdateLoop
from sb3_dex.common.policies import NormalizedSACPolicy
from sb3_dex.common.training import TrainLog, optimize

SelfNormalizedSAC = TypeVar("SelfNormalizedSAC", bound="NormalizedSAC")


class NormalizedSAC(NormalizedOffPolicyMixin, SAC):
    """
    SAC + HER as in the DEX reference's ``sac`` agent, with the policy's observation normaliser.
    Paper: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018, https://arxiv.org/abs/1812.05905

    The update is SB3's ``SAC.train`` step for step (tested bit for bit against it with ``action_l2=0``), plus the
    reference's action penalty ``action_l2 · mean(a²)`` of the reparameterised actions in the actor loss. Defaults are
    the reference's: twin critics, learnable entropy coefficient starting at 0.1 with target entropy ``-dim_a``,
    learning rate 1e-4, 3x256 ReLU nets, batch 128, 40 gradient steps per 50 env steps, no target clip.
    Goal envs get a :class:`~stable_baselines3.HerReplayBuffer` (future, k = 4) unless told otherwise.

    Each gradient step is one or more *rounds* (:meth:`_rounds`): a batch of normalised states whose ``rewards`` are
    the ones to learn from. SAC has one round (the replay batch and its own rewards); SQIL and AMP change only the
    rounds. The two update loops (``update_loop``) are those of :mod:`sb3_dex.common.off_policy`: the fast one draws
    the rounds of every gradient step of a ``train()`` call in one go and fuses the optimiser and target updates;
    the reference one is SB3's ``SAC.train`` bit for bit.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor, critics and entropy coefficient (reference: 1e-4)
    :param buffer_size: replay buffer capacity
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: minibatch size (reference: 128)
    :param tau: soft target update coefficient (reference: 0.005)
    :param gamma: discount factor (reference: 0.99)
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: extra exploration noise on top of the stochastic policy (reference: none)
    :param replay_buffer_class: ``None``: HerReplayBuffer for goal envs, SB3's default otherwise
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (reference: future strategy, k = 4)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers)
    :param ent_coef: entropy coefficient α; ``"auto_0.1"``: learnt, starting at 0.1 (reference); a float: fixed
    :param target_update_interval: update the target critics every ``target_update_interval`` gradient steps
    :param target_entropy: target entropy of the learnt α (``"auto"``: ``-dim_a``)
    :param use_sde: SB3's state-dependent exploration
    :param sde_sample_freq: resample the gSDE noise every ``sde_sample_freq`` steps (-1: once per rollout)
    :param use_sde_at_warmup: use gSDE instead of uniform actions during warm-up
    :param action_l2: weight of the actor's action penalty ``mean(a²)`` (reference: 1)
    :param update_loop: ``"fast"`` (the rounds of a ``train()`` call drawn in one go, fused updates) or
        ``"reference"`` (SB3's ``SAC.train`` bit for bit, see :mod:`sb3_dex.common.off_policy`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.NormalizedSACPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    #: rl-zoo3 name (``sac`` is SB3's own SAC)
    zoo_name: ClassVar[str | None] = "sac_norm"

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": NormalizedSACPolicy,
        "MultiInputPolicy": NormalizedSACPolicy,
    }
    policy: NormalizedSACPolicy

    def __init__(
        self,
        policy: str | type[NormalizedSACPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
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
        ent_coef: str | float = "auto_0.1",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        action_l2: float = 1.0,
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
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            update_loop=update_loop,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if action_l2 < 0:
            raise ValueError(f"action_l2 must be >= 0, got {action_l2}")
        self.action_l2 = action_l2
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._online_parameters = list(self.critic.parameters())
        self._target_parameters = list(self.critic_target.parameters())

    def _optimizers(self) -> list[th.optim.Optimizer]:
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        return optimizers if self.ent_coef_optimizer is None else [*optimizers, self.ent_coef_optimizer]

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self._start_training(self._optimizers())
        log = TrainLog()
        rounds = self._step_rounds(gradient_steps, lambda n_batches: self._rounds(n_batches, batch_size, log))
        for gradient_step, step_rounds in enumerate(rounds):
            for data in step_rounds:
                self._update_step(data, log)
            if gradient_step % self.target_update_interval == 0:
                self._update_targets()
        self._n_updates += gradient_steps
        log.record(self.logger, n_updates=self._n_updates)

    def _rounds(self, n_batches: int, batch_size: int, log: TrainLog) -> list[Any]:
        """The rounds of ``n_batches`` gradient steps, each stacked along the rows: here the replay batch, learning
        from its own rewards."""
        return [self._as_states(self._sample_replay(n_batches, batch_size))]

    def _step_rounds(self, n_steps: int, draw: Callable[[int], list[Any]]) -> Iterator[list[Any]]:
        """The rounds of each of ``n_steps`` gradient steps, where ``draw(n)`` gives those of ``n`` steps stacked
        along the rows (see :meth:`_minibatches`)."""
        return self._minibatches(n_steps, draw, _step_rows)

    # ------------------------------------------------------------------------------------- update steps
    def _update_step(self, data: Any, log: TrainLog) -> None:
        """SB3's SAC update on one round (α, critics, actor, in that order), learning from its ``rewards``."""
        if self.use_sde:
            self.actor.reset_noise()
        actions_pi, log_prob = self._action_log_prob(data.observations)
        log_prob = log_prob.reshape(-1, 1)
        if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
            ent_coef = th.exp(self.log_ent_coef.detach())
            assert isinstance(self.target_entropy, float)
            ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            log.add(ent_coef_loss=optimize(self.ent_coef_optimizer, ent_coef_loss))
        else:
            ent_coef = self.ent_coef_tensor
        log.add(ent_coef=ent_coef)

        with th.no_grad():
            next_actions, next_log_prob = self._action_log_prob(data.next_observations)
            next_q_values = smallest(q_values(self.critic_target, data.next_observations, next_actions))
            next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
            target_q_values = self._td_target(data, next_q_values)
        log.add(critic_loss=self._critic_step(data, target_q_values))

        min_qf_pi = smallest(q_values(self.critic, data.observations, actions_pi))
        actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
        if self.action_l2 > 0:
            actor_loss = actor_loss + self.action_l2 * actions_pi.pow(2).mean()
        log.add(actor_loss=optimize(self.actor.optimizer, actor_loss))

    def _action_dist_params(self, states: th.Tensor) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        """SB3's ``actor.get_action_dist_params`` at normalised states (the actor's features): mean, log std (clipped
        as SB3 clips it) and the gSDE latent."""
        latent_pi = self.actor.latent_pi(states)
        mean_actions = self.actor.mu(latent_pi)
        if self.actor.use_sde:
            return mean_actions, self.actor.log_std, dict(latent_sde=latent_pi)
        log_std = th.clamp(self.actor.log_std(latent_pi), LOG_STD_MIN, LOG_STD_MAX)  # type: ignore[operator]
        return mean_actions, log_std, {}

    def _action_log_prob(self, states: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """SB3's ``actor.action_log_prob`` at normalised states: a reparameterised squashed action and its log-likelihood."""
        mean_actions, log_std, kwargs = self._action_dist_params(states)
        return self.actor.action_dist.log_prob_from_params(mean_actions, log_std, **kwargs)

    def _critic_step(self, data: Any, target_q_values: th.Tensor) -> th.Tensor:
        """One step of the critics towards ``target_q_values``; returns the loss (detached, on the device)."""
        current_q_values = q_values(self.critic, data.observations, data.actions)
        critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
        return optimize(self.critic.optimizer, critic_loss)  # type: ignore[arg-type]

    def _td_target(self, data: Any, next_values: th.Tensor) -> th.Tensor:
        """The critic target ``r + γ·(1 - done)·V'(s')`` of a round."""
        discounts = data.discounts if data.discounts is not None else self.gamma
        return data.rewards + (1 - data.dones) * discounts * next_values

    def _update_targets(self) -> None:
        self._soft_update()
        polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    def learn(
        self: SelfNormalizedSAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfNormalizedSAC:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name or type(self).__name__,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def _step_rows(rounds: list[Any], n_batches: int, index: int) -> list[Any]:
    """The rounds of gradient step ``index`` out of those of ``n_batches`` steps stacked along the rows."""
    return [minibatch_rows(rows, n_batches, index) for rows in rounds]
