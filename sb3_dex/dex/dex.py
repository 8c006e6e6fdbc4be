"""DEX: Demonstration-guided EXploration (Huang et al., ICRA 2023), as an SB3 TD3 subclass."""

from __future__ import annotations

from typing import Any, ClassVar, Literal, TypeVar, cast

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer
from sb3_dex.common.ddpg_family import ActorTerm, DDPGFamily, Minibatch, TargetTerm
from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import TargetClip, UpdateLoop
from sb3_dex.common.policies import DEXPolicy
from sb3_dex.common.training import TrainLog
from sb3_dex.estimators import BCExpert, ExpertEstimator, KNNExpert, action_distance

SelfDEX = TypeVar("SelfDEX", bound="DEX")
Guidance = Literal["both", "actor", "none"]


class DEX(DemoLearningMixin, DDPGFamily):
    """
    DEX: Demonstration-guided EXploration (DDPG + HER guided by an estimated expert action).
    Paper: Huang et al., "Demonstration-Guided Reinforcement Learning with Efficient Exploration for Task Automation
    of Surgical Robot", ICRA 2023, https://arxiv.org/abs/2302.09772 (reference code: med-air/DEX)

    Both the critic target and the actor loss are penalised by ``α·d(π(s), π̂ᵉ(s))``, the distance between the
    agent's action and the expert's action estimated at that state (kNN-LWR over demo states, or a BC network),
    with ``d(a, b) = ‖a - b‖² / dim_a``. The defaults are the paper's DDPG settings: one critic, no target-policy
    smoothing, no policy delay, 3x256 ReLU nets, Gaussian exploration noise 0.1, 1000 random warm-up steps and 40
    gradient steps per 50-step episode.

    Demonstrations: a file, a :class:`~sb3_dex.demos.Demonstrations`, a list of episode dicts, or ``None``: then DEX
    collects ``n_demos`` successful episodes with the env's scripted expert (``expert_action(obs)`` or SurRoL's
    ``get_oracle_action``) before learning, caches them on disk and logs it.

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
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param policy_delay: update the actor every ``policy_delay`` critic updates (DDPG/DEX: 1)
    :param target_policy_noise: std of the target-policy smoothing noise (DDPG/DEX: 0)
    :param target_noise_clip: clip of the target-policy smoothing noise
    :param alpha: guidance weight α (paper: 5), a float or a schedule of the remaining progress (1 → 0)
    :param guidance: where the guidance term applies: ``"both"`` (DEX), ``"actor"`` (DEX-RA) or ``"none"`` (DEX-AC)
    :param expert_estimator: ``"knn"`` (kNN-LWR, default), ``"bc"`` (DEX-BC) or an :class:`ExpertEstimator`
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
    :param action_l2: weight of the actor's action penalty ``mean(π(s)²)`` (reference: 1)
    :param target_clip: clip of the critic target: ``"auto"`` uses ``[-5/(1-γ), 0]`` when all rewards seen before the
        first update (demos included) are sparse in {-1, 0}, and no clip otherwise; a ``(low, high)`` pair; or ``None``
    :param bc_kwargs: options of the BC estimator (``net_arch``, ``learning_rate``, ``pretrain_steps``, ``online``, ``ema``)
    :param update_loop: ``"fast"``: every minibatch, demo batch and kNN estimate of a ``train()`` call drawn in one go,
        fused optimiser and target updates; ``"reference"``: one minibatch at a time with SB3's own calls, so that
        with α = 0 DEX is SB3's TD3 + HER bit for bit (see :mod:`sb3_dex.common.ddpg_family`)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`~sb3_dex.common.policies.DEXPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": DEXPolicy, "MultiInputPolicy": DEXPolicy}
    #: the reference clips DEX's critic target to [-5 / (1 - γ), 0]: the guidance penalty lowers it below the returns
    target_bound = 5.0
    #: DDPG's single critic unless ``policy_kwargs`` says otherwise
    default_n_critics = 1
    policy: DEXPolicy
    replay_buffer: DemoHerReplayBuffer | DemoReplayBuffer  # type: ignore[assignment]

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
        expert_estimator: str | ExpertEstimator = "knn",
        k: int = 5,
        knn_support: Literal["batch", "all"] = "batch",
        demo_batch_size: int = 128,
        demonstrations: DemoSource = None,
        n_demos: int = 100,
        demo_seed: int | None = None,
        demo_cache_dir: str | None = None,
        trust_demo_file: bool = False,
        action_l2: float = 1.0,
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
            demo_batch_size=demo_batch_size,
            demonstrations=demonstrations,
            n_demos=n_demos,
            demo_seed=demo_seed,
            demo_cache_dir=demo_cache_dir,
            trust_demo_file=trust_demo_file,
            target_clip=target_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.alpha = alpha
        self.guidance = guidance
        self.expert_estimator = expert_estimator
        self.k = k
        self.knn_support = knn_support
        self.bc_kwargs = dict(bc_kwargs or {})
        self._bc_pretrained = False
        self._check_hyperparameters()
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------------------- set-up
    def _check_hyperparameters(self) -> None:
        if self.guidance not in ("both", "actor", "none"):
            raise ValueError(f"guidance must be 'both' (DEX), 'actor' (DEX-RA) or 'none' (DEX-AC), got {self.guidance!r}")
        if not callable(self.alpha):
            self._validated_alpha(self.alpha)
        if not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        if self.knn_support not in ("batch", "all"):
            raise ValueError(f"knn_support must be 'batch' or 'all', got {self.knn_support!r}")
        if self.knn_support == "batch" and self.expert_estimator == "knn" and self.k > self.demo_batch_size:
            raise ValueError(f"k = {self.k} is larger than the kNN support set (demo_batch_size = {self.demo_batch_size})")
        if not isinstance(self.expert_estimator, str):
            if not isinstance(self.expert_estimator, ExpertEstimator):
                raise TypeError("expert_estimator must be 'knn', 'bc' or an object with `uses_support` and `estimate()`")
        elif self.expert_estimator not in ("knn", "bc"):
            raise ValueError(f"expert_estimator must be 'knn', 'bc' or an ExpertEstimator, got {self.expert_estimator!r}")

    @staticmethod
    def _validated_alpha(value: Any) -> float:
        alpha = float(value)
        if not np.isfinite(alpha) or alpha < 0:
            raise ValueError(f"alpha must be a finite number >= 0, got {value!r}")
        return alpha

    def _setup_model(self) -> None:
        super()._setup_model()
        self._setup_estimator()

    def _setup_estimator(self) -> None:
        if self.expert_estimator == "knn":
            self.expert: Any = KNNExpert(k=int(self.k))
        elif self.expert_estimator == "bc":
            action_dim = int(np.prod(self.action_space.shape))  # type: ignore[arg-type]
            self.expert = BCExpert(self.policy.normalizer.state_dim, action_dim, **self.bc_kwargs).to(self.device)
        else:
            self.expert = self.expert_estimator

    # ----------------------------------------------------------------------- the DEX update (paper, Eq. 3-5)
    # DDPG + HER's update (:class:`~sb3_dex.common.ddpg_family.DDPGFamily`) with the two guidance terms below
    def _prepare_train(self) -> tuple[float, float] | None:
        target_clip = super()._prepare_train()
        if isinstance(self.expert, BCExpert) and not self._bc_pretrained:
            self._pretrain_bc()
        return target_clip

    def _target_term(self, batch: Minibatch) -> TargetTerm | None:
        """Eq. 3, the critic target: ``y = r + γ·Q'(s', π'(s')) - α·d(π'(s'), π̂ᵉ(s'))``."""
        if not (self._guided() and self.guidance == "both"):
            return None
        alpha, expert_next = batch.alpha, batch.expert_next
        assert alpha is not None and expert_next is not None  # set by _draw_minibatches when guided
        return lambda next_actions: alpha * action_distance(next_actions, expert_next).unsqueeze(-1)

    def _actor_term(self, batch: Minibatch, log: TrainLog) -> ActorTerm | None:
        """Eq. 4, the actor loss: ``L_π = -Q(s, π(s)) + α·d(π(s), π̂ᵉ(s))``."""
        if not self._guided():
            return None
        alpha, expert = batch.alpha, batch.expert
        assert alpha is not None and expert is not None  # set by _draw_minibatches (or the step, for online BC)

        def guidance(actions_pi: th.Tensor) -> th.Tensor:
            distance = action_distance(actions_pi, expert).mean()
            log.add(guidance_distance=distance)
            return alpha * distance

        return guidance

    def _draw_minibatches(self, n_batches: int, batch_size: int) -> Minibatch:
        """The replay batches, the demo batches that are the kNN support sets (the reference's ``her_seq`` sampler:
        ``(s_d, a_d)`` for the actor term, ``(s'_d, a'_d)`` for the target), and Eq. 5's ``π̂ᵉ(s)``, ``π̂ᵉ(s')`` at
        the replay states, all at once (an online BC estimate changes every step: it is made in the step)."""
        batch = super()._draw_minibatches(n_batches, batch_size)
        if not self._uses_estimates():
            # with α = 0 no demo batch is drawn at all, so DEX reduces to TD3 + HER exactly (same random stream)
            return batch
        batch.alpha = self._current_alpha()
        if self.expert.uses_support:
            batch.demo = self._sample_demos(n_batches, self.demo_batch_size, next_actions=True)
        elif self._trains_bc_online():
            batch.demo = self._bc_batches(n_batches, self.demo_batch_size)
        if not self._trains_bc_online():
            batch.expert, batch.expert_next = self._estimate(batch)
        return batch

    def _gradient_step(self, batch: Minibatch, target_clip: tuple[float, float] | None, log: TrainLog) -> None:
        if self._trains_bc_online():
            log.add(bc_loss=self.expert.train_step(batch.demo.observations, batch.demo.actions))
            batch.expert, batch.expert_next = self._estimate(batch)
        super()._gradient_step(batch, target_clip, log)

    def _plain_step(self) -> bool:
        return not self._trains_bc_online()

    def _record_train(self, log: TrainLog) -> None:
        super()._record_train(log)
        self.logger.record("train/alpha", self._current_alpha())

    def _estimate(self, batch: Minibatch) -> tuple[th.Tensor, th.Tensor]:
        """``π̂ᵉ`` at the replay states and next states of ``batch``, each minibatch against its own support set."""
        # the normalised states (_as_states), never observation dicts
        states = cast(th.Tensor, batch.replay.observations)
        next_states = cast(th.Tensor, batch.replay.next_observations)
        with th.no_grad():
            if not self.expert.uses_support:
                return self.expert.estimate(states, None, None), self.expert.estimate(next_states, None, None)
            if self.knn_support == "all":
                support, n = self._as_states(self.replay_buffer.demo_transitions(env=self._vec_normalize_env)), 1
            else:
                support, n = batch.demo, batch.n_batches
            support_states = support.observations.unflatten(0, (n, -1))
            support_next = support.next_observations.unflatten(0, (n, -1))
            queries = th.stack((states, next_states)).unflatten(1, (batch.n_batches, -1))  # (2, n_batches, B, D)
            keys = th.stack((support_states, support_next))  # (2, n, M, D)
            values = th.stack((support.actions, support.next_actions)).unflatten(1, (n, -1))
            expert, expert_next = self._estimate_batched(queries, keys, values).flatten(1, 2)
        return expert, expert_next

    def _estimate_batched(self, states: th.Tensor, support_states: th.Tensor, support_actions: th.Tensor) -> th.Tensor:
        """The estimator over leading batch axes (kNN in one call; other estimators one support set at a time)."""
        if isinstance(self.expert, KNNExpert):
            return self.expert.estimate(states, support_states, support_actions)
        leading = states.shape[:-2]
        queries = zip(
            states.flatten(0, -3),
            support_states.expand(*leading, *support_states.shape[-2:]).flatten(0, -3),
            support_actions.expand(*leading, *support_actions.shape[-2:]).flatten(0, -3),
            strict=True,
        )
        return th.stack([self.expert.estimate(*query) for query in queries]).unflatten(0, leading)

    def _guided(self) -> bool:
        return self._current_alpha() > 0 and self.guidance != "none"

    def _uses_estimates(self) -> bool:
        """Whether the gradient steps need the expert estimates (DEX: only for its guidance terms)."""
        return self._guided()

    def _trains_bc_online(self) -> bool:
        return self._uses_estimates() and isinstance(self.expert, BCExpert) and self.expert.online

    def _current_alpha(self) -> float:
        value = self.alpha(self._current_progress_remaining) if callable(self.alpha) else self.alpha
        return self._validated_alpha(value)

    def _bc_batches(self, n_batches: int, batch_size: int) -> Any:
        """The demo minibatches that the online BC estimator trains on, with normalised states (DEX-BC: the
        HER-relabelled demo batches, as the kNN support sets are)."""
        return self._sample_demos(n_batches, batch_size, next_actions=True)

    def _bc_pretraining_batch(self) -> Any:
        """One demo minibatch of the BC estimator's pretraining, with normalised states (DEX-BC: HER-relabelled)."""
        demo = self.replay_buffer.sample_demos(self.demo_batch_size, env=self._vec_normalize_env)
        # only the states: BC reads no next states, so normalising them would be wasted in every pretraining step
        with th.no_grad():
            return demo._replace(observations=self.policy.state(demo.observations))

    def _pretrain_bc(self) -> None:
        losses = []
        for _ in range(self.expert.pretrain_steps):
            demo = self._bc_pretraining_batch()
            losses.append(self.expert.train_step(demo.observations, demo.actions))
        if losses:
            self.logger.record("train/bc_pretrain_loss", losses[-1].item())
        self._bc_pretrained = True

    def learn(
        self: SelfDEX,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DEX",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDEX:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # ------------------------------------------------------------------------------------------ save/load
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "expert"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        if self.expert_estimator == "bc":
            state_dicts = [*state_dicts, "expert", "expert.optimizer"]
        return state_dicts, variables
