"""DEX runs: parity with TD3 + HER, the guidance terms, the variants, vectorised envs, logging and bad input."""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from small_models import assert_same_networks, small_dex
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from sb3_dex import DEX, DemoHerReplayBuffer, DemoReplayBuffer
from sb3_dex.demos import DemoError, Demonstrations, collect_demonstrations


def test_parity_with_td3_her_when_alpha_is_zero(bitflip_demos):
    """With α = 0, no action penalty, TD3's settings and the reference loop, DEX reproduces TD3 + HER bit for bit."""
    common = dict(learning_starts=100, seed=3, policy_kwargs=dict(net_arch=[64, 64]))
    td3 = TD3("MultiInputPolicy", BitFlippingEnv(n_bits=4, continuous=True), replay_buffer_class=HerReplayBuffer, **common)
    td3.learn(300)
    dex = DEX(
        "MultiInputPolicy",
        BitFlippingEnv(n_bits=4, continuous=True),
        batch_size=256,
        train_freq=1,
        gradient_steps=1,
        action_noise=None,
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        alpha=0.0,
        action_l2=0.0,
        target_clip=None,
        demonstrations=bitflip_demos,
        replay_buffer_kwargs=dict(demo_in_replay=False),
        update_loop="reference",
        learning_starts=100,
        seed=3,
        policy_kwargs=dict(net_arch=[64, 64], n_critics=2, input_keys="all", normalize_observations=False),
    )
    dex.learn(300)
    assert_same_networks(td3, dex)


class FixedExpert:
    """An estimator that always proposes the same action (so the guidance term is known exactly)."""

    uses_support = True

    def __init__(self, action: np.ndarray):
        self.action = th.as_tensor(action, dtype=th.float32)

    def estimate(self, states, support_states, support_actions):
        return self.action.expand(len(states), -1)


def _one_update(guidance: str, alpha: float):
    """A model warmed up without guidance (identical in every call), then switched to ``guidance`` and ``alpha``."""
    env = gym.make("PointPickPlace-v0")
    model = small_dex(
        env,
        guidance="none",
        expert_estimator=FixedExpert(np.array([1.0, -1.0, 1.0])),
        n_demos=3,
        target_clip=None,
        action_l2=0.0,
        update_loop="reference",
    )
    model.learn(100)
    model.guidance, model.alpha = guidance, alpha
    model.set_logger(configure(None, []))
    th.manual_seed(0)
    np.random.seed(0)
    batch = model.replay_buffer.sample(32)
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
    return model, batch


def test_guidance_enters_critic_target_and_actor_loss():
    snapshots = {}
    for guidance, alpha in (("none", 0.0), ("actor", 5.0), ("both", 5.0)):
        model, batch = _one_update(guidance, alpha)
        before = {k: v.clone() for k, v in model.policy.state_dict().items()}
        with th.no_grad():
            next_actions = model.actor_target(batch.next_observations)
            expected_shift = alpha * (next_actions - th.tensor([1.0, -1.0, 1.0])).pow(2).mean(dim=1).mean().item()
        model.train(gradient_steps=1, batch_size=32)
        after = model.policy.state_dict()
        snapshots[guidance] = (before, after, model.logger.name_to_value["train/target_q_mean"], expected_shift)

    def changed(guidance, prefix):
        before, after = snapshots[guidance][:2]
        return {k: after[k] - before[k] for k in after if k.startswith(prefix) and after[k].is_floating_point()}

    # same starting weights in every run (same seed, same data)
    base_before = snapshots["none"][0]
    for guidance in ("actor", "both"):
        for k, v in snapshots[guidance][0].items():
            assert th.equal(v, base_before[k]), k
    # actor-only guidance: the critic update is untouched, the actor update is not
    for k, delta in changed("actor", "critic.").items():
        assert th.allclose(delta, changed("none", "critic.")[k]), k
    assert any(not th.allclose(d, changed("none", "actor.")[k]) for k, d in changed("actor", "actor.").items())
    # full guidance: the critic target is lowered by exactly α·mean d(π'(s'), a_e)
    target_none, target_both, shift = snapshots["none"][2], snapshots["both"][2], snapshots["both"][3]
    assert shift > 0.1
    assert target_none - target_both == pytest.approx(shift, rel=1e-4)
    assert any(not th.allclose(d, changed("none", "critic.")[k]) for k, d in changed("both", "critic.").items())


@pytest.mark.parametrize("estimator", ["knn", "bc"])
@pytest.mark.parametrize("guidance", ["both", "actor", "none"])
def test_variants_learn_on_goal_task(estimator, guidance):
    env = gym.make("PointPickPlace-v0")
    model = small_dex(
        env, guidance=guidance, expert_estimator=estimator, n_demos=3, bc_kwargs=dict(net_arch=[32], pretrain_steps=20)
    )
    model.learn(150)
    values = model.logger.name_to_value
    assert "train/critic_loss" in values and "train/target_q_mean" in values
    assert ("train/guidance_distance" in values) == (guidance != "none")
    assert values["train/alpha"] == 5.0


def test_plain_box_env_uses_demo_replay_buffer_without_her():
    env = gym.make("PointTrack-v0")
    model = small_dex(env, n_demos=2)
    model.learn(200)
    assert isinstance(model.replay_buffer, DemoReplayBuffer)
    assert model.replay_buffer.n_demo_transitions == 100
    # dense rewards: no sparse-reward clip of the critic target
    assert model._target_clip_range is None
    assert "train/guidance_distance" in model.logger.name_to_value


def test_alpha_schedule_is_used():
    env = gym.make("PointPickPlace-v0")
    model = small_dex(env, alpha=lambda progress: 2.0 + 8.0 * progress, n_demos=2)
    model.learn(200)
    assert 2.0 <= model.logger.name_to_value["train/alpha"] < 10.0


def test_two_envs_and_vecnormalize():
    venv = VecNormalize(make_vec_env("PointPickPlace-v0", n_envs=2, seed=0), norm_reward=False, clip_obs=5.0)
    model = small_dex(venv, n_demos=2)
    model.learn(200)
    assert isinstance(model.replay_buffer, DemoHerReplayBuffer)
    assert not bool(model.policy.normalizer.enabled)
    assert model.replay_buffer.n_envs == 2
    samples = model.replay_buffer.sample_demos(16, env=venv)
    assert samples.observations["observation"].abs().max() <= 5.0
    # the demo states entered VecNormalize's statistics too
    assert venv.obs_rms["observation"].count > 200


def test_auto_collection_is_logged_and_cached(caplog):
    env = gym.make("PointPickPlace-v0")
    with caplog.at_level(logging.INFO, logger="sb3_dex"):
        small_dex(env, n_demos=2).learn(60)
        small_dex(gym.make("PointPickPlace-v0"), n_demos=2).learn(60)
    messages = [r.getMessage() for r in caplog.records]
    assert any("collected 2 episodes of the scripted expert of PointPickPlace-v0" in m for m in messages)
    assert any("loaded cached 2 episodes" in m for m in messages)


def test_progress_bar_and_tb_log_name(tmp_path):
    model = small_dex(gym.make("PointPickPlace-v0"), n_demos=2, tensorboard_log=str(tmp_path))
    model.learn(60, progress_bar=True)
    assert (tmp_path / "DEX_1").is_dir()


# ------------------------------------------------------------------------------------------------ bad input
def _demos_for(env_id: str, n: int = 2) -> Demonstrations:
    return collect_demonstrations(env_id, n, progress_bar=False)


def test_demos_for_another_env_are_refused():
    demos = _demos_for("PointTrack-v0")
    with pytest.raises(DemoError, match="the env has Dict observations"):
        small_dex(gym.make("PointPickPlace-v0"), demonstrations=demos).learn(60)


def test_demos_with_wrong_key_shape_or_action_dim_are_refused():
    demos = _demos_for("PointPickPlace-v0")
    wrong_key = Demonstrations(
        [
            {**ep.__dict__, "observations": {("goal" if k == "desired_goal" else k): v for k, v in ep.observations.items()}}
            for ep in demos
        ]
    )
    with pytest.raises(DemoError, match="observation keys differ"):
        small_dex(gym.make("PointPickPlace-v0"), demonstrations=wrong_key).learn(60)
    wrong_shape = Demonstrations(
        [
            {**ep.__dict__, "observations": {**ep.observations, "observation": ep.observations["observation"][:, :4]}}
            for ep in demos
        ]
    )
    with pytest.raises(DemoError, match="observation 'observation' shape differs"):
        small_dex(gym.make("PointPickPlace-v0"), demonstrations=wrong_shape).learn(60)
    wrong_action = Demonstrations([{**ep.__dict__, "actions": ep.actions[:, :2]} for ep in demos])
    with pytest.raises(DemoError, match="action shape differs"):
        small_dex(gym.make("PointPickPlace-v0"), demonstrations=wrong_action).learn(60)


def test_nan_in_demos_is_refused():
    demos = _demos_for("PointPickPlace-v0")
    episode = demos[0]
    episode.observations["observation"][3, 1] = np.nan
    with pytest.raises(DemoError, match="episode 0: observation 'observation' at step 3 holds NaN"):
        Demonstrations([episode])


def test_empty_demo_file_is_refused(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(DemoError, match="truncated or corrupt"):
        small_dex(gym.make("PointPickPlace-v0"), demonstrations=str(empty)).learn(60)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(alpha=-1.0), "alpha must be a finite number >= 0"),
        (dict(alpha=float("nan")), "alpha must be a finite number >= 0"),
        (dict(k=0), "k must be an integer >= 1"),
        (dict(k=64, demo_batch_size=32), "k = 64 is larger than the kNN support set"),
        (dict(guidance="critic"), "guidance must be"),
        (dict(expert_estimator="gp"), "expert_estimator must be"),
        (dict(target_clip=(0.0, -1.0)), "low < high"),
    ],
)
def test_bad_hyperparameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        small_dex(gym.make("PointPickPlace-v0"), **kwargs)


def test_negative_alpha_from_a_schedule_is_refused():
    model = small_dex(gym.make("PointPickPlace-v0"), alpha=lambda progress: -1.0, n_demos=2)
    with pytest.raises(ValueError, match="alpha must be a finite number >= 0"):
        model.learn(100)


def test_non_goal_env_given_a_her_buffer_is_refused():
    with pytest.raises(ValueError, match="a HER buffer needs a goal-conditioned env"):
        small_dex(gym.make("PointTrack-v0"), replay_buffer_class=DemoHerReplayBuffer)


def test_env_without_expert_or_demos_explains_what_to_pass():
    with pytest.raises(DemoError, match="Pass them instead"):
        small_dex(BitFlippingEnv(n_bits=4, continuous=True)).learn(60)


def test_k_larger_than_full_support_is_refused():
    demo = collect_demonstrations("PointPickPlace-v0", 1, progress_bar=False)[0]
    short = {
        "observations": {k: v[:4] for k, v in demo.observations.items()},
        "actions": demo.actions[:3],
        "rewards": demo.rewards[:3],
    }
    model = small_dex(gym.make("PointPickPlace-v0"), demonstrations=[short], k=5, knn_support="all")
    with pytest.raises(ValueError, match="k = 5 is larger than the support set"):
        model.learn(100)
