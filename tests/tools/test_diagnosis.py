"""The phase readers of the diagnosis scripts (``scripts/diagnose_demo_guidance.py``, ``scripts/probe_phases.py``,
``scripts/bc_stability.py``): every phase of a task is seen along its scripted expert's episodes, and none along
random actions of a single-arm task."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import surgical_envs  # noqa: F401  (registers the task ids)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from diagnose_demo_guidance import PROBES, run_episode

SEEDS = (1_000_000, 1_000_001)


@pytest.mark.parametrize("env_id", sorted(PROBES))
def test_the_expert_passes_every_phase_in_task_order(env_id):
    env = gym.make(env_id)
    episodes = [run_episode(env, seed, PROBES[env_id], lambda obs, expert: expert, None) for seed in SEEDS]
    for name in PROBES[env_id].names:
        assert any(episode["phases"][name] for episode in episodes), name
    for episode in episodes:
        assert episode["phases"][PROBES[env_id].names[-1]] == episode["success"]


@pytest.mark.parametrize("env_id", ["NeedlePick-v0", "GauzeRetrieve-v0", "PegTransfer-v0"])
def test_random_actions_pass_no_phase_of_a_pick(env_id):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)

    def random(obs, expert):
        return rng.uniform(-1, 1, expert.shape).astype(np.float32)

    episode = run_episode(env, SEEDS[0], PROBES[env_id], random, None)
    assert not any(episode["phases"].values())


def test_probe_runs_the_deployed_policy_and_reads_the_twin_critics_gap_and_the_advantage_weights():
    from probe_phases import critic_summary, policies
    from small_models import small_dex

    from sb3_dex import ProDEX

    env = gym.make("PointPickPlace-v0")
    model = small_dex(
        env,
        ProDEX,
        n_demos=3,
        bc_kwargs=dict(net_arch=[32, 32], pretrain_steps=5),
        deploy_proposal=True,
        scale_alpha=False,
        advantage_temperature=0.1,
    )
    model.learn(200)
    obs, _ = env.reset(seed=0)
    deployed = policies(model)["deployed"](obs, np.zeros(env.action_space.shape, np.float32))
    np.testing.assert_array_equal(deployed, model.predict(obs, deterministic=True)[0])
    summary = critic_summary(model, rows=64)
    assert set(summary) == {"demos", "replay"}
    for figures in summary.values():
        assert figures["min Q"] <= figures["mean Q"] and figures["mean |Q1 - Q2|"] > 0
        assert figures["advantage sd"] > 0 and 0 < figures["mean weight"] <= 20 and 0 <= figures["weight at cap"] <= 1


def test_a_model_without_its_own_estimator_is_measured_with_dex_knn_and_a_bc_fit_to_the_demos():
    from diagnose_demo_guidance import ALGORITHMS, Estimator, preserved_random_state
    from small_models import FAST

    from sb3_dex import KNNExpert
    from sb3_dex.estimators import action_distance

    env = gym.make("NeedlePick-v0")
    model = ALGORITHMS["ddpgbc"]("MultiInputPolicy", env, n_demos=2, seed=0, policy_kwargs=dict(net_arch=[32]), **FAST)
    model.learn(60)
    with preserved_random_state():
        unfitted, fitted = Estimator(model, bc_steps=0), Estimator(model, bc_steps=300)
    assert isinstance(fitted.expert, KNNExpert) and fitted.expert.k == 5
    support = fitted.all_support

    def bc_error(estimator):
        with th.no_grad():
            return float(action_distance(estimator.bc.estimate(support.observations), support.actions).mean())

    assert bc_error(fitted) < 0.5 * bc_error(unfitted)
    episode = run_episode(env, SEEDS[0], PROBES["NeedlePick-v0"], lambda obs, expert: expert, fitted)
    first = episode["steps"][0]
    assert first["estimate_bc_vs_expert"] >= 0 and first["estimate_vs_expert"] >= 0
    assert first["agent_vs_expert"] == 0  # the expert drives the episode
