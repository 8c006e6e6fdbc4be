"""ProDEX: DEX whose expert estimate is also an action proposal that the critic may choose."""

from __future__ import annotations

import logging
from typing import Any, ClassVar, Literal, TypeVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer, take_rows
from sb3_dex.common.checks import check_real
from sb3_dex.common.critics import preferred, q_values, smallest
from sb3_dex.common.ddpg_family import ActorTerm, Minibatch
from sb3_dex.common.demo_learning import DemoSource
from sb3_dex.common.off_policy import TargetClip, UpdateLoop
from sb3_dex.common.policies import BoundedCorrection, DEXPolicy
from sb3_dex.common.training import TrainLog
from sb3_dex.dex import DEX
from sb3_dex.dex.dex import Guidance
from sb3_dex.estimators import ExpertEstimator, action_distance

SelfProDEX = TypeVar("SelfProDEX", bound="ProDEX")
logger = logging.getLogger("sb3_dex")
# CRR's bound on the advantage weights: one lucky transition cannot take over a batch
ADVANTAGE_WEIGHT_CLIP = 20.0


class ProDEX(DEX):
    """
    ProDEX: DEX whose actor starts as, and is deployed beside, a behaviour-cloned expert estimate, learns by an
    advantage-weighted regression, and takes the estimate as an action proposal that the critics may choose
    (sb3-dex's own method; ``docs/prodex.md`` has its results against DEX and how each default was chosen).

    DEX's kNN estimate over a relabelled demo batch is poor where the agent goes on the bimanual tasks, while a BC
    network of the same demos is a good policy there. ProDEX keeps DEX's update and changes, by default:

    1. **the estimate**: a BC network (``expert_estimator="bc"``) trained on the demos with their own goals, before
       learning (``bc_kwargs["pretrain_steps"]``, 10k) and one step per gradient step (it follows the normaliser),
       used as the Polyak average of its weights (``bc_kwargs["ema"]``, 0.01);
    2. **the start**: the actor and its target start as the pretrained BC network (``bc_init``);
    3. **the actor loss**: DEX's ``-Q(s, π(s))`` is replaced by an advantage-weighted regression onto the replay
       batch's stored actions that the critics value above the actor's own (``advantage_temperature`` λ = 0.1, CRR),
       plus DEX's guidance ``α·d(π(s), π̂ᵉ(s))``, without the action penalty (``action_l2=0``);
    4. **proposals** (IBRL, Hu et al., 2023): explore around whichever of ``π(s)`` and ``π̂ᵉ(s)`` the critic values
       higher (``propose``), and bootstrap the target ``r + γ·max(Q'(s', π'(s')), Q'(s', π̂ᵉ(s'))) - α·d(π'(s'),
       π̂ᵉ(s'))`` (``bootstrap_proposal``), clipped on sparse rewards to their returns' range ``[-1/(1-γ), 0]``
       (DEX's reference clip is five times wider);
    5. **twin critics** (TD3's clipped double Q) for every value comparison and target, and **symmetric sampling**:
       half of every replay batch is demo transitions (``demo_ratio=0.5``), where DEX's share falls from 1 to about
       5 % as the agent's data grows;
    6. **the deployed policy**: the critics' choice between the Polyak average of the actor's weights
       (``averaged_actor``) and the BC estimate (``deploy_proposal``), for exploration, evaluation, ``predict()`` and
       export; the policy holds its own copy of the BC network, so it needs no demos.

    Options that were measured and are off by default: ``scale_alpha`` (TD3+BC's guidance weight, with the critic's
    ``-Q`` term, ``advantage_temperature=0``), ``actor_q_weight`` (that term beside the regression), ``q_filter``,
    ``actor_warmup``, ``residual`` and ``conservative``. With every addition off, DEX's action penalty and target clip,
    one critic, the kNN estimate and the proportional demo share it is DEX.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor and critic (constant or schedule)
    :param buffer_size: replay buffer capacity (agent transitions)
    :param learning_starts: random-action warm-up steps before learning
    :param batch_size: agent minibatch size
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update
    :param action_noise: exploration noise; ``"auto"``: Gaussian with std 0.1 (the paper's), ``None``: none
    :param replay_buffer_class: ``None`` picks :class:`DemoHerReplayBuffer` for goal envs and :class:`DemoReplayBuffer`
        otherwise; any replay buffer class with ``add_demonstrations``/``sample_demos`` works
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``);
        for sb3-dex's demo buffers ``demo_ratio`` defaults to 0.5 here (symmetric sampling)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param policy_delay: update the actor every ``policy_delay`` critic updates (DDPG/DEX: 1)
    :param target_policy_noise: std of the target-policy smoothing noise (DDPG/DEX: 0)
    :param target_noise_clip: clip of the target-policy smoothing noise
    :param alpha: guidance weight α (paper: 5), a float or a schedule of the remaining progress (1 → 0)
    :param guidance: where the guidance term applies: ``"both"`` (DEX), ``"actor"`` (DEX-RA) or ``"none"`` (DEX-AC)
    :param propose: act with the critic's choice between ``π(s)`` and ``π̂ᵉ(s)`` (plus the exploration noise)
    :param bootstrap_proposal: bootstrap the critic target from ``π̂ᵉ(s')`` where the target critic values it higher
    :param q_filter: apply the actor's guidance term only where the critic values ``π̂ᵉ(s)`` above ``π(s)``
    :param scale_alpha: weigh the actor's guidance term by ``α·mean|Q(s, π(s))|`` instead of α (TD3+BC's scale, which
        balances the guidance against the critic's ``-Q`` term: needs ``advantage_temperature=0``)
    :param bc_init: start the actor (and its target) as the BC estimator once it is pretrained (needs
        ``expert_estimator="bc"``; the BC network takes the actor's hidden layers unless ``bc_kwargs`` name them)
    :param actor_warmup: env steps (counted from the start of training) during which the actor is not trained but
        copied from the BC estimator at every ``train()`` call, so that only the critic learns (needs ``bc_init``)
    :param residual: 0: the actor is its own network; above 0 (at most 2, the action range): the actor is
        ``clip(π̂ᵉ(s) + residual·c(s), -1, 1)``, the BC estimator (copied at every ``train()`` call) plus a learnt
        correction ``c`` in [-1, 1] that starts at zero (needs ``bc_init`` and sb3-dex's :class:`DEXPolicy`)
    :param conservative: weight β of a conservative critic term ``β·mean(Q(s, π(s)) - Q(s, a))`` over the replay batch
        (CQL's gap, Kumar et al., 2020, for a deterministic actor): the critic learns to value the actor's own actions no
        higher than the stored ones unless the returns say so (0: off)
    :param advantage_temperature: 0: the actor ascends the critic, ``-Q(s, π(s))``, as DEX's does; above 0 (0.1 by
        default): the temperature λ of an advantage-weighted regression that replaces that term, ``mean(w·d(π(s), a))``
        over the replay batch's stored actions ``a`` with ``w = min(exp((Q(s, a) - Q(s, π(s)))/λ), 20)`` (CRR, Wang et
        al., 2020): the actor moves only towards actions that were taken and that the critic values above its own,
        never along the critic's gradient off the data (needs ``scale_alpha=False``; keep ``action_l2=0`` with it:
        against the regression's distances the action penalty shrinks every action, to about 6/7 of the estimate's
        with α = 5)
    :param actor_q_weight: weight β of the critic's term beside the advantage-weighted regression,
        ``-β·mean Q(s, π(s)) / mean|Q(s, π(s))|`` (TD3+BC's scale-free form): the actor also follows the critic's
        gradient off the data, as DEX's does (0: off, as measured best on GauzeRetrieve, docs/prodex.md; needs
        ``advantage_temperature`` above 0, which otherwise keeps the unscaled ``-Q`` term)
    :param averaged_actor: explore, evaluate, predict and export with the actor's target network, the Polyak average
        (rate ``tau``) of its weights, instead of its latest weights: a network trained at this learning rate swings in
        skill from step to step, its weight average does not (needs sb3-dex's :class:`DEXPolicy`)
    :param deploy_proposal: evaluate, predict and export with the acting rule, the critics' choice between the actor's
        action and the BC estimate's; the policy holds a copy of the BC network (updated at every ``train()`` call), so
        the deployed policy still needs no demos (needs ``bc_init`` and sb3-dex's :class:`DEXPolicy`)
    :param expert_estimator: ``"bc"`` (default, needed by ``bc_init``), ``"knn"`` (kNN-LWR, with ``bc_init=False``
        and ``deploy_proposal=False``) or an :class:`ExpertEstimator`
    :param k: neighbours of the kNN estimator (paper: 5)
    :param knn_support: kNN support set: ``"batch"``, a fresh demo minibatch per gradient step (paper and reference),
        or ``"all"``, every demo transition (its original goals)
    :param demo_batch_size: size of the demo minibatch drawn per gradient step
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect)
    :param n_demos: episodes to collect when ``demonstrations`` is None (paper: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0; the seed used is saved with the
        model, so a reloaded model collects, or loads from the cache, the same episodes)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (DEX's reference: 1; 0 here, see
        ``advantage_temperature``)
    :param target_clip: clip of the critic target: ``"auto"`` uses ``[-1/(1-γ), 0]`` when all rewards seen before the
        first update (demos included) are sparse in {-1, 0}, and no clip otherwise; a ``(low, high)`` pair; or ``None``
    :param bc_kwargs: options of the BC estimator (``net_arch``, ``learning_rate``, ``pretrain_steps``, ``online``,
        ``ema``; ``ema`` defaults to 0.01 here, ``None`` uses the trained network itself)
    :param update_loop: ``"fast"``: every minibatch, demo batch and kNN estimate of a ``train()`` call drawn in one go,
        fused optimiser and target updates; ``"reference"``: one minibatch at a time with SB3's own calls, so that
        with α = 0 DEX is SB3's TD3 + HER bit for bit (see :mod:`sb3_dex.common.ddpg_family`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.DEXPolicy`); ``n_critics``
        defaults to 2 here
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    #: TD3's twin critics: the proposals are chosen by the clipped double-Q value
    default_n_critics: ClassVar[int] = 2
    #: RLPD's symmetric sampling of demo and agent transitions
    default_demo_ratio: ClassVar[float] = 0.5
    #: BC steps before learning: the BC baseline reaches 0.55 on BiPegTransfer-v0 after 10k
    default_bc_pretrain_steps: ClassVar[int] = 10_000
    #: the BC estimate is the average of its network's weights, as the deployed actor is of the actor's
    default_bc_ema: ClassVar[float] = 0.01
    #: the critic target is clipped to the returns' range on sparse rewards: DEX's five-fold wider clip lets the twin
    #: critics' values sink below any return (GauzeRetrieve, docs/prodex.md)
    target_bound = 1.0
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
        policy_delay: int = 1,
        target_policy_noise: float = 0.0,
        target_noise_clip: float = 0.0,
        alpha: float | Schedule = 5.0,
        guidance: Guidance = "both",
        propose: bool = True,
        bootstrap_proposal: bool = True,
        q_filter: bool = False,
        scale_alpha: bool = False,
        bc_init: bool = True,
        actor_warmup: int = 0,
        residual: float = 0.0,
        conservative: float = 0.0,
        advantage_temperature: float = 0.1,
        actor_q_weight: float = 0.0,
        averaged_actor: bool = True,
        deploy_proposal: bool = True,
        expert_estimator: str | ExpertEstimator = "bc",
        k: int = 5,
        knn_support: Literal["batch", "all"] = "batch",
        demo_batch_size: int = 128,
        demonstrations: DemoSource = None,
        n_demos: int = 100,
        demo_seed: int | None = None,
        demo_cache_dir: str | None = None,
        trust_demo_file: bool = False,
        action_l2: float = 0.0,
        target_clip: TargetClip = "auto",
        bc_kwargs: dict[str, Any] | None = None,
        update_loop: UpdateLoop = "fast",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        switches = {
            "propose": propose,
            "bootstrap_proposal": bootstrap_proposal,
            "q_filter": q_filter,
            "scale_alpha": scale_alpha,
            "bc_init": bc_init,
            "averaged_actor": averaged_actor,
            "deploy_proposal": deploy_proposal,
        }
        for name, value in switches.items():
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"{name} must be True or False, got {value!r}")
        if deploy_proposal and not bc_init:
            raise ValueError("deploy_proposal acts with the BC estimator, as a copy of the actor's layers: it needs bc_init")
        if bc_init and expert_estimator != "bc":
            raise ValueError("bc_init starts the actor from the BC estimator: it needs expert_estimator='bc'")
        if isinstance(actor_warmup, (bool, np.bool_)) or not isinstance(actor_warmup, (int, np.integer)):
            raise TypeError(f"actor_warmup must be a number of env steps (an int), got {actor_warmup!r}")
        if actor_warmup < 0 or (actor_warmup and not bc_init):
            raise ValueError(
                f"actor_warmup must be >= 0 and needs bc_init (the actor is the BC estimator meanwhile), got "
                f"actor_warmup={actor_warmup}, bc_init={bc_init}"
            )
        _check_number("residual", residual, "the correction's bound")
        if check_real("residual", residual, low=0, high=2) and not bc_init:
            raise ValueError(f"residual needs bc_init (it corrects the BC estimator), got residual={residual}")
        _check_number("conservative", conservative, "the weight of the critic's gap term")
        check_real("conservative", conservative, low=0)
        _check_number("advantage_temperature", advantage_temperature, "the temperature λ")
        if check_real("advantage_temperature", advantage_temperature, low=0) and scale_alpha:
            raise ValueError(
                "advantage_temperature replaces the actor's -Q(s, π(s)) term, which scale_alpha balances the guidance "
                "against: give scale_alpha=False with it"
            )
        _check_number("actor_q_weight", actor_q_weight, "the weight of the critic's term")
        if check_real("actor_q_weight", actor_q_weight, low=0) and not advantage_temperature:
            raise ValueError(
                "actor_q_weight adds the critic's term to the advantage-weighted actor; with advantage_temperature=0 the "
                "actor loss already is -Q(s, π(s)): give advantage_temperature > 0 with it, or actor_q_weight=0"
            )
        if expert_estimator == "bc":
            bc_kwargs = {"pretrain_steps": self.default_bc_pretrain_steps, "ema": self.default_bc_ema, **(bc_kwargs or {})}
        # the demo share is a setting of sb3-dex's demo buffers; another buffer class keeps its own sampling
        demo_buffer = isinstance(replay_buffer_class, type) and issubclass(
            replay_buffer_class, (DemoHerReplayBuffer, DemoReplayBuffer)
        )
        if replay_buffer_class is None or demo_buffer:
            replay_buffer_kwargs = {"demo_ratio": self.default_demo_ratio, **(replay_buffer_kwargs or {})}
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
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            alpha=alpha,
            guidance=guidance,
            expert_estimator=expert_estimator,
            k=k,
            knn_support=knn_support,
            demo_batch_size=demo_batch_size,
            demonstrations=demonstrations,
            n_demos=n_demos,
            demo_seed=demo_seed,
            demo_cache_dir=demo_cache_dir,
            trust_demo_file=trust_demo_file,
            action_l2=action_l2,
            target_clip=target_clip,
            bc_kwargs=bc_kwargs,
            update_loop=update_loop,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.propose = bool(propose)
        self.bootstrap_proposal = bool(bootstrap_proposal)
        self.q_filter = bool(q_filter)
        self.scale_alpha = bool(scale_alpha)
        self.bc_init = bool(bc_init)
        self.actor_warmup = int(actor_warmup)
        self.residual = float(residual)
        self.conservative = float(conservative)
        self.advantage_temperature = float(advantage_temperature)
        self.actor_q_weight = float(actor_q_weight)
        self.averaged_actor = bool(averaged_actor)
        self.deploy_proposal = bool(deploy_proposal)
        self._demo_support: Any = None
        self._proposal_counts = np.zeros(2, dtype=np.int64)  # (steps that took the proposal, guided acting steps)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        needs_dex_policy = {
            "residual": self.residual,
            "averaged_actor": self.averaged_actor,
            "deploy_proposal": self.deploy_proposal,
        }
        for name, value in needs_dex_policy.items():
            if value and not (isinstance(self.policy_class, type) and issubclass(self.policy_class, DEXPolicy)):
                raise ValueError(f"{name} needs sb3-dex's DEXPolicy (or a subclass), got {self.policy_class!r}")
        if self.residual:
            self.policy_kwargs = {**self.policy_kwargs, "residual_bound": self.residual}
        if self.averaged_actor:
            self.policy_kwargs = {**self.policy_kwargs, "act_with_target": True}
        if self.deploy_proposal:
            self.policy_kwargs = {**self.policy_kwargs, "choose_proposal": True}
        super()._setup_model()

    def _setup_estimator(self) -> None:
        if self.bc_init and "net_arch" not in self.bc_kwargs:
            # the BC network gets the actor's hidden layers, so that the actor can start as it
            hidden = [layer.out_features for layer in self._bc_part(self.actor) if isinstance(layer, nn.Linear)][:-1]
            self.bc_kwargs = {**self.bc_kwargs, "net_arch": hidden}
        super()._setup_estimator()
        if self.bc_init and _layers(self._bc_part(self.actor)) != _layers(self.expert.net):
            raise ValueError(
                "bc_init starts the actor as the BC network, so both need the same layers: give bc_kwargs=dict(net_arch="
                "...) the actor's net_arch (and the policy the BC network's ReLU activation), or bc_init=False"
            )

    # ---------------------------------------------------------------------------------------- the update
    def _uses_estimates(self) -> bool:
        return super()._uses_estimates() or self.bootstrap_proposal

    def _target_proposal(self, batch: Minibatch) -> th.Tensor | None:
        """Step 2: ``π̂ᵉ(s')``, which the target bootstraps from where ``Q'(s', π̂ᵉ(s')) > Q'(s', π'(s'))``."""
        return batch.expert_next if self.bootstrap_proposal else None

    def _actor_loss(self, states: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """With ``advantage_temperature`` the critic's ``-Q(s, π(s))`` leaves the actor loss: the advantage-weighted
        regression of :meth:`_actor_term` takes its place, beside ``-β·mean Q(s, π(s)) / mean|Q(s, π(s))|``
        (``actor_q_weight`` β)."""
        if not self.advantage_temperature:
            return super()._actor_loss(states)
        actions_pi = self.actor.mu(states)
        actor_loss = self.action_l2 * actions_pi.pow(2).mean()
        if self.actor_q_weight:
            q_pi = q_values(self.critic, states, actions_pi, first_only=True)[0]
            # divided by its own scale, the critic's pull keeps its share against the regression as the values grow
            actor_loss = actor_loss - self.actor_q_weight * q_pi.mean() / q_pi.abs().mean().detach().clamp(min=1e-6)
        return actor_loss, actions_pi

    def _actor_term(self, batch: Minibatch, log: TrainLog) -> ActorTerm | None:
        """The guidance below, plus with ``advantage_temperature`` ``mean(w·d(π(s), a))`` at the replay batch's stored
        actions, ``w = min(exp((Q(s, a) - Q(s, π(s)))/λ), 20)``."""
        guidance = self._guidance(batch, log)
        if not self.advantage_temperature:
            return guidance
        states, stored = cast(th.Tensor, batch.replay.observations), batch.replay.actions

        def regression(actions_pi: th.Tensor) -> th.Tensor:
            with th.no_grad():
                weights, advantages = self.advantage_weights(states, stored, actions_pi.detach())
                log.add(advantage_weight=weights.mean(), positive_advantage_rate=(advantages > 0).float().mean())
            loss = (weights * action_distance(actions_pi, stored)).mean()
            return loss if guidance is None else loss + guidance(actions_pi)

        return regression

    def advantage_weights(self, states: th.Tensor, stored: th.Tensor, actions_pi: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The regression weights ``w = min(exp((Q(s, a) - Q(s, π(s)))/λ), 20)`` of the stored actions ``a`` and their
        advantages ``Q(s, a) - Q(s, π(s))`` (clipped double Q)."""
        both = q_values(self.critic, states.repeat(2, 1), th.cat((stored, actions_pi)))
        stored_q, own_q = smallest(both).squeeze(-1).chunk(2)
        advantages = stored_q - own_q
        return (advantages / self.advantage_temperature).exp().clamp(max=ADVANTAGE_WEIGHT_CLIP), advantages

    def _guidance(self, batch: Minibatch, log: TrainLog) -> ActorTerm | None:
        """Step 3: ``α·c·mean(w·d(π(s), π̂ᵉ(s)))`` with ``c = mean|Q(s, π(s))|`` (``scale_alpha``, else 1) and
        ``w = 𝟙[Q(s, π̂ᵉ(s)) > Q(s, π(s))]`` (``q_filter``, else 1)."""
        if not self._guided() or not (self.q_filter or self.scale_alpha):
            return super()._actor_term(batch, log)
        alpha, expert, states = batch.alpha, batch.expert, cast(th.Tensor, batch.replay.observations)
        assert alpha is not None and expert is not None  # set by _draw_minibatches (or the step, for online BC)

        def guidance(actions_pi: th.Tensor) -> th.Tensor:
            distances, weight = action_distance(actions_pi, expert), alpha
            with th.no_grad():
                if self.q_filter:
                    _, _, expert_better = preferred(self.critic, states, actions_pi.detach(), expert)
                    log.add(q_filter_rate=expert_better.float().mean())
                if self.scale_alpha:
                    # TD3+BC's normalisation: the guidance keeps its weight against Q whatever the returns' scale
                    weight = alpha * q_values(self.critic, states, actions_pi.detach(), first_only=True)[0].abs().mean()
                    log.add(guidance_weight=weight)
            if self.q_filter:
                distances = distances * expert_better.squeeze(-1)
            distance = distances.mean()
            log.add(guidance_distance=distance)
            return weight * distance

        return guidance

    def _critic_penalty(self, data: Any, current_q_values: tuple[th.Tensor, ...], log: TrainLog) -> th.Tensor | None:
        """``β·mean(Q(s, π(s)) - Q(s, a))`` (``conservative``): the actor pushes to wherever the critic rates its actions
        higher than the data's, and on the bimanual tasks the critic is wrong about that early on."""
        if not self.conservative:
            return None
        with th.no_grad():
            actions_pi = self.actor.mu(data.observations)
        own = q_values(self.critic, data.observations, actions_pi)
        gap = th.stack([(q_pi - q_data).mean() for q_pi, q_data in zip(own, current_q_values, strict=True)]).sum()
        log.add(conservative_gap=gap.detach() / len(own))
        return self.conservative * gap

    def _actor_step(self, data: Any, term: ActorTerm | None = None) -> th.Tensor:
        if not self._warming_up():
            return super()._actor_step(data, term)
        with th.no_grad():
            return self._guided_actor_loss(data, term)

    def _plain_step(self) -> bool:
        return super()._plain_step() and not (
            self.actor_warmup or self.residual or self.conservative or self.advantage_temperature
        )

    def _warming_up(self) -> bool:
        return self.num_timesteps < self.actor_warmup

    def _prepare_train(self) -> tuple[float, float] | None:
        # the normaliser moves with the data: the demo states are normalised anew for every train() call
        self._demo_support = None
        target_clip = super()._prepare_train()
        if self._warming_up() or self.residual:
            # the BC estimator keeps learning (it follows the normaliser): the actor's copy of it follows too
            self._start_actor_from_bc()
        if self.deploy_proposal:
            # the deployed copy of the BC estimator follows it like the actor's
            self.policy.proposer.load_state_dict(self.expert.policy.state_dict())
        return target_clip

    def _bc_batches(self, n_batches: int, batch_size: int) -> Any:
        """BC learns the demos' own actions for their own goals (a relabelled goal would pair an action with a goal
        that the expert was not heading for)."""
        support = self._demo_transitions()
        return take_rows(support, th.randint(len(support.actions), (n_batches * batch_size,), device=self.device))

    def _bc_pretraining_batch(self) -> Any:
        return self._bc_batches(1, self.demo_batch_size)

    def _pretrain_bc(self) -> None:
        logger.info(
            "%s: pretraining its BC estimator for %d steps on the demonstrations before the first update",
            type(self).__name__,
            self.expert.pretrain_steps,
        )
        super()._pretrain_bc()
        if self.bc_init:
            self._start_actor_from_bc()
        if self._warming_up():
            logger.info(
                "%s: its actor is the BC estimator until env step %d; until then only the critic learns (actor_warmup)",
                type(self).__name__,
                self.actor_warmup,
            )

    def _start_actor_from_bc(self) -> None:
        """The actor and its target start as the pretrained BC network (with ``residual``: their base does)."""
        for actor in (self.actor, self.actor_target):
            self._bc_part(actor).load_state_dict(self.expert.policy.state_dict())

    def _bc_part(self, actor: Any) -> nn.Sequential:
        """The part of an actor that is a copy of the BC network: the whole network, or with ``residual`` its base."""
        return cast(BoundedCorrection, actor.mu).base if self.residual else actor.mu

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
            own = (self.actor_target if self.averaged_actor else self.actor).mu(states)
            proposal = self._proposal(states)
            actions, _, chosen = preferred(self.critic, states, own, proposal)
        self._proposal_counts += (int(chosen.sum()), len(chosen))
        return self._with_noise(actions.cpu().numpy(), action_noise)

    def _proposal(self, states: th.Tensor) -> th.Tensor:
        """``π̂ᵉ`` at the agent's states (a kNN estimate against every demo transition)."""
        if not self.expert.uses_support:
            return self.expert.estimate(states, None, None)
        support = self._demo_transitions()
        return self.expert.estimate(states, support.observations, support.actions)

    def _demo_transitions(self) -> Any:
        """Every demo transition with its original goal, in the normalised state space of this train() call."""
        if self._demo_support is None:
            demos = self.replay_buffer.demo_transitions(self._vec_normalize_env, next_actions=False)
            self._demo_support = self._as_states(demos)
        return self._demo_support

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
        return [*super()._excluded_save_params(), "_demo_support", "_proposal_counts"]


def _check_number(name: str, value: Any, meaning: str) -> None:
    """A TypeError unless ``value`` is a real number (bools are not), before its range is checked."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise TypeError(f"{name} must be a number ({meaning}), got {value!r}")


def _layers(network: nn.Module) -> list[tuple[str, list[tuple[int, ...]]]]:
    """The layer types and parameter shapes of a network, in order."""
    return [(type(m).__name__, [tuple(p.shape) for p in m.parameters(recurse=False)]) for m in network.modules()][1:]
