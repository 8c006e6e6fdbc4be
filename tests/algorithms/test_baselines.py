"""The baselines: every method runs on a goal env and a dense Box env, saves and loads, and does what defines it."""

from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from small_models import assert_same_networks
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

import surgical_envs  # noqa: F401  (registers the surgical tasks)
from sb3_dex import DEX, DemoHerReplayBuffer, DemoReplayBuffer
from sb3_dex.baselines import (
    ALGORITHMS,
    BC,
    PRESETS,
    VINN,
    CoL,
    Discriminator,
    NormalizedDDPG,
    NormalizedSAC,
    NormalizedTD3,
    make_model,
    preset,
)
from sb3_dex.common.training import TrainLog
from sb3_dex.demos import collect_demonstrations
from sb3_dex.estimators import action_distance

FAST = dict(
    learning_starts=50,
    batch_size=32,
    train_freq=25,
    gradient_steps=5,
    buffer_size=5000,
    demo_batch_size=32,
    n_demos=2,
    offline_steps=20,
    pretrain_steps=20,
    disc_gradient_steps=3,
    bc_kwargs=dict(net_arch=[32], pretrain_steps=10),
)
GOAL, BOX = "PointPickPlace-v0", "PointTrack-v0"
#: a key every method logs in `train/`
TRAIN_KEY = {"bc": "train/bc_loss", "vinn": "train/n_support"}


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """Tiny networks: one torch thread avoids oversubscribing a shared machine (several times faster here)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def small(name: str, env, **overrides):
    """The method ``name`` with small networks and short schedules (only the arguments its class takes)."""
    cls = PRESETS[name][0]
    accepted = inspect.signature(cls.__init__).parameters
    kwargs = {key: value for key, value in FAST.items() if key in accepted}
    if name != "vinn":
        kwargs["policy_kwargs"] = dict(net_arch=[32, 32])
    if name == "prodex":
        # its actor starts as its BC network, which takes the actor's layers
        kwargs["bc_kwargs"] = dict(pretrain_steps=10)
    return make_model(name, env, seed=0, **{**kwargs, **overrides})


def _observations(env_id: str, n: int = 10) -> list:
    env = gym.make(env_id)
    return [env.reset(seed=100 + i)[0] for i in range(n)]


def _predictions(model, observations: list) -> np.ndarray:
    return np.stack([model.predict(obs, deterministic=True)[0] for obs in observations])


# ------------------------------------------------------------------------------------------- every method
@pytest.mark.parametrize("env_id", [GOAL, BOX])
@pytest.mark.parametrize("name", list(PRESETS))
def test_every_method_learns_and_predicts(name, env_id):
    env = gym.make(env_id)
    model = small(name, env)
    model.learn(150)
    assert TRAIN_KEY.get(name, "train/critic_loss") in model.logger.name_to_value
    actions = _predictions(model, _observations(env_id, 3))
    assert actions.shape == (3, *env.action_space.shape)
    assert np.all(np.abs(actions) <= 1.0)
    goal_env = env_id == GOAL
    demo_buffer = DemoHerReplayBuffer if goal_env else DemoReplayBuffer
    if name in ("ddpg_norm", "td3_norm", "sac_norm"):
        # pure RL: HER on the goal env, a plain buffer on the Box env, and no demonstrations anywhere
        assert isinstance(model.replay_buffer, HerReplayBuffer) == goal_env
        assert not isinstance(model.replay_buffer, (DemoHerReplayBuffer, DemoReplayBuffer))
    else:
        assert isinstance(model.replay_buffer, demo_buffer)
        assert model.replay_buffer.n_demo_transitions > 0


@pytest.fixture(scope="module")
def active_track_demos():
    """One fixed-length (500-step) expert episode of the real ActiveTrack task, shared by every method."""
    return collect_demonstrations("ActiveTrack-v0", 1, seed=0, progress_bar=False)


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_method_trains_on_active_track(name, active_track_demos):
    """The one Box task of the suite (dense reward, 500 steps, no success flag), with its own expert's demos."""
    env = gym.make("ActiveTrack-v0")
    takes_demos = "demonstrations" in inspect.signature(PRESETS[name][0].__init__).parameters
    model = small(name, env, **(dict(demonstrations=active_track_demos) if takes_demos else {}))
    model.learn(120)
    assert TRAIN_KEY.get(name, "train/critic_loss") in model.logger.name_to_value
    actions = _predictions(model, _observations("ActiveTrack-v0", 2))
    assert actions.shape == (2, 3) and np.all(np.isfinite(actions))


@pytest.mark.parametrize(
    "name, env_id", [(name, GOAL) for name in PRESETS] + [(name, BOX) for name in ("sac_norm", "awac", "bc", "vinn")]
)
def test_save_load_round_trip(tmp_path, name, env_id):
    model = small(name, gym.make(env_id))
    model.learn(100)
    observations = _observations(env_id)
    expected = _predictions(model, observations)
    model.save(tmp_path / "model.zip")
    cls = ALGORITHMS[name]

    without_env = cls.load(tmp_path / "model.zip")
    assert without_env.replay_buffer is None
    np.testing.assert_array_equal(_predictions(without_env, observations), expected)

    with_env = cls.load(tmp_path / "model.zip", env=gym.make(env_id))
    np.testing.assert_array_equal(_predictions(with_env, observations), expected)
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, with_env.policy.state_dict()[key]), key
    with_env.learn(60, reset_num_timesteps=False)


@pytest.mark.parametrize("name", ["ddpgbc", "sqil", "amp", "awac", "bc", "vinn", "td3_norm"])
def test_two_envs_and_vecnormalize(name):
    venv = VecNormalize(make_vec_env(GOAL, n_envs=2, seed=0), norm_reward=False, clip_obs=5.0)
    model = small(name, venv)
    model.learn(150)
    assert not bool(model.policy.normalizer.enabled)
    assert model.replay_buffer.n_envs == 2
    mean_reward, _ = evaluate_policy(model, venv, n_eval_episodes=2)
    assert np.isfinite(mean_reward)


# ------------------------------------------------------------------------------------------- registry
def test_registry_and_presets():
    assert set(PRESETS) == {
        "dex",
        "dex_ac",
        "dex_ra",
        "dex_bc",
        "prodex",
        "ddpg_norm",
        "td3_norm",
        "sac_norm",
        "ddpgbc",
        "col",
        "bc",
        "vinn",
        "sqil",
        "awac",
        "amp",
    }
    assert ALGORITHMS["dex_ra"] is DEX and ALGORITHMS["ddpg_norm"] is NormalizedDDPG
    assert PRESETS["dex_ac"][1] == {"guidance": "none"}
    assert PRESETS["dex_ra"][1] == {"guidance": "actor"}
    assert PRESETS["dex_bc"][1] == {"expert_estimator": "bc"}
    model = make_model("dex_ac", gym.make(GOAL), n_demos=2)
    assert isinstance(model, DEX) and model.guidance == "none"
    cls, kwargs = preset("dex_bc", alpha=2.0)
    assert cls is DEX and kwargs == {"expert_estimator": "bc", "alpha": 2.0}
    with pytest.raises(KeyError, match="unknown method 'gail'"):
        preset("gail")
    # one policy_kwargs dict for several methods: each model keeps its own number of critics
    shared = dict(net_arch=[16])
    td3, ddpg = (make_model(name, gym.make(BOX), policy_kwargs=shared) for name in ("td3_norm", "ddpg_norm"))
    assert (td3.critic.n_critics, ddpg.critic.n_critics, shared) == (2, 1, dict(net_arch=[16]))


# ------------------------------------------------------------------------------------------- pure RL
@pytest.mark.parametrize(
    "ours, theirs, extra",
    [
        (NormalizedTD3, TD3, {}),
        (NormalizedDDPG, DDPG, dict(target_clip=None)),
        (NormalizedSAC, SAC, dict(ent_coef="auto", learning_rate=3e-4)),
    ],
)
def test_pure_rl_update_is_sb3s(ours, theirs, extra):
    """Without the reference's extras and without normalisation, the update is SB3's, bit for bit."""
    common = dict(learning_starts=100, seed=3, batch_size=64, train_freq=1, gradient_steps=1)
    sb3 = theirs(
        "MultiInputPolicy",
        BitFlippingEnv(n_bits=4, continuous=True),
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs=dict(net_arch=[32, 32]),
        **common,
    )
    sb3.learn(200)
    model = ours(
        "MultiInputPolicy",
        BitFlippingEnv(n_bits=4, continuous=True),
        action_noise=None,
        action_l2=0.0,
        update_loop="reference",
        policy_kwargs=dict(net_arch=[32, 32], input_keys="all", normalize_observations=False),
        **common,
        **extra,
    )
    model.learn(200)
    assert_same_networks(sb3, model)


def test_ddpg_has_the_reference_extras():
    model = small("ddpg_norm", gym.make(GOAL))
    model.learn(100)
    # sparse rewards: the DDPG clip [-1/(1-γ), 0], not DEX's [-5/(1-γ), 0]
    assert model._target_clip_range == pytest.approx((-100.0, 0.0))
    assert model.critic.n_critics == 1 and model.policy_delay == 1 and model.target_noise_clip == 0.0
    batch = model.replay_buffer.sample(16)
    loss, actions = model._actor_loss(model.policy.state(batch.observations))
    q = model.critic.q1_forward(batch.observations, actions)
    assert loss.item() == pytest.approx((-q.mean() + actions.pow(2).mean()).item(), rel=1e-5)


# ------------------------------------------------------------------------------------------- DDPGBC / CoL
class _FixedCritic:
    """A critic whose value is ``-‖a - best‖²``: demo actions near ``best`` look better than the policy's."""

    def __init__(self, best: th.Tensor):
        self.best = best
        self.q_networks = [self.q_value]

    def q_value(self, states_and_actions):
        actions = states_and_actions[:, -len(self.best) :]
        return -(actions - self.best).pow(2).sum(dim=1, keepdim=True)


def test_q_filter_keeps_demo_actions_the_target_critic_prefers():
    model = small("ddpgbc", gym.make(GOAL))
    model.learn(100)
    demo = model.replay_buffer.sample_demos(32, next_actions=False)
    best = demo.actions[0].clone()
    policy_actions = th.zeros_like(demo.actions)
    expected = ((demo.actions - best).pow(2).sum(1) <= best.pow(2).sum()).float()
    assert 0 < expected.sum() < len(expected)
    # the mask follows the TARGET critic; the online critic disagrees and must not matter
    model.critic_target, model.critic = _FixedCritic(best), _FixedCritic(-best)
    states = model.policy.state(demo.observations)
    mask = model.q_filter_mask(states, demo.actions, policy_actions)
    th.testing.assert_close(mask, expected)
    bc_loss, kept = model._bc_loss(states, demo.actions, policy_actions)
    assert bc_loss.item() == pytest.approx((expected * action_distance(policy_actions, demo.actions)).mean().item())
    assert kept == pytest.approx(expected.mean().item())
    model.q_filter = False
    bc_loss, kept = model._bc_loss(states, demo.actions, policy_actions)
    assert kept == 1.0 and bc_loss.item() == pytest.approx(action_distance(policy_actions, demo.actions).mean().item())


def test_ddpgbc_trains_critic_and_actor_on_both_rounds():
    model = small("ddpgbc", gym.make(BOX))
    model.learn(150)
    values = model.logger.name_to_value
    for key in ("critic_loss", "actor_loss", "demo_critic_loss", "demo_actor_loss", "bc_loss", "q_filter_kept"):
        assert f"train/{key}" in values, key
    assert model._target_clip_range is None  # dense rewards: no clip


def test_col_pretraining_makes_the_actor_imitate_the_demos():
    model = CoL("MultiInputPolicy", gym.make(GOAL), demo_batch_size=64, seed=0, policy_kwargs=dict(net_arch=[64, 64]))
    model.set_logger(configure(None, []))
    model.add_demonstrations(collect_demonstrations(GOAL, 5, progress_bar=False))
    demo = model.replay_buffer.demo_transitions(next_actions=False)

    def bc_error() -> float:
        with th.no_grad():
            return action_distance(model.actor(demo.observations), demo.actions).mean().item()

    before = bc_error()
    model.pretrain_actor(300)
    assert bc_error() < 0.3 * before
    for key, value in model.actor.state_dict().items():
        assert th.equal(value, model.actor_target.state_dict()[key]), key
    assert model._pretrained and not model.q_filter


# ------------------------------------------------------------------------------------------- SAC family
def test_sqil_rewards_are_zero_for_replay_and_one_for_demos():
    model = small("sqil", gym.make(GOAL))
    model.learn(100)
    rounds = model._rounds(1, 16, TrainLog())
    assert len(rounds) == 2
    replay, demo = rounds
    assert th.all(replay.rewards == 0) and replay.rewards.shape == (16, 1)
    assert th.all(demo.rewards == 1) and len(demo.rewards) == model.demo_batch_size
    # the second round's actions are demonstrated ones
    demo_actions = model.replay_buffer.demo_transitions(next_actions=False).actions
    assert all(th.isclose(demo_actions, action).all(dim=1).any() for action in demo.actions)


def test_awac_weights_are_a_batch_softmax_of_advantages():
    model = small("awac", gym.make(GOAL))
    model.learn(100)
    batch = model.replay_buffer.sample(64)
    states = model.policy.state(batch.observations)
    th.manual_seed(1)
    weights = model.advantage_weights(states, batch.actions)
    th.manual_seed(1)
    with th.no_grad():
        q = th.cat(model.critic(batch.observations, batch.actions), dim=1).min(dim=1).values
        actions_pi = model.actor.action_log_prob(batch.observations)[0]
        v = th.cat(model.critic(batch.observations, actions_pi), dim=1).min(dim=1).values
    th.testing.assert_close(weights, 64 * th.softmax(q - v, dim=0))
    assert weights.sum().item() == pytest.approx(64.0, rel=1e-5)
    model.temperature = 1e6
    th.testing.assert_close(model.advantage_weights(states, batch.actions), th.ones(64), atol=1e-3, rtol=0)
    assert model._offline_done and "train/skipped_actor_steps" in model.logger.name_to_value


def test_awac_learns_offline_before_acting(monkeypatch):
    model = small("awac", gym.make(GOAL), offline_steps=30)
    seen = []
    monkeypatch.setattr(model, "train_offline", lambda n: seen.append((n, model.num_timesteps, model.replay_buffer.size())))
    model.learn(60)
    assert seen == [(30, 0, 0)]


@pytest.mark.parametrize("reward_mix", [0.0, 0.5, 1.0])
def test_amp_discriminator_reward_enters_the_critic_target(reward_mix, monkeypatch):
    model = small("amp", gym.make(GOAL), reward_mix=reward_mix)
    model.learn(100)
    monkeypatch.setattr(model.discriminator, "reward", lambda states: th.full((len(states), 1), 0.75))
    # the replay rows of both gradient steps, drawn in one go by the fast loop
    batch = model.replay_buffer.sample(64)
    monkeypatch.setattr(model, "_sample_replay", lambda n_batches, batch_size: batch)
    targets = []
    original = model._td_target

    def spy(data, next_values):
        targets.append(data.rewards)
        return original(data, next_values)

    monkeypatch.setattr(model, "_td_target", spy)
    model.train(gradient_steps=2, batch_size=32)
    assert [len(rewards) for rewards in targets] == [32, 32]
    th.testing.assert_close(th.cat(targets), (1 - reward_mix) * batch.rewards + reward_mix * 0.75)


def test_amp_discriminator_separates_expert_from_policy_states():
    th.manual_seed(0)
    discriminator = Discriminator(4, net_arch=[32, 32], learning_rate=1e-3)
    expert, policy = th.randn(256, 4) + 2.0, th.randn(256, 4) - 2.0
    first = discriminator.train_step(expert, policy)
    for _ in range(200):
        last = discriminator.train_step(expert, policy)
    assert last["disc_loss"] < 0.5 * first["disc_loss"]
    assert last["disc_expert_score"] > 0.5 and last["disc_policy_score"] < -0.5
    expert_reward, policy_reward = discriminator.reward(expert), discriminator.reward(policy)
    assert expert_reward.mean() > policy_reward.mean() + 0.5
    assert expert_reward.max() <= 1.0 and policy_reward.min() >= 0.0


# ------------------------------------------------------------------------------------------- BC / VINN
def test_vinn_reproduces_demo_actions_at_demo_states():
    env = gym.make(GOAL)
    demos = collect_demonstrations(GOAL, 3, progress_bar=False)
    model = VINN("MultiInputPolicy", env, demonstrations=demos, policy_kwargs=dict(k=1))
    model.learn(1)
    for episode in demos:
        observations = {key: value[:-1] for key, value in episode.observations.items()}
        actions, _ = model.predict(observations, deterministic=True)
        np.testing.assert_allclose(actions, episode.actions, atol=1e-5)
    assert model.logger.name_to_value["train/n_support"] == demos.n_transitions


def test_bc_imitates_the_demos():
    env = gym.make(BOX)
    demos = collect_demonstrations(BOX, 5, progress_bar=False)
    model = BC("MlpPolicy", env, demonstrations=demos, batch_size=64, seed=0, policy_kwargs=dict(net_arch=[64, 64]))
    model.learn(400)
    observations = np.concatenate([episode.observations[:-1] for episode in demos])
    actions, _ = model.predict(observations, deterministic=True)
    error = np.mean((actions - np.concatenate([episode.actions for episode in demos])) ** 2)
    assert error < 0.05
    assert model.num_timesteps == 400 and model._n_updates == 400


def test_bc_callbacks_see_every_gradient_step():
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 7

    model = small("bc", gym.make(GOAL))
    model.learn(50, callback=StopAt())
    assert model.num_timesteps == 7


# ------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "name, kwargs, message",
    [
        ("amp", dict(reward_mix=1.5), "reward_mix must lie in"),
        ("ddpgbc", dict(bc_weight=-1.0), "bc_weight must be >= 0"),
        ("awac", dict(temperature=0.0), "temperature must be > 0"),
        ("col", dict(pretrain_steps=-1), "pretrain_steps must be >= 0"),
        ("sac_norm", dict(action_l2=-1.0), "action_l2 must be >= 0"),
        ("sqil", dict(demo_batch_size=0), "demo_batch_size must be >= 1"),
        ("ddpg_norm", dict(target_clip=(0.0, -1.0)), "low < high"),
        ("bc", dict(batch_size=0), "batch_size must be >= 1"),
    ],
)
def test_bad_hyperparameters_are_refused(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        small(name, gym.make(GOAL), **kwargs)


def test_vinn_without_support_or_with_too_few_demos_explains():
    model = VINN("MultiInputPolicy", gym.make(GOAL), n_demos=1)
    with pytest.raises(RuntimeError, match="call learn"):
        model.predict(gym.make(GOAL).reset(seed=0)[0])
    demo = collect_demonstrations(GOAL, 1, progress_bar=False)[0]
    short = {
        "observations": {k: v[:4] for k, v in demo.observations.items()},
        "actions": demo.actions[:3],
        "rewards": demo.rewards[:3],
    }
    model = VINN("MultiInputPolicy", gym.make(GOAL), demonstrations=[short])
    with pytest.raises(ValueError, match="k = 5 is larger than the support set"):
        model.learn(1)


def test_demo_methods_need_a_demo_buffer():
    with pytest.raises(TypeError, match="needs a replay buffer that holds demonstrations"):
        small("sqil", gym.make(GOAL), replay_buffer_class=HerReplayBuffer)


# ------------------------------------------------------------------------------------------- learning (slow)
def _learnt(name: str, env_id: str, steps: int):
    overrides: dict = dict(seed=0, policy_kwargs=dict(net_arch=[64, 64]))
    if name not in ("ddpg_norm", "td3_norm", "sac_norm"):
        overrides["n_demos"] = 20
    if name == "vinn":
        overrides.pop("policy_kwargs")
    elif name == "bc":
        steps = 3000
    else:
        overrides.update(learning_starts=500, gradient_steps=20)
    if name == "awac":
        overrides.update(offline_steps=2000, learning_starts=0)
    if name == "col":
        overrides["pretrain_steps"] = 1000
    return make_model(name, gym.make(env_id), **overrides).learn(steps)


@pytest.mark.slow
@pytest.mark.parametrize("name", [name for name in PRESETS if not name.startswith("dex")])
def test_every_baseline_learns_point_track(name):
    """4000 steps of PointTrack (random actions: return ≈ 14, the scripted expert: ≈ 50)."""
    model = _learnt(name, BOX, 4000)
    mean_return, _ = evaluate_policy(model, gym.make(BOX), n_eval_episodes=30)
    print(f"{name}: {BOX} mean return {mean_return:.1f} over 30 episodes after {model.num_timesteps} learning steps")
    assert mean_return > 25.0


@pytest.mark.slow
def test_bc_picks_and_places_from_twenty_demos():
    model = _learnt("bc", GOAL, 0)
    env = gym.make(GOAL)
    successes = []
    for i in range(30):
        obs, _ = env.reset(seed=1000 + i)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
            done = terminated or truncated
        successes.append(info["is_success"])
    print(f"bc: {GOAL} final-step success {np.mean(successes):.2f} over 30 episodes, 20 demos, 3000 gradient steps")
    assert np.mean(successes) >= 0.4
