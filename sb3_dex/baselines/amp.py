"""AMP: adversarial motion priors on SAC, with the discriminator's reward used as published."""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from torch import nn

from sb3_dex.baselines.sac import NormalizedSAC
from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import UpdateLoop
from sb3_dex.common.policies import NormalizedSACPolicy
from sb3_dex.common.training import TrainLog, optimize


class Discriminator(nn.Module):
    """Least-squares GAN discriminator ``D(s)`` on normalised states: expert states → +1, policy states → -1.

    Loss ``mean (D(s_e) - 1)² + mean (D(s_π) + 1)² + gradient_penalty · mean (‖∇D(ŝ)‖ - 1)²`` with ``ŝ`` random
    interpolates of expert and policy states; reward ``max(0, 1 - 0.25 (D(s) - 1)²)`` ∈ [0, 1].

    :param state_dim: size of the (normalised) state
    :param net_arch: hidden layers (tanh activations; reference: 256, 256)
    :param learning_rate: Adam learning rate (reference: 1e-4)
    :param gradient_penalty: weight of the gradient penalty (reference: 10)
    """

    def __init__(
        self,
        state_dim: int,
        net_arch: list[int] | tuple[int, ...] = (256, 256),
        learning_rate: float = 1e-4,
        gradient_penalty: float = 10.0,
    ):
        super().__init__()
        self.gradient_penalty = gradient_penalty
        self.net = nn.Sequential(*create_mlp(state_dim, 1, list(net_arch), activation_fn=nn.Tanh))
        self.optimizer = th.optim.Adam(self.parameters(), lr=learning_rate)

    def forward(self, states: th.Tensor) -> th.Tensor:
        return self.net(states)

    def reward(self, states: th.Tensor) -> th.Tensor:
        """The style reward ``max(0, 1 - 0.25 (D(s) - 1)²)`` of each state, shape ``(B, 1)``."""
        with th.no_grad():
            return (1 - 0.25 * (self(states) - 1).pow(2)).clamp(min=0.0)

    def train_step(self, expert_states: th.Tensor, policy_states: th.Tensor) -> dict[str, th.Tensor]:
        """One LSGAN step with gradient penalty; returns the loss and the mean scores of both sides."""
        expert_scores, policy_scores = self(expert_states), self(policy_states)
        mix = th.rand(len(expert_states), 1, device=expert_states.device)
        interpolates = (mix * expert_states + (1 - mix) * policy_states).requires_grad_(True)
        (gradients,) = th.autograd.grad(self(interpolates).sum(), interpolates, create_graph=True)
        penalty = (gradients.norm(dim=1) - 1).pow(2).mean()
        loss = (expert_scores - 1).pow(2).mean() + (policy_scores + 1).pow(2).mean() + self.gradient_penalty * penalty
        return {
            "disc_loss": optimize(self.optimizer, loss),
            "disc_expert_score": expert_scores.detach().mean(),
            "disc_policy_score": policy_scores.detach().mean(),
        }


class AMP(DemoLearningMixin, NormalizedSAC):
    """
    AMP: SAC whose reward mixes the task reward with a discriminator's "looks like the demonstrations" reward.
    Paper: Peng et al., "AMP: Adversarial Motion Priors for Stylized Physics-Based Character Control", SIGGRAPH 2021,
    https://arxiv.org/abs/2104.02180

    Before the SAC updates of each ``train`` call, ``disc_gradient_steps`` steps train a :class:`Discriminator` on
    normalised states (the networks' input, ``observation ‖ desired_goal``): demo states against the agent's own
    states (agent-only replay batches). The critic then learns from
    ``r = (1 - reward_mix) · r_env + reward_mix · r_d(s')``, with ``r_d`` the discriminator's reward of the
    transition's next state (the paper's task + style reward; it weights both by 0.5).

    Difference from the DEX reference's ``amp`` agent: the reference trains the same discriminator (256-tanh-256-tanh,
    gradient penalty 10 on interpolates, 20 steps per episode) but never uses its reward, so it learns from the
    environment reward alone; that is ``reward_mix=0`` here. The paper's own penalty is zero-centred on expert states;
    this class keeps the reference's.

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
    :param reward_mix: weight of the discriminator reward in [0, 1]: 0 is the environment reward only (the reference's
        behaviour), 1 the discriminator reward only (pure imitation), 0.5 the paper's equal task/style weights
    :param disc_gradient_steps: discriminator steps per ``train`` call (reference: 20 per 50-step episode)
    :param disc_net_arch: hidden layers of the discriminator (reference: 256, 256)
    :param disc_learning_rate: discriminator learning rate (reference: 1e-4)
    :param gradient_penalty: weight of the discriminator's gradient penalty (reference: 10)
    :param demo_batch_size: size of the demo (and agent) minibatches of the discriminator (reference: 128)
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

    discriminator: Discriminator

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
        reward_mix: float = 0.5,
        disc_gradient_steps: int = 20,
        disc_net_arch: list[int] | tuple[int, ...] = (256, 256),
        disc_learning_rate: float = 1e-4,
        gradient_penalty: float = 10.0,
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
        if not 0.0 <= reward_mix <= 1.0:
            raise ValueError(f"reward_mix must lie in [0, 1], got {reward_mix}")
        if disc_gradient_steps < 0:
            raise ValueError(f"disc_gradient_steps must be >= 0, got {disc_gradient_steps}")
        self.reward_mix = reward_mix
        self.disc_gradient_steps = disc_gradient_steps
        self.disc_net_arch = list(disc_net_arch)
        self.disc_learning_rate = disc_learning_rate
        self.gradient_penalty = gradient_penalty
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self.discriminator = Discriminator(
            self.policy.normalizer.state_dim, self.disc_net_arch, self.disc_learning_rate, self.gradient_penalty
        ).to(self.device)

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        # the discriminator sees states in the normalised space the SAC updates will use
        self._update_normalizer()
        if self.update_loop == "fast":
            self._use_fused_optimizers([self.discriminator.optimizer])
        log = TrainLog()
        for demo, agent in self._step_rounds(self.disc_gradient_steps, self._discriminator_batches):
            log.add(**self.discriminator.train_step(demo.observations, agent.observations))
        log.record(self.logger)
        super().train(gradient_steps, batch_size)

    def _discriminator_batches(self, n_batches: int) -> list[Any]:
        """The expert (demo) and policy (agent) states of ``n_batches`` discriminator steps, stacked along the rows."""
        return [
            self._sample_demos(n_batches, self.demo_batch_size, next_actions=False),
            self._sample_agent(n_batches, self.demo_batch_size),
        ]

    def _rounds(self, n_batches: int, batch_size: int, log: TrainLog) -> list[Any]:
        """The replay batch, learning from the mix of its rewards and the discriminator's (which the SAC steps of a
        ``train()`` call leave unchanged, so it scores all their batches at once)."""
        replay = self._as_states(self._sample_replay(n_batches, batch_size))
        if self.reward_mix == 0:
            return [replay]
        style = self.discriminator.reward(replay.next_observations)
        log.add(style_reward=style.mean())
        return [replay._replace(rewards=(1 - self.reward_mix) * replay.rewards + self.reward_mix * style)]

    # ------------------------------------------------------------------------------------------ save/load
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "discriminator", "discriminator.optimizer"], variables
