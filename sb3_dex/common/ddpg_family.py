"""The one update loop of DEX and the DDPG family (DDPG/TD3 + HER, DDPGBC, CoL, DEX-AC/RA/BC).

A gradient step is SB3's TD3 step: a critic step towards ``r + γ·min Q'(s', π'(s') + ε)``, and every
``policy_delay`` steps an actor step on ``-Q(s, π(s))`` and a soft update of the targets. Methods add their terms
through three hooks, :meth:`DDPGFamily._target_term` (subtracted from the critic target),
:meth:`DDPGFamily._target_proposal` (an action the target may bootstrap from instead of the target policy's) and
:meth:`DDPGFamily._actor_term` (added to the actor loss), and draw what those terms need (demo batches, expert
estimates) in :meth:`DDPGFamily._draw_minibatches`.

The networks read the normalised state, computed once per minibatch (the policy's normaliser is their only
features extractor). The two loops (``update_loop``, see :mod:`sb3_dex.common.off_policy`) run the same steps:
``"fast"`` (default) draws every minibatch of a ``train()`` call in one go, the expert estimates included, uses the
fused Adam kernel and Polyak update, skips target-policy noise that its clip sets to zero and reads no value back
from the device inside the loop; ``"reference"`` reproduces SB3's TD3/DDPG + HER bit for bit.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal

import torch as th
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.td3.td3 import TD3
from torch.nn import functional as F

from sb3_dex.buffers import Samples, minibatch_rows
from sb3_dex.common.critics import preferred, q_values, smallest
from sb3_dex.common.off_policy import NormalizedOffPolicyMixin
from sb3_dex.common.training import TrainLog, exploration_noise, optimize

#: maps the target actions π'(s') to what is subtracted from the critic target, shape ``(B, 1)``
TargetTerm = Callable[[th.Tensor], th.Tensor]
#: maps the actions π(s) to what is added to the actor loss, a scalar
ActorTerm = Callable[[th.Tensor], th.Tensor]


@dataclass
class Minibatch:
    """The data of ``n_batches`` gradient steps, stacked along the rows (minibatch ``i``: its ``i``-th slice).

    :param n_batches: number of gradient steps the rows are for
    :param replay: the replay batch (agent transitions, and the demos when they count as replay data)
    :param demo: a demo batch (DEX: the kNN support set; DDPGBC: its second round), if the method draws one
    :param expert: the estimated expert action ``π̂ᵉ(s)`` at the replay states
    :param expert_next: the estimated expert action ``π̂ᵉ(s')`` at the replay next states
    :param alpha: DEX's guidance weight α for these steps (in a :class:`~sb3_dex.lockstep.Lockstep` group: one value
        per run, which may differ between the runs)
    """

    n_batches: int
    replay: Samples
    demo: Any = None
    expert: th.Tensor | None = None
    expert_next: th.Tensor | None = None
    alpha: float | th.Tensor | None = None

    def step(self, index: int) -> Minibatch:
        """The minibatch of gradient step ``index``."""
        fields: dict[str, Any] = {"n_batches": 1}
        for name in ("replay", "demo", "expert", "expert_next"):
            value = getattr(self, name)
            if value is not None:
                fields[name] = minibatch_rows(value, self.n_batches, index)
        return replace(self, **fields)


class DDPGFamily(NormalizedOffPolicyMixin, TD3):
    """SB3's TD3 with the policy's observation normaliser, the reference's action penalty and target clip, and the
    hooks through which DEX and the demo-learning baselines add their terms (see the module docstring).

    Like the mixins it builds on, it takes its own keyword arguments and passes the rest to SB3's constructor.

    :param args: the positional arguments of SB3's TD3 (``policy``, ``env``, ...)
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the reference's), ``None``: none
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)``
    :param kwargs: the keyword arguments of the mixins (``update_loop``, ...) and of SB3's TD3
    """

    #: critics unless ``policy_kwargs`` says otherwise (TD3: twin critics; DDPG and DEX: one)
    default_n_critics: ClassVar[int] = 2
    action_l2: float
    action_space: spaces.Space

    def __init__(
        self,
        *args: Any,
        action_noise: ActionNoise | Literal["auto"] | None = "auto",
        action_l2: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if not action_l2 >= 0:
            raise ValueError(f"action_l2 must be a number >= 0, got {action_l2!r}")
        super().__init__(*args, action_noise=None, **kwargs)
        self.action_noise = exploration_noise(action_noise, getattr(self, "action_space", None))
        self.action_l2 = action_l2

    def _setup_model(self) -> None:
        # set here rather than in the zoo's YAML: its Optuna converter replaces policy_kwargs wholesale (a new dict:
        # the caller's is not modified)
        self.policy_kwargs = {"n_critics": self.default_n_critics, **self.policy_kwargs}
        super()._setup_model()
        self._online_parameters = [*self.critic.parameters(), *self.actor.parameters()]
        self._target_parameters = [*self.critic_target.parameters(), *self.actor_target.parameters()]

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        target_clip = self._prepare_train()
        log = TrainLog()
        draw = functools.partial(self._draw_minibatches, batch_size=batch_size)
        for batch in self._minibatches(gradient_steps, draw, lambda drawn, _, index: drawn.step(index)):
            self._n_updates += 1
            self._gradient_step(batch, target_clip, log)
        self._record_train(log)

    def _prepare_train(self) -> tuple[float, float] | None:
        """What a ``train()`` call does before its first step; returns the critic target's clip."""
        self._start_training([self.actor.optimizer, self.critic.optimizer])
        return self._critic_target_clip()

    def _record_train(self, log: TrainLog) -> None:
        """Record the figures of a ``train()`` call."""
        log.record(self.logger, n_updates=self._n_updates)

    def _gradient_step(self, batch: Minibatch, target_clip: tuple[float, float] | None, log: TrainLog) -> None:
        """One TD3 step on ``batch``: the critic, then (every ``policy_delay`` steps) the actor and the targets.

        A method that overrides it must also say so in :meth:`_plain_step`."""
        term, proposal = self._target_term(batch), self._target_proposal(batch)
        log.add(critic_loss=self._critic_step(batch.replay, target_clip, log, term, proposal))
        if self._n_updates % self.policy_delay == 0:
            log.add(actor_loss=self._actor_step(batch.replay, self._actor_term(batch, log)))
            self._update_targets()

    def _plain_step(self) -> bool:
        """Whether the gradient step is :meth:`_gradient_step` above, with the method's terms added only through the
        hooks (a :class:`~sb3_dex.lockstep.Lockstep` group can then run it for all its runs in one batched call)."""
        return type(self)._gradient_step is DDPGFamily._gradient_step

    # ------------------------------------------------------------------------------ hooks for the methods
    def _draw_minibatches(self, n_batches: int, batch_size: int) -> Minibatch:
        """The data of ``n_batches`` gradient steps (a method that needs more than the replay batch adds it here)."""
        return Minibatch(n_batches, self._as_states(self._sample_replay(n_batches, batch_size)))

    def _target_term(self, batch: Minibatch) -> TargetTerm | None:
        """What the method subtracts from the critic target of ``batch``; None: nothing."""
        return None

    def _target_proposal(self, batch: Minibatch) -> th.Tensor | None:
        """Actions at the next states of ``batch`` that the critic target bootstraps from wherever the target critic
        values them above the target policy's; None: always the target policy's."""
        return None

    def _actor_term(self, batch: Minibatch, log: TrainLog) -> ActorTerm | None:
        """What the method adds to the actor loss of ``batch``; None: nothing."""
        return None

    def _critic_penalty(self, data: Any, current_q_values: tuple[th.Tensor, ...], log: TrainLog) -> th.Tensor | None:
        """What the method adds to the critic loss of ``data``, given the critics' values of its stored actions;
        None: nothing."""
        return None

    # ------------------------------------------------------------------------------------- update steps
    def _critic_step(
        self,
        data: Any,
        target_clip: tuple[float, float] | None,
        log: TrainLog,
        term: TargetTerm | None = None,
        proposal: th.Tensor | None = None,
    ) -> th.Tensor:
        """One critic update on :meth:`_critic_loss`."""
        return optimize(self.critic.optimizer, self._critic_loss(data, target_clip, log, term, proposal))

    def _critic_loss(
        self,
        data: Any,
        target_clip: tuple[float, float] | None,
        log: TrainLog,
        term: TargetTerm | None = None,
        proposal: th.Tensor | None = None,
    ) -> th.Tensor:
        """The critic's loss towards ``r + γ·min Q'(s', a') - term(π'(s') + ε)``, clipped if asked, where ``a'`` is
        ``π'(s') + ε``, or the ``proposal`` wherever the target critic values it higher; plus the method's
        :meth:`_critic_penalty`."""
        discounts = data.discounts if data.discounts is not None else self.gamma
        with th.no_grad():
            next_actions = self._target_actions(data)
            if proposal is None:
                next_q_values = smallest(q_values(self.critic_target, data.next_observations, next_actions))
            else:
                _, next_q_values, chosen = preferred(self.critic_target, data.next_observations, next_actions, proposal)
                log.add(target_proposal_rate=chosen.float().mean())
            target_q_values = data.rewards + (1 - data.dones) * discounts * next_q_values
            if term is not None:
                target_q_values = target_q_values - term(next_actions)
            if target_clip is not None:
                target_q_values = target_q_values.clamp(*target_clip)
            log.add_summary(target_q=target_q_values)
        current_q_values = q_values(self.critic, data.observations, data.actions)
        losses = [F.mse_loss(current_q, target_q_values) for current_q in current_q_values]
        loss: th.Tensor = losses[0] if len(losses) == 1 else sum(losses)  # type: ignore[assignment]
        penalty = self._critic_penalty(data, current_q_values, log)
        return loss if penalty is None else loss + penalty

    def _target_actions(self, data: Any) -> th.Tensor:
        """``π'(s') + ε`` with TD3's clipped smoothing noise ε, in [-1, 1]."""
        next_actions = self.actor_target.mu(data.next_observations)
        noise_is_zero = self.target_policy_noise == 0 or self.target_noise_clip == 0
        if self.update_loop == "reference" or not noise_is_zero:
            # drawn even when clipped to zero in the reference loop: SB3 does, and it keeps SB3's random stream
            noise = data.actions.clone().data.normal_(0, self.target_policy_noise)
            next_actions = next_actions + noise.clamp(-self.target_noise_clip, self.target_noise_clip)
        return next_actions.clamp(-1, 1)

    def _actor_step(self, data: Any, term: ActorTerm | None = None) -> th.Tensor:
        """One actor update on :meth:`_actor_loss` plus ``term(π(s))``."""
        return optimize(self.actor.optimizer, self._guided_actor_loss(data, term))

    def _guided_actor_loss(self, data: Any, term: ActorTerm | None = None) -> th.Tensor:
        """:meth:`_actor_loss` at the states of ``data``, plus ``term(π(s))``."""
        actor_loss, actions_pi = self._actor_loss(data.observations)
        return actor_loss if term is None else actor_loss + term(actions_pi)

    def _actor_loss(self, states: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``-mean Q(s, π(s)) + action_l2 · mean(π(s)²)`` at the (normalised) ``states``, and the actions ``π(s)``."""
        actions_pi = self.actor.mu(states)
        actor_loss = -q_values(self.critic, states, actions_pi, first_only=True)[0].mean()
        if self.action_l2 > 0:
            actor_loss = actor_loss + self.action_l2 * actions_pi.pow(2).mean()
        return actor_loss, actions_pi

    def _update_targets(self) -> None:
        self._soft_update()
        polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)
