"""BC: behaviour cloning, a deterministic policy regressed on the demonstrations."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs, Schedule
from stable_baselines3.td3.policies import Actor
from torch import nn

from sb3_dex.baselines.imitation import ImitationAlgorithm
from sb3_dex.common.demo_learning import DemoSource
from sb3_dex.common.training import optimize
from sb3_dex.estimators import action_distance
from sb3_dex.normalization import NormalizedInputMixin, StateExtractor, check_extractor


class ActorPolicy(BasePolicy):
    """A policy that is only SB3's deterministic TD3 actor (tanh output) and its optimizer.

    :param observation_space: observation space
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule
    :param net_arch: hidden layers (default 3x256)
    :param activation_fn: activation function
    :param features_extractor_class: features extractor
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: divide image observations by 255
    :param optimizer_class: optimizer (default Adam)
    :param optimizer_kwargs: optimizer keyword arguments
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.net_arch = [256, 256, 256] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        features_extractor = self.make_features_extractor()
        self.actor = Actor(
            self.observation_space,
            self.action_space,  # type: ignore[arg-type]
            self.net_arch,
            features_extractor,
            features_extractor.features_dim,
            self.activation_fn,
            self.normalize_images,
        )
        self.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.actor(observation)  # type: ignore[arg-type]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            lr_schedule=self._dummy_schedule,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
        )
        return data


class BCPolicy(NormalizedInputMixin, ActorPolicy):
    """The BC policy: a deterministic actor reading the normalised ``observation ‖ desired_goal`` state.

    :param observation_space: observation space (Box or Dict)
    :param action_space: action space (Box)
    :param lr_schedule: learning-rate schedule
    :param net_arch: hidden layers (default 3x256, like the RL baselines' actors)
    :param activation_fn: activation function (default ReLU)
    :param input_keys: dict keys fed to the network (see :class:`~sb3_dex.common.policies.DEXPolicy`)
    :param normalize_observations: normalise the input with the demo states' statistics
    :param raw_clip: clip of raw values before normalising (reference: 200)
    :param norm_clip: clip of normalised values (reference: 5)
    :param norm_eps: std floor (reference: 0.01)
    :param features_extractor_class: kept for SB3 compatibility; only the state extractor is supported
    :param features_extractor_kwargs: kept for SB3 compatibility
    :param normalize_images: kept for SB3 compatibility
    :param optimizer_class: optimizer (default Adam)
    :param optimizer_kwargs: optimizer keyword arguments
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        input_keys: str | tuple[str, ...] | list[str] = "auto",
        normalize_observations: bool = True,
        raw_clip: float = 200.0,
        norm_clip: float = 5.0,
        norm_eps: float = 0.01,
        features_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        check_extractor(features_extractor_class)
        self._init_normalizer(observation_space, input_keys, normalize_observations, raw_clip, norm_clip, norm_eps)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )


class BC(ImitationAlgorithm):
    """
    BC: behaviour cloning, supervised regression of the demo actions on the demo states.
    Paper: Pomerleau, "Efficient Training of Artificial Neural Networks for Autonomous Navigation", 1991.

    The policy is a deterministic 3x256 ReLU actor with tanh output on the normalised ``observation ‖ desired_goal``
    state (statistics of the demo states), trained with the loss ``mean ‖π(s) - a_d‖² / dim_a`` on minibatches of
    every demo transition with its original goal. It never acts in the env while learning: ``learn(n)`` runs ``n``
    gradient steps, and callbacks see one step per gradient step (an ``EvalCallback(eval_freq=k)`` evaluates every
    ``k`` gradient steps). Evaluate it like the RL baselines (``predict``, ``evaluate_policy``).

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv), used to collect demos and to evaluate
    :param learning_rate: Adam learning rate (constant or schedule)
    :param batch_size: minibatch size
    :param demonstrations: demo file, :class:`~sb3_dex.demos.Demonstrations`, list of episodes, or ``None`` (collect
        with the env's scripted expert)
    :param n_demos: episodes to collect when ``demonstrations`` is None (reference: 100)
    :param demo_seed: seed of the demo collection (default: the model's seed, else 0)
    :param demo_cache_dir: folder of the demo cache (default ``$SB3_DEX_CACHE_DIR`` or ``~/.cache/sb3_dex/demos``)
    :param trust_demo_file: allow pickle when reading SurRoL-style demo files (only for files you trust)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: policy keyword arguments (see :class:`BCPolicy`)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the network at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": BCPolicy, "MultiInputPolicy": BCPolicy}
    policy: BCPolicy

    def __init__(
        self,
        policy: str | type[BCPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        batch_size: int = 128,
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
            learning_rate,
            batch_size,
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
        self._demo_data: Any = None
        if _init_setup_model:
            self._setup_model()

    def _fit(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
        self._demo_data = self.replay_buffer.demo_transitions(  # type: ignore[union-attr]
            env=self._vec_normalize_env, next_actions=False
        )
        while self.num_timesteps < total_timesteps:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self.train(gradient_steps=1, batch_size=self.batch_size)
            if not self._step_done(callback, log_interval):
                break

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """``gradient_steps`` supervised steps on random minibatches of the demo transitions."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        data = self._demo_data
        for _ in range(gradient_steps):
            index = th.randint(len(data.actions), (batch_size,), device=data.actions.device)
            observations = (
                {key: value[index] for key, value in data.observations.items()}
                if isinstance(data.observations, dict)
                else data.observations[index]
            )
            loss = action_distance(self.policy.actor(observations), data.actions[index]).mean()
            self.logger.record_mean("train/bc_loss", optimize(self.policy.optimizer, loss).item())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_demo_data"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []
