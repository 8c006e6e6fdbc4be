"""The two update loops of DEX, the DDPG family and the SAC family: the fast loop's steps equal the reference loop's,
and its minibatches, drawn all at once, have the distribution of SB3's one-at-a-time draws."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.logger import configure

from sb3_dex import DEX
from sb3_dex.baselines import make_model
from sb3_dex.buffers import sample_minibatches
from sb3_dex.common import off_policy
from sb3_dex.common.training import TrainLog
from sb3_dex.demos import collect_demonstrations

GOAL = "PointPickPlace-v0"
SMALL = dict(learning_starts=100, batch_size=32, buffer_size=5000, seed=0)
DEMOS = dict(n_demos=3, demo_batch_size=32)


def _warm_model(name: str, **kwargs) -> Any:
    """A model with 100 random steps stored and fresh optimisers (no update yet, AWAC's offline steps aside)."""
    demos = DEMOS if name not in ("td3_norm", "ddpg_norm", "sac_norm") else {}
    model = make_model(name, gym.make(GOAL), policy_kwargs=dict(net_arch=[32, 32]), **SMALL, **demos, **kwargs)
    model.learn(100)
    model.set_logger(configure(None, []))
    model._update_normalizer()
    return model


@pytest.mark.parametrize(
    "name, kwargs",
    [
        ("dex", {}),
        ("dex", dict(knn_support="all")),
        ("dex_bc", dict(bc_kwargs=dict(net_arch=[16], pretrain_steps=5))),
        ("ddpgbc", {}),
        ("td3_norm", {}),
        ("ddpg_norm", {}),
    ],
)
def test_fast_step_equals_reference_step_on_the_same_minibatches(name, kwargs):
    """Fused Adam and the fused Polyak update round differently from SB3's loops: equal to float tolerance."""
    fast, reference = (_warm_model(name, update_loop=loop, **kwargs) for loop in ("fast", "reference"))
    for model in (fast, reference):
        if isinstance(model, DEX) and model.expert_estimator == "bc":
            np.random.seed(0)
            model._pretrain_bc()
    before = {key: value.clone() for key, value in reference.policy.state_dict().items()}
    np.random.seed(1)
    th.manual_seed(1)
    batches = [reference._draw_minibatches(1, 32) for _ in range(3)]
    fast._use_fused_optimizers([fast.actor.optimizer, fast.critic.optimizer])
    assert all(group["fused"] for group in fast.actor.optimizer.param_groups)
    target_clip = reference._critic_target_clip()
    for step, batch in enumerate(batches):
        for model in (fast, reference):
            th.manual_seed(step)  # the same target-policy noise for both
            model._n_updates += 1
            model._gradient_step(batch, target_clip, TrainLog())
    after_fast, after_reference = fast.policy.state_dict(), reference.policy.state_dict()
    moved = [key for key in before if not th.equal(before[key], after_reference[key])]
    assert any(key.startswith("actor.") for key in moved) and any(key.startswith("critic_target.") for key in moved)
    for key, value in after_reference.items():
        th.testing.assert_close(after_fast[key], value, rtol=1e-4, atol=1e-6)


def test_fast_loop_learns_and_logs_the_same_keys_as_the_reference_loop():
    logged = {}
    for loop in ("fast", "reference"):
        model = make_model("dex", gym.make(GOAL), policy_kwargs=dict(net_arch=[32]), update_loop=loop, **SMALL, **DEMOS)
        model.learn(250)
        logged[loop] = {key for key in model.logger.name_to_value if key.startswith("train/")}
    assert logged["fast"] == logged["reference"]
    assert {"train/guidance_distance", "train/target_q_min", "train/target_q_max", "train/critic_loss"} <= logged["fast"]


def _adam_optimizers(model: Any) -> list[th.optim.Optimizer]:
    found = [value for value in vars(model).values() if isinstance(value, th.optim.Adam)]
    for module in (model.policy, getattr(model, "discriminator", None)):
        if module is not None:
            found += [sub.optimizer for sub in module.modules() if isinstance(getattr(sub, "optimizer", None), th.optim.Adam)]
    return found


@pytest.mark.parametrize("name", ["dex", "ddpgbc", "sac_norm", "amp"])
def test_fast_loop_steps_every_adam_optimiser_with_the_fused_kernel(name):
    """AMP's discriminator included: its optimiser steps as often as the critics'."""
    fused = {}
    for loop in ("fast", "reference"):
        model = _warm_model(name, update_loop=loop)
        model.train(gradient_steps=2, batch_size=32)
        optimizers = _adam_optimizers(model)
        assert len(optimizers) >= (3 if name == "amp" else 2)
        fused[loop] = {bool(group.get("fused")) for optimizer in optimizers for group in optimizer.param_groups}
    assert fused == {"fast": {True}, "reference": {False}}


@pytest.mark.parametrize("name", ["dex", "sac_norm", "awac"])
def test_bad_update_loop_is_refused(name):
    with pytest.raises(ValueError, match="update_loop must be 'fast' or 'reference', got 'turbo'"):
        make_model(name, gym.make(GOAL), update_loop="turbo")


# ------------------------------------------------------------------------------------------- sampling
@pytest.fixture(scope="module")
def demo_buffer_model():
    """A DEX model whose demo actions are all 0.5 and agent actions never are (so each row's origin is known)."""
    demos = collect_demonstrations(GOAL, 4, progress_bar=False)
    for episode in demos:
        episode.actions[:] = 0.5
    model = DEX("MultiInputPolicy", gym.make(GOAL), demonstrations=demos, learning_starts=400, buffer_size=5000, seed=0)
    model.learn(400)
    assert not np.isclose(model.replay_buffer.actions[: model.replay_buffer.pos], 0.5).all(axis=-1).any()
    return model


def _from_demos(actions: th.Tensor) -> np.ndarray:
    return np.isclose(actions.numpy(), 0.5).all(axis=-1)


def test_minibatches_mix_in_demos_per_minibatch_as_sample_does(demo_buffer_model):
    buffer = demo_buffer_model.replay_buffer
    n_batches, batch_size = 400, 64
    share = buffer.n_demo_transitions / (buffer.n_demo_transitions + buffer.size())
    samples = sample_minibatches(buffer, n_batches, batch_size)
    assert samples.actions.shape == (n_batches * batch_size, 3)
    per_batch = _from_demos(samples.actions).reshape(n_batches, batch_size).sum(axis=1)
    # binomial(64, share) per minibatch, as in sample(): its mean and spread, not a fixed count
    assert per_batch.mean() == pytest.approx(batch_size * share, rel=0.1)
    assert per_batch.std() == pytest.approx(np.sqrt(batch_size * share * (1 - share)), rel=0.2)
    # within a minibatch, agent rows come first (as concat_samples(agent, demo) lays them out)
    for row in _from_demos(samples.actions).reshape(n_batches, batch_size)[:20]:
        assert not row[: batch_size - row.sum()].any()


def test_relabelled_rewards_match_the_goals_they_were_computed_for(demo_buffer_model):
    buffer = demo_buffer_model.replay_buffer
    env = buffer.env.envs[0].unwrapped
    for samples in (sample_minibatches(buffer, 50, 32), buffer.sample_demo_minibatches(50, 32)):
        expected = env.compute_reward(
            samples.next_observations["achieved_goal"].numpy(), samples.observations["desired_goal"].numpy(), {}
        )
        np.testing.assert_array_equal(samples.rewards.numpy().ravel(), expected)
        assert th.equal(samples.observations["desired_goal"], samples.next_observations["desired_goal"])


def test_her_minibatches_relabel_int_her_ratio_rows_of_each(demo_buffer_model):
    """For SB3's HerReplayBuffer: of each minibatch, the last ``int(0.8·B)`` rows have relabelled goals."""
    source = demo_buffer_model.replay_buffer
    buffer = HerReplayBuffer(5000, source.observation_space, source.action_space, env=source.env)
    for name in ("observations", "next_observations"):
        for key, value in getattr(source, name).items():
            getattr(buffer, name)[key][:] = value[: buffer.buffer_size]
    buffer.actions[:], buffer.rewards[:], buffer.dones[:] = source.actions, source.rewards, source.dones
    buffer.ep_start[:], buffer.ep_length[:], buffer.pos = source.ep_start, source.ep_length, source.pos
    # every stored goal is far from every achieved goal, so a goal equal to an achieved goal was relabelled
    buffer.observations["desired_goal"][:] = 10.0
    samples = sample_minibatches(buffer, 30, 20)
    relabelled = (samples.observations["desired_goal"] != 10.0).all(dim=1).reshape(30, 20).numpy()
    n_virtual = int(buffer.her_ratio * 20)
    assert (relabelled[:, 20 - n_virtual :]).all() and not relabelled[:, : 20 - n_virtual].any()


def test_demo_minibatches_carry_the_next_demo_action(demo_buffer_model):
    buffer = demo_buffer_model.replay_buffer
    store = buffer.demo_store
    actions = store.actions[: store.size(), 0]
    for episode_value in range(store.size()):
        actions[episode_value] = episode_value / 1000.0
    try:
        samples = buffer.sample_demo_minibatches(10, 16)
        rows = np.rint(samples.actions[:, 0].numpy() * 1000).astype(int)
        np.testing.assert_allclose(samples.next_actions[:, 0].numpy(), (rows + 1) / 1000.0, atol=1e-6)
    finally:
        actions[:] = 0.5


# ------------------------------------------------------------------------------------------- SAC family
SAC_FAMILY = [("sac_norm", {}), ("sqil", {}), ("amp", {}), ("awac", dict(offline_steps=0))]


@pytest.mark.parametrize("name, kwargs", SAC_FAMILY)
def test_sac_family_fast_step_equals_reference_step_on_the_same_rounds(name, kwargs):
    """The SAC family's steps read the same normalised states in both loops; fused Adam and the fused Polyak update
    round differently from SB3's: equal to float tolerance."""
    fast, reference = (_warm_model(name, update_loop=loop, **kwargs) for loop in ("fast", "reference"))
    before = {key: value.clone() for key, value in reference.policy.state_dict().items()}
    np.random.seed(1)
    rounds = [reference._rounds(1, 32, TrainLog()) for _ in range(3)]
    fast._use_fused_optimizers(fast._optimizers())
    assert all(group["fused"] for group in fast.critic.optimizer.param_groups)
    for step, step_rounds in enumerate(rounds):
        for model in (fast, reference):
            th.manual_seed(step)  # the same reparameterised actions for both
            for data in step_rounds:
                model._update_step(data, TrainLog())
            model._update_targets()
    after_fast, after_reference = fast.policy.state_dict(), reference.policy.state_dict()
    moved = [key for key in before if not th.equal(before[key], after_reference[key])]
    assert any(key.startswith("actor.") for key in moved) and any(key.startswith("critic_target.") for key in moved)
    for key, value in after_reference.items():
        th.testing.assert_close(after_fast[key], value, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("name, kwargs", SAC_FAMILY)
def test_sac_family_fast_loop_draws_every_round_of_a_call_at_once(name, kwargs):
    """One draw for all gradient steps of a ``train()`` call, each step getting its own rows; same logged keys as the
    reference loop."""
    logged = {}
    for loop in ("fast", "reference"):
        model = _warm_model(name, update_loop=loop, **kwargs)
        draws = []
        original = model._rounds

        def counting(n_batches, batch_size, log, original=original, draws=draws):
            draws.append(n_batches)
            return original(n_batches, batch_size, log)

        model._rounds = counting
        steps = []
        model._update_step = lambda data, log, steps=steps: steps.append(len(data.rewards))
        model.train(gradient_steps=5, batch_size=32)
        assert draws == ([5] if loop == "fast" else [1] * 5)
        assert len(steps) == 5 * (2 if name == "sqil" else 1) and set(steps) == {32}
        del model._rounds, model._update_step
        model.learn(150, reset_num_timesteps=False)
        logged[loop] = {key for key in model.logger.name_to_value if key.startswith("train/")}
    assert logged["fast"] == logged["reference"] and "train/critic_loss" in logged["fast"]


def test_fast_draws_come_in_chunks_of_at_most_draw_chunk(monkeypatch):
    """AWAC's 25 000 offline steps would not fit in memory as one draw."""
    model = _warm_model("sac_norm")
    monkeypatch.setattr(off_policy, "DRAW_CHUNK", 4)
    sizes = []

    def draw(n_batches):
        sizes.append(n_batches)
        return [th.arange(n_batches * 3)]

    steps = [rows for (rows,) in model._step_rounds(10, draw)]
    assert sizes == [4, 4, 2]
    assert [len(rows) for rows in steps] == [3] * 10
    assert th.equal(th.cat(steps), th.cat([th.arange(12), th.arange(12), th.arange(6)]))


def test_agent_minibatches_hold_no_demos(demo_buffer_model):
    samples = demo_buffer_model.replay_buffer.sample_agent_minibatches(50, 32)
    assert samples.actions.shape == (50 * 32, 3) and not _from_demos(samples.actions).any()


@pytest.mark.parametrize("loop", ["fast", "reference"])
def test_col_pretraining_draws_its_demo_batches_as_its_loop_does(loop):
    model = _warm_model("col", update_loop=loop)
    draws = []
    sample_demos = model._sample_demos

    def counting(n_batches, batch_size, next_actions):
        draws.append((n_batches, batch_size, next_actions))
        return sample_demos(n_batches, batch_size, next_actions)

    model._sample_demos = counting
    before = {key: value.clone() for key, value in model.actor.state_dict().items()}
    model.pretrain_actor(5)
    batch = (model.demo_batch_size, False)
    assert draws == ([(5, *batch)] if loop == "fast" else [(1, *batch)] * 5)
    assert any(not th.equal(value, model.actor.state_dict()[key]) for key, value in before.items())
