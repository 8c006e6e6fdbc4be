"""SQIL: soft Q imitation learning on SAC, as the DEX reference's ``sqil`` agent."""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_dex.baselines.sac import NormalizedSAC
from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import UpdateLoop
from sb3_dex.common.policies import NormalizedSACPolicy
from sb3_dex.common.training import TrainLog


class SQIL(DemoLearningMixin, NormalizedSAC):
    """
    SQIL: imitation by soft Q-learning with constant rewards, 1 for demonstrated transitions and 0 for the agent's.
    Paper: Reddy et al., "SQIL: Imitation Learning via Reinforcement Learning with Sparse Rewards", ICLR 2020,
    https://arxiv.org/abs/1905.11108

    Every gradient step of :class:`~sb3_dex.baselines.NormalizedSAC` becomes two rounds (each an α, critic and actor
    update), followed by one soft target update: the replay batch with every reward set to 0, then a demo batch
    (HER-relabelled) with every reward set to 1. The environment's reward is never used. As in the reference, the
    replay batch also draws the demos by default (``demo_in_replay``), which get reward 0 there.

    :param policy: policy class or alias (``"MultiInputPolicy"`` for goal envs, ``"MlpPolicy"``)
    :param env: the environment (gymnasium id, env or VecEnv)
    :param learning_rate: learning rate of actor, critics and entropy coefficient (reference: 1e-4)
    :param buffer_size: replay buffer capacity (agent transitions)
    :param learning_starts: random-action warm-up steps before learning (reference: 1000)
    :param batch_size: replay minibatch size (reference: 128)
    :param tau: soft target update coefficient
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (reference: 40 per 50-step episode)
    :param action_noise: extra exploration noise on top of the stochastic policy (reference: none)
    :param replay_buffer_class: ``None`` picks the demo-holding buffer that fits the env
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (e.g. ``n_sampled_goal``, ``demo_in_replay``)
    :param optimize_memory_usage: SB3's memory-efficient buffer variant (not with HER)
    :param n_steps: n-step returns (only with SB3's default buffers, so only 1 here)
    :param ent_coef: entropy coefficient α; ``"auto_0.1"``: learnt, starting at 0.1 (reference); a float: fixed
    :param target_update_interval: update the target critics every ``target_update_interval`` gradient steps
    :param target_entropy: target entropy of the learnt α (``"auto"``: ``-dim_a``)
    :param use_sde: SB3's state-dependent exploration
    :param sde_sample_freq: resample the gSDE noise every ``sde_sample_freq`` steps (-1: once per rollout)
    :param use_sde_at_warmup: use gSDE instead of uniform actions during warm-up
    :param action_l2: weight of the actor's action penalty ``mean(a²)`` (reference: 1)
    :param update_loop: ``"fast"`` or ``"reference"`` (see :class:`~sb3_dex.baselines.NormalizedSAC`)
    :param demo_batch_size: size of the demo minibatch drawn per gradient step (reference: 128)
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
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            action_l2=action_l2,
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
        if _init_setup_model:
            self._setup_model()

    def _rounds(self, n_batches: int, batch_size: int, log: TrainLog) -> list[Any]:
        """The replay batch with rewards 0, then a demo batch with rewards 1."""
        replay = self._as_states(self._sample_replay(n_batches, batch_size))
        demo = self._sample_demos(n_batches, self.demo_batch_size, next_actions=False)
        return [replay._replace(rewards=th.zeros_like(replay.rewards)), demo._replace(rewards=th.ones_like(demo.rewards))]
