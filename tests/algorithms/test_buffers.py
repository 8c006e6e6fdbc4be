"""The demonstration buffers on their own: what ``sample()`` and ``sample_demos()`` draw, and what a saved buffer keeps.

Every demo action carries the index ``i`` of its transition in a component it does not flip
(``-0.5 - 0.001 · (i + 1)``; the env flips only bits whose action is positive), so each sampled row tells which demo
transition it came from; agent actions are all ``AGENT_ACTION``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer, DemoSamples
from sb3_dex.demos import Demonstrations, Episode

N_BITS = 4
AGENT_ACTION = 0.25


def _bit_env() -> BitFlippingEnv:
    return BitFlippingEnv(n_bits=N_BITS, continuous=True, max_steps=N_BITS)


def _tagged_demos(n_episodes: int = 6) -> Demonstrations:
    """Episodes that flip the differing bits one by one; transition ``i`` (counted over all episodes) is tagged ``i``."""
    env = _bit_env()
    episodes, index = [], 0
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        differs = np.flatnonzero(obs["observation"] != obs["desired_goal"])
        if len(differs) < 2:
            continue  # single-step episodes have no next action; keep every episode long enough to have one
        observations, actions, rewards, terminations = [obs], [], [], []
        for bit in differs:
            action = np.full(N_BITS, -0.5, dtype=np.float32)
            action[bit] = 1.0
            action[1 if bit == 0 else 0] = -0.5 - 0.001 * (index + 1)
            obs, reward, terminated, _, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terminations.append(terminated)
            index += 1
        keys = observations[0].keys()
        episodes.append(Episode({k: np.stack([o[k] for o in observations]) for k in keys}, actions, rewards, terminations))
        if len(episodes) == n_episodes:
            break
    return Demonstrations(episodes, {"env_id": None})


def _transitions(demos: Demonstrations) -> list[tuple[int, int]]:
    """(episode, step) of every demo transition, in store order."""
    return [(e, t) for e, episode in enumerate(demos) for t in range(len(episode))]


def _tags(actions: th.Tensor, demos: Demonstrations) -> np.ndarray:
    """The store index of each demo row (read from its tagged action), -1 for agent rows."""
    actions = actions.cpu().numpy()
    flat = np.concatenate([episode.actions for episode in demos])
    tags = np.full(len(actions), -1)
    for row, action in enumerate(actions):
        if not np.allclose(action, AGENT_ACTION):
            (match,) = np.flatnonzero(np.all(np.isclose(flat, action, atol=1e-6), axis=1))
            tags[row] = match
    return tags


def _fill_her(buffer: HerReplayBuffer, n_episodes: int) -> int:
    """Add ``n_episodes`` agent episodes of constant actions; returns the number of transitions added."""
    env, added = _bit_env(), 0
    for seed in range(n_episodes):
        obs, _ = env.reset(seed=1000 + seed)
        done = False
        while not done:
            action = np.full(N_BITS, AGENT_ACTION, dtype=np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            buffer.add(
                {k: v[None] for k, v in obs.items()},
                {k: v[None] for k, v in next_obs.items()},
                action[None],
                np.array([reward]),
                np.array([done]),
                [{"TimeLimit.truncated": truncated and not terminated}],
            )
            obs, added = next_obs, added + 1
    return added


def _her_buffer(demos: Demonstrations, **kwargs: object) -> DemoHerReplayBuffer:
    env = DummyVecEnv([_bit_env])
    buffer = DemoHerReplayBuffer(1000, env.observation_space, env.action_space, env, device="cpu", **kwargs)  # type: ignore[arg-type]
    buffer.add_demonstrations(demos)
    return buffer


def _numpy(samples: DemoSamples | object, field: str) -> dict[str, np.ndarray]:
    return {key: value.cpu().numpy() for key, value in getattr(samples, field).items()}


def test_sample_draws_demo_rows_in_proportion_to_the_stored_transitions() -> None:
    demos = _tagged_demos()
    buffer = _her_buffer(demos)
    n_agent = _fill_her(buffer, 5)
    share = demos.n_transitions / (demos.n_transitions + n_agent)
    np.random.seed(0)
    fractions = []
    for _ in range(20):
        batch = buffer.sample(1000)
        tags = _tags(batch.actions, demos)
        fractions.append(np.mean(tags >= 0))
        # agent rows first, then demo rows, as one concatenated batch
        assert np.all(np.diff(tags >= 0) >= 0)
    assert np.mean(fractions) == pytest.approx(share, abs=0.01)
    assert 0.2 < share < 0.8


def test_plain_buffer_mixes_demos_in_the_same_proportion() -> None:
    space = spaces.Box(-1.0, 1.0, (2,))
    buffer = DemoReplayBuffer(100, space, space, device="cpu")
    for _ in range(30):
        buffer.add(np.zeros((1, 2)), np.zeros((1, 2)), np.full((1, 2), AGENT_ACTION), np.zeros(1), np.array([False]), [{}])
    observations = np.zeros((11, 2), dtype=np.float32)
    actions = np.stack([np.full(2, -0.5 - 0.01 * i) for i in range(10)])
    buffer.add_demonstrations(Demonstrations([Episode(observations, actions, np.zeros(10))], {"env_id": None}))
    np.random.seed(1)
    from_demos = [float(np.mean(buffer.sample(1000).actions[:, 0].numpy() != AGENT_ACTION)) for _ in range(20)]
    assert np.mean(from_demos) == pytest.approx(10 / 40, abs=0.01)


def test_demo_in_replay_false_samples_exactly_as_sb3() -> None:
    demos = _tagged_demos()
    buffer = _her_buffer(demos, demo_in_replay=False)
    _fill_her(buffer, 5)
    np.random.seed(2)
    ours = buffer.sample(256)
    np.random.seed(2)
    sb3 = HerReplayBuffer.sample(buffer, 256)
    assert np.all(_tags(ours.actions, demos) == -1)
    for field in ("actions", "rewards", "dones"):
        th.testing.assert_close(getattr(ours, field), getattr(sb3, field), rtol=0, atol=0)
    for field in ("observations", "next_observations"):
        for key in ours.observations:
            th.testing.assert_close(getattr(ours, field)[key], getattr(sb3, field)[key], rtol=0, atol=0)


def test_demo_batches_are_her_relabelled_with_the_env_reward() -> None:
    demos = _tagged_demos()
    # one relabelled goal per real transition for demos (her_ratio 0.5), four for agent data
    buffer = _her_buffer(demos, n_sampled_goal=4, demo_n_sampled_goal=1, goal_selection_strategy="future")
    assert buffer.demo_store is not None and buffer.demo_store.her_ratio == 0.5
    where = _transitions(demos)
    np.random.seed(3)
    batch = buffer.sample_demos(400, next_actions=False)
    obs, next_obs = _numpy(batch, "observations"), _numpy(batch, "next_observations")
    rewards = batch.rewards.numpy().ravel()
    expected = _bit_env().compute_reward(next_obs["achieved_goal"], obs["desired_goal"], None)
    np.testing.assert_array_equal(rewards, expected)
    np.testing.assert_array_equal(obs["desired_goal"], next_obs["desired_goal"])

    relabelled = 0
    for row, tag in enumerate(_tags(batch.actions, demos)):
        episode, t = where[tag]
        original = demos[episode].observations["desired_goal"][0]
        future = demos[episode].observations["achieved_goal"][t + 1 :]
        if row < 200:  # the real half comes first and keeps the episode's goal
            np.testing.assert_array_equal(obs["desired_goal"][row], original)
        else:
            assert any(np.array_equal(obs["desired_goal"][row], goal) for goal in future), (episode, t)
            relabelled += not np.array_equal(obs["desired_goal"][row], original)
    # the expert reaches its goal at the end, so only goals from before the last step differ from it
    assert relabelled > 20
    assert np.any(rewards == -1.0) and np.any(rewards == 0.0)


def test_sample_demos_returns_the_next_demo_action() -> None:
    demos = _tagged_demos()
    buffer = _her_buffer(demos)
    where = _transitions(demos)
    np.random.seed(4)
    batch = buffer.sample_demos(300)
    assert isinstance(batch, DemoSamples)
    tags = _tags(batch.actions, demos)
    for row, tag in enumerate(tags):
        episode, t = where[tag]
        assert t < len(demos[episode]) - 1, "a last step has no next action and is never drawn"
        np.testing.assert_allclose(batch.next_actions[row].numpy(), demos[episode].actions[t + 1], rtol=0, atol=0)
    last_steps = {i for i, (e, t) in enumerate(where) if t == len(demos[e]) - 1}
    np.random.seed(4)
    every = _tags(buffer.sample_demos(300, next_actions=False).actions, demos)
    assert last_steps & set(every) and not last_steps & set(tags)


def test_saved_replay_buffer_keeps_the_demo_store(tmp_path) -> None:
    demos = _tagged_demos()
    env = DummyVecEnv([_bit_env])
    kwargs = dict(replay_buffer_class=DemoHerReplayBuffer, learning_starts=0, buffer_size=1000, device="cpu")
    model = TD3("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[8]), **kwargs)  # type: ignore[arg-type]
    buffer = model.replay_buffer
    assert isinstance(buffer, DemoHerReplayBuffer)
    buffer.add_demonstrations(demos)
    _fill_her(buffer, 3)
    model.save_replay_buffer(tmp_path / "buffer.pkl")

    other = TD3("MultiInputPolicy", DummyVecEnv([_bit_env]), policy_kwargs=dict(net_arch=[8]), **kwargs)  # type: ignore[arg-type]
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    loaded = other.replay_buffer
    assert isinstance(loaded, DemoHerReplayBuffer) and loaded.demo_store is not None
    assert loaded.n_demo_transitions == demos.n_transitions and loaded.size() == buffer.size()
    for key in ("observation", "achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(loaded.demo_store.observations[key], buffer.demo_store.observations[key])
    np.testing.assert_array_equal(loaded.demo_store.actions, buffer.demo_store.actions)
    np.testing.assert_array_equal(loaded._demo_next_index, buffer._demo_next_index)
    # the store got the new env back (its relabelled rewards need compute_reward) and draws what the original draws
    assert loaded.demo_store.env is other.get_env()
    np.random.seed(5)
    before = buffer.sample_demos(64)
    np.random.seed(5)
    after = loaded.sample_demos(64)
    for field in ("actions", "rewards", "next_actions"):
        th.testing.assert_close(getattr(after, field), getattr(before, field), rtol=0, atol=0)
