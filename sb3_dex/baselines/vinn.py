"""VINN: the demonstrations used directly as a non-parametric policy (kNN locally weighted regression)."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs, Schedule

from sb3_dex.baselines.imitation import ImitationAlgorithm
from sb3_dex.common.demo_learning import DemoSource
from sb3_dex.estimators import KNNExpert
from sb3_dex.normalization import NormalizedInputMixin, StateExtractor, check_extractor


class KNNPolicy(BasePolicy):
    """A policy that regresses actions over a support set of (state, action) pairs with :class:`~sb3_dex.KNNExpert`.

    The support set is kept in buffers, so it is saved and loaded with the policy's weights (the buffers take the
    size of the saved set on load).

    :param observation_space: observation space
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule (unused: nothing is trained)
    :param k: number of neighbours
    :param temperature: kernel temperature of the neighbour weights
    :param features_extractor_class: maps observations to the states of the support set
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: divide image observations by 255
    """

    support_states: th.Tensor
    support_actions: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        k: int = 5,
        temperature: float = 1.0,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.estimator = KNNExpert(k=k, temperature=temperature)
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.features_extractor = self.make_features_extractor()
        self.register_buffer("support_states", th.zeros(0, self.features_extractor.features_dim))
        self.register_buffer("support_actions", th.zeros(0, get_action_dim(self.action_space)))

    def set_support(self, states: th.Tensor, actions: th.Tensor) -> None:
        """Use these (state, scaled action) pairs as the support set."""
        if len(states) < self.estimator.k:
            raise ValueError(f"k = {self.estimator.k} is larger than the support set ({len(states)} demo transitions)")
        self.support_states = states.detach().to(self.device).float()
        self.support_actions = actions.detach().to(self.device).float()

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        if len(self.support_states) == 0:
            raise RuntimeError("the policy has no support set yet: call learn() first (it reads the demonstrations)")
        states = self.extract_features(observation, self.features_extractor)  # type: ignore[arg-type]
        return self.estimator.estimate(states, self.support_states, self.support_actions)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        for name in ("support_states", "support_actions"):
            if prefix + name in state_dict:
                setattr(self, name, th.empty_like(state_dict[prefix + name], device=getattr(self, name).device))
        super()._load_from_state_dict(state_dict, prefix, *args)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            k=self.estimator.k,
            temperature=self.estimator.temperature,
            lr_schedule=self._dummy_schedule,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
        )
        return data


class VINNPolicy(NormalizedInputMixin, KNNPolicy):
    """The VINN policy: kNN regression in the normalised ``observation ‖ desired_goal`` space.

    :param observation_space: observation space (Box or Dict)
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule (unused)
    :param k: number of neighbours (DEX's kNN estimator: 5)
    :param temperature: kernel temperature of the neighbour weights (1, on raw distances)
    :param input_keys: dict keys of the state (see :class:`~sb3_dex.common.policies.DEXPolicy`)
    :param normalize_observations: normalise the state with the demo states' statistics
    :param raw_clip: clip of raw values before normalising (reference: 200)
    :param norm_clip: clip of normalised values (reference: 5)
    :param norm_eps: std floor (reference: 0.01)
    :param features_extractor_class: kept for SB3 compatibility; only the state extractor is supported
    :param features_extractor_kwargs: kept for SB3 compatibility
    :param normalize_images: kept for SB3 compatibility
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        k: int = 5,
        temperature: float = 1.0,
        input_keys: str | tuple[str, ...] | list[str] = "auto",
        normalize_observations: bool = True,
        raw_clip: float = 200.0,
        norm_clip: float = 5.0,
        norm_eps: float = 0.01,
        features_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
    ):
        check_extractor(features_extractor_class)
        self._init_normalizer(observation_space, input_keys, normalize_observations, raw_clip, norm_clip, norm_eps)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            k=k,
            temperature=temperature,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
        )


class VINN(ImitationAlgorithm):
    """
    VINN: the demonstrations themselves as the policy, by k-nearest-neighbour locally weighted regression.
    Paper: Pari et al., "The Surprising Effectiveness of Representation Learning for Visual Imitation", RSS 2022,
    https://arxiv.org/abs/2112.01511

    The action at a state is DEX's kNN-LWR estimate (:class:`~sb3_dex.KNNExpert`: the k nearest demo states, weights
    ``softmax(-d / T)``) over *every* demo transition with its original goal, in the normalised
    ``observation ‖ desired_goal`` space (statistics of the demo states). VINN learns representations with
    self-supervision from images; on state observations the normalised state is the representation.

    Nothing is trained: ``learn()`` reads the demonstrations (collecting them with the env's scripted expert if none
    were given) and builds the support set, which is saved with the model; ``total_timesteps`` is not used, and
    callbacks see a single step. Evaluate it like the RL baselines (``predict``, ``evaluate_policy``).

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv), used to collect demos and to evaluate
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None (reference: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`VINNPolicy`: ``k``, ``temperature``, ...)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the policy at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": VINNPolicy, "MultiInputPolicy": VINNPolicy}
    policy: VINNPolicy

    def __init__(
        self,
        policy: str | type[VINNPolicy],
        env: GymEnv | str | None,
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
            0.0,
            1,
            demonstrations,
            n_demos,
            demo_seed,
            demo_cache_dir,
            trust_demo_file,
            stats_window_size,
            tensorboard_log,
            policy_kwargs,
            verbose,
            seed,
            device,
        )
        if _init_setup_model:
            self._setup_model()

    def _fit(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
        demos = self.replay_buffer.demo_transitions(  # type: ignore[union-attr]
            env=self._vec_normalize_env, next_actions=False
        )
        with th.no_grad():
            self.policy.set_support(self.policy.state(demos.observations), demos.actions)
        self.logger.record("train/n_support", len(demos.actions))
        self._step_done(callback, log_interval)
