"""Expert estimators: kNN-LWR against a brute-force Eq. 5, BC against a known linear expert."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_dex import BCExpert, ExpertEstimator, KNNExpert
from sb3_dex.estimators import action_distance


def brute_force_lwr(query: np.ndarray, states: np.ndarray, actions: np.ndarray, k: int, temperature: float) -> np.ndarray:
    out = np.zeros((len(query), actions.shape[1]))
    for i, x in enumerate(query):
        distances = np.array([np.sqrt(np.sum((x - s) ** 2)) for s in states])
        nearest = np.argsort(distances)[:k]
        weights = np.exp(-distances[nearest] / temperature)
        weights /= weights.sum()
        out[i] = sum(w * actions[j] for w, j in zip(weights, nearest, strict=True))
    return out


@pytest.mark.parametrize("k, temperature", [(1, 1.0), (5, 1.0), (7, 0.3)])
def test_knn_matches_brute_force_eq5(k, temperature):
    rng = np.random.default_rng(0)
    query, states = rng.normal(size=(64, 6)), rng.normal(size=(128, 6))
    actions = rng.uniform(-1, 1, size=(128, 3))
    estimate = KNNExpert(k, temperature).estimate(
        th.as_tensor(query, dtype=th.float64), th.as_tensor(states, dtype=th.float64), th.as_tensor(actions, dtype=th.float64)
    )
    expected = brute_force_lwr(query, states, actions, k, temperature)
    np.testing.assert_allclose(estimate.numpy(), expected, rtol=1e-10, atol=1e-12)


def test_knn_returns_the_demo_action_at_a_demo_state():
    rng = np.random.default_rng(1)
    states = th.as_tensor(rng.normal(size=(50, 4)) * 100.0)
    actions = th.as_tensor(rng.uniform(-1, 1, size=(50, 2)))
    # far-apart states: the nearest neighbour (distance 0) dominates the kernel
    np.testing.assert_allclose(KNNExpert(5).estimate(states, states, actions).numpy(), actions.numpy(), atol=1e-12)


def test_knn_rejects_bad_k():
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        KNNExpert(0)
    with pytest.raises(ValueError, match="larger than the support set"):
        KNNExpert(10).estimate(th.zeros(2, 3), th.zeros(4, 3), th.zeros(4, 1))


def test_bc_fits_a_known_linear_expert():
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    weights = rng.uniform(-0.3, 0.3, size=(4, 2))
    states = th.as_tensor(rng.uniform(-1, 1, size=(2048, 4)), dtype=th.float32)
    actions = states @ th.as_tensor(weights, dtype=th.float32)
    expert = BCExpert(4, 2, net_arch=[64, 64], learning_rate=3e-3)
    first = expert.train_step(states[:128], actions[:128])
    for step in range(1500):
        batch = slice((step * 128) % 1920, (step * 128) % 1920 + 128)
        last = expert.train_step(states[batch], actions[batch])
    assert last < first / 50
    test_states = th.as_tensor(rng.uniform(-1, 1, size=(256, 4)), dtype=th.float32)
    with th.no_grad():
        error = action_distance(expert.estimate(test_states), test_states @ th.as_tensor(weights, dtype=th.float32)).mean()
    assert error.item() < 1e-3


def test_with_ema_the_bc_estimate_is_the_polyak_average_of_the_trained_weights():
    th.manual_seed(0)
    expert = BCExpert(4, 2, net_arch=[16], ema=0.1)
    average = [p.clone() for p in expert.net.parameters()]
    states, actions = th.rand(64, 4), th.rand(64, 2) * 2 - 1
    for _ in range(3):
        expert.train_step(states, actions)
        average = [a + 0.1 * (p.detach() - a) for a, p in zip(average, expert.net.parameters(), strict=True)]
    for expected, got in zip(average, expert.average.parameters(), strict=True):
        th.testing.assert_close(got, expected)
    assert not th.equal(expert.estimate(states), expert.net(states))
    th.testing.assert_close(expert.estimate(states), expert.average(states))
    assert not any(p.requires_grad for p in expert.average.parameters())
    plain = BCExpert(4, 2)
    assert plain.average is None and plain.policy is plain.net


@pytest.mark.parametrize("ema", [0.0, 1.5, -0.1, True, "0.1"])
def test_bc_rejects_a_bad_ema_rate(ema):
    with pytest.raises(ValueError, match="ema must be None or a rate in"):
        BCExpert(4, 2, ema=ema)


def test_estimators_follow_the_protocol():
    assert isinstance(KNNExpert(), ExpertEstimator)
    assert isinstance(BCExpert(3, 2), ExpertEstimator)


def test_action_distance_is_mean_squared_difference():
    a, b = th.tensor([[1.0, -1.0, 0.5, 0.0]]), th.tensor([[0.0, 1.0, 0.5, 1.0]])
    assert action_distance(a, b).item() == pytest.approx((1 + 4 + 0 + 1) / 4)
