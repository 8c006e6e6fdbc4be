"""ProDEX: each of its terms changes the update as documented, it is DEX with them switched off, and it saves,
loads, registers and runs in a lockstep group like the other methods."""

from __future__ import annotations

import inspect
import logging
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from small_models import small_dex
from stable_baselines3.common.logger import configure

from sb3_dex import DEX
from sb3_dex.baselines import make_model
from sb3_dex.benchmark.cells import PRODEX_AWR, preset_cells
from sb3_dex.common.critics import preferred, q_values, smallest
from sb3_dex.common.training import TrainLog
from sb3_dex.estimators import action_distance
from sb3_dex.export.exporter import DeployablePolicy
from sb3_dex.export.exporter import policy_input_names as exported_names
from sb3_dex.lockstep import Lockstep
from sb3_dex.prodex import ProDEX
from sb3_dex.zoo.registry import registered_algorithms

ENV = "PointPickPlace-v0"
#: ProDEX with every addition switched off, one critic and the reference's demo share: DEX's settings
AS_DEX = dict(
    propose=False,
    bootstrap_proposal=False,
    advantage_temperature=0.0,
    action_l2=1.0,
    averaged_actor=False,
    deploy_proposal=False,
    target_clip=(-DEX.target_bound / (1 - 0.99), 0.0),
    bc_init=False,
    expert_estimator="knn",
    policy_kwargs=dict(net_arch=[32, 32], n_critics=1),
    replay_buffer_kwargs=dict(demo_ratio=None),
)


#: the BC estimator as small as the actor (bc_init copies one into the other), and briefly pretrained
SMALL_BC = dict(net_arch=[32, 32], pretrain_steps=50)


#: ProDEX with the kNN estimate as its proposal: the estimates of a train() call are drawn with its minibatches
KNN = dict(expert_estimator="knn", bc_init=False, deploy_proposal=False)


#: ProDEX's advantage-weighted actor at another temperature than its default
AWR = dict(advantage_temperature=0.5)


#: ProDEX's first actor: it ascends the critic, with TD3+BC's scale of the guidance and DEX's action penalty
CRITIC_ACTOR = dict(advantage_temperature=0.0, scale_alpha=True, action_l2=1.0)


def _prodex(**kwargs) -> ProDEX:
    return small_dex(gym.make(ENV), algo=ProDEX, **{"n_demos": 3, "bc_kwargs": SMALL_BC, **kwargs})


def _trained(**kwargs) -> ProDEX:
    model = _prodex(**kwargs)
    model.learn(200)
    model.set_logger(configure(None, []))
    return model


def test_with_its_additions_off_it_is_dex_bit_for_bit():
    dex = small_dex(gym.make(ENV), n_demos=3)
    dex.learn(300)
    prodex = _prodex(**AS_DEX)
    prodex.learn(300)
    expected, params = dex.policy.state_dict(), prodex.policy.state_dict()
    assert set(expected) == set(params) and all(th.equal(value, params[key]) for key, value in expected.items())


def test_its_defaults_are_twin_critics_and_symmetric_sampling():
    model = _prodex()
    assert len(model.critic.q_networks) == 2 and len(DEX("MultiInputPolicy", gym.make(ENV), n_demos=3).critic.q_networks) == 1
    assert model.replay_buffer.demo_ratio == 0.5
    model.learn(100)
    assert model.replay_buffer._demo_share() == 0.5


def test_its_defaults_are_the_best_measured_setting():
    """The advantage-weighted actor without the action penalty, averaged and deployed beside the averaged BC
    estimate, and the critic target clipped to the range of the sparse rewards' returns (DEX's is five times wider)."""
    model = _prodex()
    assert model.advantage_temperature == 0.1 and not model.scale_alpha and model.action_l2 == 0.0
    assert model.policy.act_with_target and model.policy.choose_proposal and model.expert.ema == 0.01
    model.learn(100)
    dex = small_dex(gym.make(ENV), n_demos=3)
    dex.learn(100)
    assert model._critic_target_clip() == pytest.approx((-100.0, 0.0)) and dex._critic_target_clip() == pytest.approx(
        (-500.0, 0.0)
    )


def test_the_zoo_file_gives_the_class_defaults_of_its_additions():
    zoo = yaml.safe_load(Path(__file__).resolve().parents[2].joinpath("zoo_hyperparams", "prodex.yml").read_text())
    defaults = {name: p.default for name, p in inspect.signature(ProDEX).parameters.items()}
    for task, settings in zoo.items():
        named = set(settings) & set(defaults) - {"policy", "n_demos", "buffer_size", "replay_buffer_class"}
        named -= {"replay_buffer_kwargs"}  # the zoo's string form of the buffer's settings
        named -= {"bc_kwargs"}  # the class fills in its BC defaults where its argument is None
        assert settings["bc_kwargs"] == {"ema": ProDEX.default_bc_ema}, task
        assert named >= {"alpha", "actor_warmup", "q_filter", "scale_alpha", "advantage_temperature", "action_l2"}, task
        assert named >= {"averaged_actor", "deploy_proposal", "target_clip"}, task
        assert {name: settings[name] for name in named} == {name: defaults[name] for name in named}, task


def test_symmetric_sampling_puts_half_of_each_batch_on_the_demos():
    model = _trained()
    buffer = model.replay_buffer
    np.random.seed(0)
    batch = buffer.sample_minibatches(40, 64)
    demo_actions = buffer.demo_store.actions[: buffer.n_demo_transitions, 0]
    from_demos = (batch.actions.numpy()[:, None, :] == demo_actions[None]).all(-1).any(-1)
    assert from_demos.mean() == pytest.approx(0.5, abs=0.05)


def test_preferred_takes_the_higher_valued_action_per_row():
    model = _trained(**KNN)
    states = th.randn(64, model.policy.normalizer.state_dim)
    own, proposal = th.rand(64, 3) * 2 - 1, th.rand(64, 3) * 2 - 1
    actions, values, chosen = preferred(model.critic, states, own, proposal)
    own_q, proposal_q = (smallest(q_values(model.critic, states, a)) for a in (own, proposal))
    assert th.equal(chosen, proposal_q > own_q) and 0 < chosen.float().mean() < 1
    assert th.equal(actions, th.where(chosen, proposal, own)) and th.equal(values, th.maximum(own_q, proposal_q))


def test_the_target_bootstraps_from_the_proposal_where_the_target_critic_prefers_it():
    model = _trained(**KNN)
    batch = model._draw_minibatches(1, 32)
    data, log = batch.replay, TrainLog()
    proposal = model._target_proposal(batch)
    assert proposal is batch.expert_next
    with th.no_grad():
        own = model._target_actions(data)
        own_q, proposal_q = (smallest(q_values(model.critic_target, data.next_observations, a)) for a in (own, proposal))
        penalty = batch.alpha * action_distance(own, proposal).unsqueeze(-1)
        expected = data.rewards + (1 - data.dones) * model.gamma * th.maximum(own_q, proposal_q) - penalty
        current = smallest(q_values(model.critic, data.observations, data.actions))
    loss = model._critic_loss(data, None, log, model._target_term(batch), proposal)
    assert (proposal_q > own_q).any()
    # both critics are regressed to the same target
    twin = [q(th.cat([data.observations, data.actions], 1)) for q in model.critic.q_networks]
    assert loss.item() == pytest.approx(sum(th.nn.functional.mse_loss(q, expected) for q in twin).item(), rel=1e-5)
    without = model._critic_loss(data, None, TrainLog(), model._target_term(batch))
    assert without.item() != pytest.approx(loss.item())
    assert "target_proposal_rate" in log.values and current.shape == expected.shape


def test_the_guidance_counts_only_where_the_critic_prefers_the_estimate():
    model = _trained(**KNN, q_filter=True, advantage_temperature=0.0)
    batch = model._draw_minibatches(1, 32)
    states, expert = batch.replay.observations, batch.expert
    actions_pi = model.actor.mu(states)
    filtered = model._actor_term(batch, TrainLog())(actions_pi)
    _, _, expert_better = preferred(model.critic, states, actions_pi.detach(), expert)
    distances = action_distance(actions_pi, expert)
    assert filtered.item() == pytest.approx((batch.alpha * (distances * expert_better.squeeze(-1)).mean()).item())
    model.q_filter = False
    assert model._actor_term(batch, TrainLog())(actions_pi).item() == pytest.approx(batch.alpha * distances.mean().item())
    assert 0 < expert_better.float().mean() < 1


def test_the_guidance_weight_is_alpha_times_the_critics_scale():
    model = _trained(**KNN, **CRITIC_ACTOR)
    batch = model._draw_minibatches(1, 32)
    states, expert = batch.replay.observations, batch.expert
    actions_pi = model.actor.mu(states).detach().requires_grad_()
    log = TrainLog()
    scaled = model._actor_term(batch, log)(actions_pi)
    with th.no_grad():
        scale = q_values(model.critic, states, actions_pi, first_only=True)[0].abs().mean()
        distance = action_distance(actions_pi, expert).mean()
    assert scale.item() > 0.1
    assert scaled.item() == pytest.approx((batch.alpha * scale * distance).item(), rel=1e-5)
    assert log.values["guidance_weight"][0].item() == pytest.approx(batch.alpha * scale.item(), rel=1e-5)
    # the weight is a constant of the step: the gradient is the scaled distance's, none flows through Q
    scaled.backward()
    expected = batch.alpha * scale * 2 * (actions_pi - expert) / actions_pi.numel()
    assert th.allclose(actions_pi.grad, expected, rtol=1e-4, atol=1e-8)


def test_it_explores_around_the_action_the_critic_prefers():
    model = _trained(**KNN, averaged_actor=False)
    with th.no_grad():
        states = model.policy.state({k: th.as_tensor(v) for k, v in model._last_obs.items()})
        own, proposal = model.actor.mu(states), model._proposal(states)
        expected, _, chosen = preferred(model.critic, states, own, proposal)
    _, scaled = model._sample_action(0, action_noise=None)
    assert np.allclose(scaled, expected.numpy(), atol=1e-6)
    # the acting proposal is the kNN estimate over every demo transition
    support = model._as_states(model.replay_buffer.demo_transitions(None, next_actions=False))
    assert th.allclose(proposal, model.expert.estimate(states, support.observations, support.actions))
    model.propose = False
    _, scaled = model._sample_action(0, action_noise=None)
    assert np.allclose(scaled, own.numpy(), atol=1e-6)
    assert model._proposal_counts[1] == 1 and model._proposal_counts[0] == int(chosen.sum())


def test_each_addition_changes_what_is_learnt():
    reference = _trained()
    switched = [{"propose": False}, {"bootstrap_proposal": False}, {"averaged_actor": False}, {"action_l2": 1.0}]
    for change in [
        *switched,
        {"advantage_temperature": 0.0},
        CRITIC_ACTOR,
        {"q_filter": True},
        {"actor_warmup": 150},
        {"residual": 0.3},
        {"conservative": 1.0},
        AWR,
        {"actor_q_weight": 1.0},
    ]:
        other = _trained(**change)
        pairs = zip(reference.policy.parameters(), other.policy.parameters(), strict=True)
        assert any(not th.equal(a, b) for a, b in pairs), change


def test_the_bc_proposal_learns_the_demos_with_their_own_goals():
    model = _prodex()
    model.learn(40)  # before learning starts: the BC estimator is not trained yet
    demos = model._demo_transitions()
    rows = model._bc_batches(2, 16)
    assert rows.observations.shape == (32, demos.observations.shape[1])
    matches = (rows.observations[:, None] == demos.observations[None]).all(-1)
    assert matches.any(-1).all()
    index = matches.float().argmax(-1)
    assert th.equal(rows.actions, demos.actions[index])


def test_the_actor_and_its_target_start_as_the_pretrained_bc_network():
    model = _prodex(bc_kwargs={**SMALL_BC, "ema": None})
    model.learn(40)
    before = [p.clone() for p in model.expert.net.parameters()]
    model._pretrain_bc()
    assert any(not th.equal(a, b) for a, b in zip(before, model.expert.net.parameters(), strict=True))
    for actor in (model.actor.mu, model.actor_target.mu):
        assert all(th.equal(a, b) for a, b in zip(actor.parameters(), model.expert.net.parameters(), strict=True))
    states = model._demo_transitions().observations
    assert th.equal(model.actor.mu(states), model.expert.estimate(states))


def test_with_an_averaged_bc_estimate_the_actor_starts_as_the_average():
    model = _prodex(bc_kwargs={**SMALL_BC, "ema": 0.05})
    model.learn(40)
    model._pretrain_bc()
    average = list(model.expert.average.parameters())
    assert any(not th.equal(a, b) for a, b in zip(average, model.expert.net.parameters(), strict=True))
    for actor in (model.actor.mu, model.actor_target.mu):
        assert all(th.equal(a, b) for a, b in zip(actor.parameters(), average, strict=True))


def test_during_the_warmup_the_actor_is_the_bc_estimator_and_only_the_critic_learns():
    frozen_bc = {**SMALL_BC, "online": False, "ema": None}  # the BC network as it stops at its pretraining
    warming = _prodex(actor_warmup=10_000, bc_kwargs=frozen_bc)
    warming.learn(300)
    for actor in (warming.actor.mu, warming.actor_target.mu):
        assert all(th.equal(a, b) for a, b in zip(actor.parameters(), warming.expert.net.parameters(), strict=True))
    assert warming.logger.name_to_value["train/critic_loss"] > 0
    after = _prodex(actor_warmup=150, bc_kwargs=frozen_bc)
    after.learn(300)
    pairs = zip(after.actor.mu.parameters(), after.expert.net.parameters(), strict=True)
    assert any(not th.equal(a, b) for a, b in pairs)


def test_with_a_residual_the_actor_is_the_bc_estimator_plus_a_bounded_learnt_correction():
    model = _prodex(residual=0.3, bc_kwargs={**SMALL_BC, "ema": None})
    model.learn(40)
    model._pretrain_bc()
    states = model._demo_transitions().observations
    assert th.equal(model.actor.mu(states), model.expert.estimate(states))  # the correction starts at zero
    model.learn(300, reset_num_timesteps=False)
    correction = model.actor.mu.correction
    assert all(not p.requires_grad for p in model.actor.mu.base.parameters())
    # its base follows the BC estimator, which goes on learning; only the correction is the actor's own
    model._prepare_train()
    for actor in (model.actor.mu, model.actor_target.mu):
        assert all(th.equal(a, b) for a, b in zip(actor.base.parameters(), model.expert.net.parameters(), strict=True))
    with th.no_grad():
        bc, actions = model.expert.estimate(states), model.actor.mu(states)
        assert (actions - bc).abs().max() <= 0.3 + 1e-6
        assert not th.equal(actions, bc) and correction(states).abs().max() > 0


def test_the_conservative_term_is_the_gap_between_the_actors_and_the_stored_actions_values():
    model = _trained(conservative=2.0)
    batch = model._draw_minibatches(1, 16).step(0)
    data, log = batch.replay, TrainLog()
    model.conservative = 0.0
    plain = model._critic_loss(data, None, TrainLog())
    model.conservative = 2.0
    with th.no_grad():
        actions_pi = model.actor.mu(data.observations)
    own, stored = (q_values(model.critic, data.observations, a) for a in (actions_pi, data.actions))
    gap = sum((a - b).mean() for a, b in zip(own, stored, strict=True))
    th.testing.assert_close(model._critic_loss(data, None, log), plain + 2.0 * gap)
    model.train(gradient_steps=2, batch_size=16)
    assert model.logger.name_to_value["train/conservative_gap"] != 0


def test_the_advantage_weighted_actor_regresses_onto_the_stored_actions_by_their_advantage():
    model = _trained(**AWR, action_l2=1.0)
    batch = model._draw_minibatches(1, 16).step(0)
    batch.expert, batch.expert_next = model._estimate(batch)  # as the step makes the online BC estimate
    data, log = batch.replay, TrainLog()
    states, stored = data.observations, data.actions
    actions_pi = model.actor.mu(states)
    with th.no_grad():
        advantages = smallest(q_values(model.critic, states, stored)) - smallest(q_values(model.critic, states, actions_pi))
    weights = (advantages.squeeze(-1) / 0.5).exp().clamp(max=20.0)
    guidance = 5.0 * action_distance(actions_pi, batch.expert).mean()
    expected = (weights * action_distance(actions_pi, stored)).mean() + actions_pi.pow(2).mean() + guidance
    # no -Q(s, π(s)) term: the critic only weighs the stored actions
    th.testing.assert_close(model._guided_actor_loss(data, model._actor_term(batch, log)), expected)
    assert log.values["advantage_weight"] and 0 <= log.values["positive_advantage_rate"][0] <= 1
    model.train(gradient_steps=2, batch_size=16)
    assert 0 < model.logger.name_to_value["train/advantage_weight"] <= 20


def test_the_critics_term_beside_the_regression_is_minus_q_over_its_own_scale():
    model = _trained(**AWR, actor_q_weight=2.0)
    batch = model._draw_minibatches(1, 16).step(0)
    batch.expert, batch.expert_next = model._estimate(batch)
    states, term = batch.replay.observations, model._actor_term(batch, TrainLog())
    with_q = model._guided_actor_loss(batch.replay, term)
    model.actor_q_weight = 0.0
    without_q = model._guided_actor_loss(batch.replay, term)
    q_pi = q_values(model.critic, states, model.actor.mu(states), first_only=True)[0]
    th.testing.assert_close(with_q - without_q, -2.0 * q_pi.mean() / q_pi.abs().mean())
    model.actor_q_weight = 2.0
    actor_params = list(model.actor.parameters())
    gradient_with, gradient_without = (th.autograd.grad(loss, actor_params, retain_graph=True) for loss in (with_q, without_q))
    assert any(not th.allclose(a, b) for a, b in zip(gradient_with, gradient_without, strict=True))


@pytest.mark.parametrize("propose", [True, False])
def test_the_averaged_actor_explores_predicts_and_exports_with_the_actors_target(propose):
    model = _trained(deploy_proposal=False, propose=propose)
    obs = model._last_obs
    states = model.policy.state(model.policy.obs_to_tensor(obs)[0])
    with th.no_grad():
        average, latest = model.actor_target.mu(states), model.actor.mu(states)
    assert not th.allclose(average, latest)
    model.propose = False  # the exploration action without the proposal is the acting network's own
    _, scaled = model._sample_action(0, action_noise=None)
    assert np.allclose(scaled, average.numpy(), atol=1e-6)
    action, _ = model.predict(obs, deterministic=True)
    assert np.allclose(action, model.policy.unscale_action(average.numpy()), atol=1e-6)
    exported = DeployablePolicy(model)(*[th.as_tensor(obs[name]) for name in exported_names(model)])
    assert np.allclose(exported.numpy(), action, atol=1e-5)


def test_the_deployed_proposal_is_the_critics_choice_with_a_copy_of_the_bc_estimate():
    model = _trained()
    model._prepare_train()  # the copy is taken at the start of every train() call, before its BC steps
    pairs = zip(model.policy.proposer.parameters(), model.expert.policy.parameters(), strict=True)
    assert all(th.equal(a, b) for a, b in pairs)
    obs = model._last_obs
    states = model.policy.state(model.policy.obs_to_tensor(obs)[0])
    with th.no_grad():
        own, bc = model.actor_target.mu(states), model.expert.estimate(states, None, None)
        chosen, _, _ = preferred(model.critic, states, own, bc)
    action, _ = model.predict(obs, deterministic=True)
    assert np.allclose(action, model.policy.unscale_action(chosen.numpy()), atol=1e-6)
    exported = DeployablePolicy(model)(*[th.as_tensor(obs[name]) for name in exported_names(model)])
    assert np.allclose(exported.numpy(), action, atol=1e-5)
    # the choice is the proposer's wherever the critics value it higher: a proposer far off never wins
    with th.no_grad():
        for parameter in model.policy.proposer.parameters():
            parameter.fill_(0.0)
        model.policy.proposer[-2].bias.fill_(3.0)  # tanh(3) ≈ 1 in every dimension
    far = preferred(model.critic, states, own, th.tanh(th.full_like(own, 3.0)))[0]
    assert np.allclose(model.predict(obs, deterministic=True)[0], model.policy.unscale_action(far.numpy()), atol=1e-6)


def test_it_says_when_it_pretrains_bc_and_how_long_the_actor_stays_it(caplog):
    with caplog.at_level(logging.INFO, logger="sb3_dex"):
        _prodex(actor_warmup=250).learn(100)
    assert "pretraining its BC estimator for 50 steps" in caplog.text
    assert "its actor is the BC estimator until env step 250" in caplog.text


def test_it_logs_how_often_the_proposals_win():
    model = _prodex()
    model.learn(300)
    values = model.logger.name_to_value
    for key in ("rollout/proposal_rate", "train/target_proposal_rate"):
        assert 0.0 <= values[key] <= 1.0, key
    assert values["train/advantage_weight"] > 0


def test_save_and_load_keep_its_settings_networks_and_buffer(tmp_path):
    model = _trained(
        q_filter=True,
        actor_warmup=100,
        residual=0.5,
        actor_q_weight=0.5,
        bc_kwargs={**SMALL_BC, "ema": 0.05},
        averaged_actor=True,
        deploy_proposal=True,
        **AWR,
    )
    model.save(tmp_path / "prodex.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = ProDEX.load(tmp_path / "prodex.zip", env=gym.make(ENV))
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    switches = ("propose", "bootstrap_proposal", "q_filter", "bc_init")
    assert all(getattr(loaded, name) for name in switches) and loaded.actor_warmup == 100 and loaded.residual == 0.5
    assert loaded.advantage_temperature == 0.5 and loaded.actor_q_weight == 0.5 and not loaded.scale_alpha
    assert loaded.policy.act_with_target
    assert loaded.deploy_proposal and loaded.policy.choose_proposal
    assert loaded.replay_buffer.demo_ratio == 0.5 and len(loaded.critic.q_networks) == 2
    pairs = zip(model.expert.parameters(), loaded.expert.parameters(), strict=True)
    assert loaded._bc_pretrained and loaded.expert.ema == 0.05 and all(th.equal(a, b) for a, b in pairs)
    obs = model._last_obs
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 300


def test_it_is_registered_for_the_zoo_the_presets_and_the_benchmark():
    assert registered_algorithms()["prodex"] is ProDEX
    assert isinstance(make_model("prodex", ENV, n_demos=3), ProDEX)
    cells = preset_cells("prodex")
    assert {c.algo for c in cells} == {"prodex"} and cells[0].task in ("NeedleRegrasp-v0", "BiPegTransfer-v0")
    assert len(cells) == 30
    candidate = preset_cells("prodex-awr")
    assert [(c.task, c.seed) for c in candidate] == [(c.task, c.seed) for c in cells]
    assert all(dict(c.overrides) == PRODEX_AWR for c in candidate)
    model = make_model("prodex", ENV, n_demos=3, **PRODEX_AWR)
    assert model.advantage_temperature == 1.0 and model.policy.act_with_target and model.policy.choose_proposal


@pytest.mark.parametrize(("vectorize", "estimator"), [(False, {}), (False, KNN), (True, {**KNN, **CRITIC_ACTOR})])
def test_a_lockstep_group_of_one_is_the_run_alone(vectorize, estimator):
    """The BC estimator trains within each step and the advantage-weighted actor has its own step, so their runs go
    run by run; with the kNN estimate and the critic's actor they vectorise."""
    alone = _prodex(seed=2, **estimator)
    alone.learn(300)
    group = Lockstep.build(lambda index, seed: _prodex(seed=seed, **estimator), [2], vectorize=vectorize)
    group.learn(300)
    pairs = zip(alone.policy.parameters(), group.models[0].policy.parameters(), strict=True)
    difference = max((a - b).abs().max().item() for a, b in pairs)
    assert difference <= (1e-5 if vectorize else 0.0)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"propose": "yes"}, TypeError),
        ({"q_filter": 1}, TypeError),
        ({"replay_buffer_kwargs": {"demo_ratio": 1.5}}, ValueError),
        ({"replay_buffer_kwargs": {"demo_ratio": float("nan")}}, ValueError),
        ({"replay_buffer_kwargs": {"demo_ratio": 0.5, "demo_in_replay": False}}, ValueError),
        ({"expert_estimator": "knn"}, ValueError),
        ({"bc_kwargs": {"net_arch": [16]}}, ValueError),
        ({"actor_warmup": -1}, ValueError),
        ({"actor_warmup": 100, **KNN}, ValueError),
        ({"actor_warmup": 1.5}, TypeError),
        ({"residual": -0.1}, ValueError),
        ({"residual": 2.5}, ValueError),
        ({"residual": 0.3, "bc_init": False}, ValueError),
        ({"residual": True}, TypeError),
        ({"residual": "0.3"}, TypeError),
        ({"conservative": -1.0}, ValueError),
        ({"conservative": float("nan")}, ValueError),
        ({"conservative": None}, TypeError),
        ({"scale_alpha": True}, ValueError),
        ({"advantage_temperature": -1.0, "scale_alpha": False}, ValueError),
        ({"advantage_temperature": "1", "scale_alpha": False}, TypeError),
        ({"actor_q_weight": -1.0}, ValueError),
        ({"actor_q_weight": float("inf")}, ValueError),
        ({"actor_q_weight": "1"}, TypeError),
        ({"actor_q_weight": 1.0, **CRITIC_ACTOR}, ValueError),
        ({"averaged_actor": 1}, TypeError),
        ({"bc_init": False}, ValueError),
    ],
)
def test_bad_settings_are_refused_with_a_clear_error(kwargs, error):
    with pytest.raises(
        error,
        match=r"propose|q_filter|demo_ratio|bc_init|actor_warmup|residual|conservative|advantage|averaged|deploy|actor_q",
    ):
        _prodex(**kwargs)
