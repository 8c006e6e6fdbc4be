"""ProDEX: DEX whose expert estimate is also an action proposal that the critic may choose."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import obs_as_tensor

from sb3_dex.common.ddpg_family import ActorTerm, Minibatch, preferred
from sb3_dex.common.policies import DEXPolicy
from sb3_dex.common.training import TrainLog
from sb3_dex.dex import DEX
from sb3_dex.estimators import action_distance

SelfProDEX = TypeVar("SelfProDEX", bound="ProDEX")


class ProDEX(DEX):
    """
    ProDEX: DEX with the estimated expert action as a *proposal* that the critic accepts where it values it higher
    (sb3-dex's own method; see ``docs/prodex.md`` for its results against DEX).

    DEX pulls the agent towards ``π̂ᵉ(s)`` everywhere, with the same weight α, also where the estimate is wrong (far
    from the demos, where the agent spends most of a hard task). ProDEX keeps DEX's update and lets the critic decide
    where the estimate is worth following (the proposal idea of IBRL, Hu et al., 2023, with DEX's kNN estimate as
    the proposal policy, so there is nothing extra to train):

    1. **acting**: explore around whichever of ``π(s)`` and ``π̂ᵉ(s)`` the critic values higher (``propose``);
    2. **bootstrapping**: the critic target is ``r + γ·max(Q'(s', π'(s')), Q'(s', π̂ᵉ(s'))) - α·d(π'(s'), π̂ᵉ(s'))``
       (``bootstrap_proposal``), so the value of what the demos do reaches the critic before the actor has learnt it;
    3. **Q-filtered guidance**: the actor's guidance term ``α·d(π(s), π̂ᵉ(s))`` counts only on the rows where
       ``Q(s, π̂ᵉ(s)) > Q(s, π(s))`` (``q_filter``), so the guidance fades where the agent already does better than
       the estimate, instead of a fixed α everywhere;
    4. **twin critics** (TD3's clipped double Q) for every value comparison and target, so that the maxima above do
       not feed on the critic's overestimates; and
    5. **symmetric sampling**: half of every replay batch is demo transitions (``demo_ratio=0.5`` of the replay
       buffer), where DEX's share falls from 1 to 5 % as the agent's data grows.

    With ``propose=False``, ``bootstrap_proposal=False``, ``q_filter=False``, one critic and the proportional demo
    share it is DEX. Evaluation and ``predict()`` use the actor alone: the deployed policy needs no demos.

    The acting proposal is estimated from every demo transition (their original goals); the target proposal and the
    guidance use DEX's estimate over the per-step demo batch (``knn_support``).

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param propose: act with the critic's choice between ``π(s)`` and ``π̂ᵉ(s)`` (plus the exploration noise)
    :param bootstrap_proposal: bootstrap the critic target from ``π̂ᵉ(s')`` where the target critic values it higher
    :param q_filter: apply the actor's guidance term only where the critic values ``π̂ᵉ(s)`` above ``π(s)``
    :param kwargs: the arguments of :class:`~sb3_dex.DEX` (``alpha``, ``k``, ``demonstrations``, ``n_demos``, ...);
        ProDEX's defaults differ in ``policy_kwargs`` (``n_critics=2``) and ``replay_buffer_kwargs``
        (``demo_ratio=0.5``), each of which an explicit value replaces key by key
    """

    #: TD3's twin critics: the proposals are chosen by the clipped double-Q value
    default_n_critics: ClassVar[int] = 2
    #: RLPD's symmetric sampling of demo and agent transitions
    default_demo_ratio: ClassVar[float] = 0.5
    policy: DEXPolicy

    def __init__(
        self,
        policy: str | type[DEXPolicy],
        env: GymEnv | str | None,
        propose: bool = True,
        bootstrap_proposal: bool = True,
        q_filter: bool = True,
        **kwargs: Any,
    ):
        for name, value in (("propose", propose), ("bootstrap_proposal", bootstrap_proposal), ("q_filter", q_filter)):
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"{name} must be True or False, got {value!r}")
        buffer_kwargs = kwargs.get("replay_buffer_kwargs") or {}
        # the demo share is a buffer setting: only for the demo buffers that DEX picks itself
        if kwargs.get("replay_buffer_class") is None:
            kwargs["replay_buffer_kwargs"] = {"demo_ratio": self.default_demo_ratio, **buffer_kwargs}
        init_setup_model = kwargs.pop("_init_setup_model", True)
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        self.propose = bool(propose)
        self.bootstrap_proposal = bool(bootstrap_proposal)
        self.q_filter = bool(q_filter)
        self._acting_support: tuple[th.Tensor, th.Tensor] | None = None
        self._proposal_counts = np.zeros(2, dtype=np.int64)  # (steps that took the proposal, guided acting steps)
        if init_setup_model:
            self._setup_model()

    # ---------------------------------------------------------------------------------------- the update
    def _uses_estimates(self) -> bool:
        return super()._uses_estimates() or self.bootstrap_proposal

    def _target_proposal(self, batch: Minibatch) -> th.Tensor | None:
        """Step 2: ``π̂ᵉ(s')``, which the target bootstraps from where ``Q'(s', π̂ᵉ(s')) > Q'(s', π'(s'))``."""
        return batch.expert_next if self.bootstrap_proposal else None

    def _actor_term(self, batch: Minibatch, log: TrainLog) -> ActorTerm | None:
        """Step 3: ``α·mean(𝟙[Q(s, π̂ᵉ(s)) > Q(s, π(s))]·d(π(s), π̂ᵉ(s)))``."""
        if not (self.q_filter and self._guided()):
            return super()._actor_term(batch, log)
        alpha, expert, states = batch.alpha, batch.expert, cast(th.Tensor, batch.replay.observations)
        assert alpha is not None and expert is not None  # set by _draw_minibatches (or the step, for online BC)

        def filtered_guidance(actions_pi: th.Tensor) -> th.Tensor:
            with th.no_grad():
                _, _, expert_better = preferred(self.critic, states, actions_pi.detach(), expert)
            distance = (action_distance(actions_pi, expert) * expert_better.squeeze(-1)).mean()
            log.add(guidance_distance=distance, q_filter_rate=expert_better.float().mean())
            return alpha * distance

        return filtered_guidance

    def _prepare_train(self) -> tuple[float, float] | None:
        # the normaliser moves with the data: the acting support is re-normalised for the next rollout
        self._acting_support = None
        return super()._prepare_train()

    def _record_train(self, log: TrainLog) -> None:
        super()._record_train(log)
        taken, steps = self._proposal_counts
        if steps:
            self.logger.record("rollout/proposal_rate", taken / steps)
        self._proposal_counts[:] = 0

    # --------------------------------------------------------------------------------------------- acting
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step 1: the exploration action around ``argmax over {π(s), π̂ᵉ(s)} of Q(s, ·)``."""
        if not self.propose or self.num_timesteps < learning_starts or not isinstance(self.action_space, spaces.Box):
            return super()._sample_action(learning_starts, action_noise, n_envs)
        if self.policy.training:
            self.policy.set_training_mode(False)
        with th.no_grad():
            states = self.policy.state(obs_as_tensor(self._last_obs, self.device))  # type: ignore[arg-type]
            own = self.actor.mu(states)
            proposal = self._proposal(states)
            actions, _, chosen = preferred(self.critic, states, own, proposal)
        self._proposal_counts += (int(chosen.sum()), len(chosen))
        scaled_action = actions.cpu().numpy()
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled_action), scaled_action

    def _proposal(self, states: th.Tensor) -> th.Tensor:
        """``π̂ᵉ`` at the agent's states, against every demo transition."""
        if not self.expert.uses_support:
            return self.expert.estimate(states, None, None)
        if self._acting_support is None:
            demos = self._as_states(self.replay_buffer.demo_transitions(self._vec_normalize_env, next_actions=False))
            self._acting_support = demos.observations, demos.actions
        return self.expert.estimate(states, *self._acting_support)

    def learn(
        self: SelfProDEX,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "ProDEX",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfProDEX:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_acting_support", "_proposal_counts"]
