"""Lockstep groups: K runs in one process train as the same runs would alone, independently of each other, save as
ordinary models, resume as a group, and refuse what cannot be a group."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest
import torch as th
from small_models import FAST, small_dex

from sb3_dex import DEX
from sb3_dex.baselines import make_model
from sb3_dex.benchmark import Cell
from sb3_dex.benchmark.runner import lockstep_jobs
from sb3_dex.benchmark.train import _Evaluation, run_cell, run_group
from sb3_dex.demos import NoExpertError
from sb3_dex.lockstep import Lockstep, train

ENV = "PointPickPlace-v0"
STEPS = 300  # 50 warm-up steps, then 10 train() calls of 5 gradient steps


def _dex(index: int, seed: int, **kwargs) -> DEX:
    return small_dex(gym.make(ENV), seed=seed, **{"n_demos": 3, **kwargs})


def _alone(seed: int, **kwargs) -> DEX:
    model = _dex(0, seed, **kwargs)
    model.learn(STEPS)
    return model


def _max_difference(first: th.nn.Module, second: th.nn.Module) -> float:
    return max((a - b).abs().max().item() for a, b in zip(first.parameters(), second.parameters(), strict=True))


def _assert_same_optimizer_state(first: th.optim.Optimizer, second: th.optim.Optimizer, atol: float) -> None:
    for a, b in zip(first.state.values(), second.state.values(), strict=True):
        assert float(a["step"]) == float(b["step"])
        for key in ("exp_avg", "exp_avg_sq"):
            assert th.allclose(a[key], b[key], atol=atol, rtol=0), key


def test_a_group_of_one_is_the_run_alone():
    """Run by run: bit for bit. Vectorised: to float rounding (batched matrix products round differently)."""
    alone = _alone(3)
    for vectorize, atol in ((False, 0.0), (True, 1e-5)):
        group = Lockstep.build(_dex, [3], vectorize=vectorize)
        assert group.vectorize is vectorize
        group.learn(STEPS)
        model = group.models[0]
        assert model._n_updates == alone._n_updates == 50
        assert _max_difference(alone.policy, model.policy) <= atol
        for network in ("actor", "critic"):
            _assert_same_optimizer_state(getattr(alone, network).optimizer, getattr(model, network).optimizer, atol)
        assert model.logger.name_to_value["train/critic_loss"] == pytest.approx(
            alone.logger.name_to_value["train/critic_loss"], rel=1e-4
        )
        assert model.logger.name_to_value["train/alpha"] == 5.0


def test_ddpg_her_in_a_vectorised_group_is_the_run_alone():
    def ddpg(index: int, seed: int):
        settings = {**FAST, "policy_kwargs": dict(net_arch=[32, 32])}
        return make_model("ddpg_norm", gym.make(ENV), seed=seed, **{k: v for k, v in settings.items() if "demo" not in k})

    alone = ddpg(0, 1)
    alone.learn(STEPS)
    group = Lockstep.build(ddpg, [1], vectorize=True)
    group.learn(STEPS)
    assert _max_difference(alone.policy, group.models[0].policy) <= 1e-5


@pytest.mark.parametrize("vectorize", [False, True])
def test_runs_are_independent(vectorize):
    """Run 0 trains the same whatever run 1 is (its seed, data and α), and the runs do not train alike."""
    with_one = Lockstep.build(lambda index, seed: _dex(index, seed, alpha=[5.0, 1.0][index]), [0, 1], vectorize=vectorize)
    with_one.learn(STEPS)
    with_other = Lockstep.build(
        lambda index, seed: _dex(index, seed, alpha=5.0, n_demos=[3, 4][index]), [0, 7], vectorize=vectorize
    )
    with_other.learn(STEPS)
    assert _max_difference(with_one.models[0].policy, with_other.models[0].policy) <= 1e-6
    assert _max_difference(with_one.models[0].policy, with_one.models[1].policy) > 1e-3
    assert with_one.models[1].logger.name_to_value["train/alpha"] == 1.0


def test_each_run_saves_and_loads_as_an_ordinary_model(tmp_path):
    models = train("dex", ENV, seeds=[0, 1], total_timesteps=STEPS, n_demos=3, vectorize=True, **_small())
    models[1].save(tmp_path / "run1")
    loaded = DEX.load(tmp_path / "run1", env=gym.make(ENV))
    assert _max_difference(models[1].policy, loaded.policy) == 0
    _assert_same_optimizer_state(models[1].critic.optimizer, loaded.critic.optimizer, 0.0)
    obs, _ = gym.make(ENV).reset(seed=0)
    assert (models[1].predict(obs, deterministic=True)[0] == loaded.predict(obs, deterministic=True)[0]).all()
    loaded.learn(100, reset_num_timesteps=False)  # and goes on training alone


def _small() -> dict:
    settings = {key: value for key, value in FAST.items() if key != "buffer_size"}
    return {**settings, "policy_kwargs": dict(net_arch=[32, 32])}


def _cells(seeds: list[int], algo: str = "dex") -> list[Cell]:
    settings = tuple(sorted({"learning_starts": 100, "batch_size": 16, "demo_batch_size": 16, "gradient_steps": 2}.items()))
    if algo != "dex":
        settings = tuple(item for item in settings if item[0] != "demo_batch_size")
    return [Cell(algo, ENV, seed, steps=600, n_demos=2, eval_every=300, eval_episodes=2, overrides=settings) for seed in seeds]


def test_a_killed_group_resumes_from_its_last_complete_checkpoint(tmp_path, monkeypatch):
    cells = _cells([0, 1])
    evaluate = _Evaluation._on_step
    evaluations = []

    def stop_after_the_first_group_checkpoint(self):
        result = evaluate(self)
        if self.curve and self.curve[-1][0] == 300 and self not in evaluations:
            evaluations.append(self)
            if len(evaluations) == len(cells):
                raise KeyboardInterrupt
        return result

    monkeypatch.setattr(_Evaluation, "_on_step", stop_after_the_first_group_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        run_group(cells, tmp_path)
    partial = next((tmp_path / "partial").iterdir())
    progress = json.loads((partial / "progress.json").read_text())
    assert progress["step"] == 300 and [[point[0] for point in curve] for curve in progress["curves"]] == [[300], [300]]
    assert {path.name for path in (partial / "step300").iterdir()} == {cell.name for cell in cells}

    monkeypatch.setattr(_Evaluation, "_on_step", evaluate)
    records = run_group(cells, tmp_path)
    assert not partial.exists()
    alone = run_cell(_cells([0])[0], tmp_path / "alone")
    for cell, record in zip(cells, records, strict=True):
        assert [point[0] for point in record["curve"]] == [300, 600]
        assert record["curve"][0] == progress["curves"][cells.index(cell)][0]
        assert record["lockstep"] == {"group": [c.name for c in cells], "vectorized": False}
        saved = json.loads((tmp_path / f"{cell.name}.json").read_text())
        assert set(saved) == set(alone) | {"lockstep"} and saved["cell"] == cell.to_dict()


def test_the_runner_groups_cells_that_differ_only_by_seed():
    cells = [*_cells([0, 1, 2]), *_cells([0, 1], algo="td3_norm"), Cell("vinn", ENV, 0), Cell("vinn", ENV, 1)]
    jobs = lockstep_jobs(cells, 2)
    assert [[cell.seed for cell in job] for job in jobs] == [[0, 1], [2], [0, 1], [0], [1]]
    assert [job[0].algo for job in jobs] == ["dex", "dex", "td3_norm", "vinn", "vinn"]  # VINN trains alone
    assert lockstep_jobs(cells, 1) == [(cell,) for cell in cells]


# ---------------------------------------------------------------------------------------------------- bad input
def test_bad_groups_are_refused_with_a_clear_error():
    with pytest.raises(ValueError, match=r"hyperparameters\['alpha'\] must hold one value per seed \(2\)"):
        train("dex", ENV, seeds=[0, 1], total_timesteps=100, hyperparameters={"alpha": [1.0]})
    with pytest.raises(ValueError, match="seeds is empty"):
        train("dex", ENV, seeds=[], total_timesteps=100)
    with pytest.raises(ValueError, match="given both per run"):
        train("dex", ENV, seeds=[0], total_timesteps=100, hyperparameters={"k": [3]}, k=5)
    with pytest.raises(TypeError, match="cannot share one env"):
        train("dex", gym.make(ENV), seeds=[0, 1], total_timesteps=100)
    with pytest.raises(NoExpertError, match="no scripted expert"):
        train("dex", "Pendulum-v1", seeds=[0, 1], total_timesteps=100)
    with pytest.raises(ValueError, match="cannot train in a lockstep group"):
        train("sac_norm", ENV, seeds=[0, 1], total_timesteps=100)
    model = _dex(0, 0)
    with pytest.raises(ValueError, match="the same model appears twice"):
        Lockstep([model, model])
    with pytest.raises(ValueError, match=r"run 1 has train_freq=.*must share it"):
        Lockstep([model, _dex(1, 1, train_freq=10)])
    with pytest.raises(ValueError, match="cannot be vectorised: DDPGBC's gradient step is its own"):
        Lockstep.build(lambda index, seed: make_model("ddpgbc", gym.make(ENV), seed=seed, n_demos=2), [0], vectorize=True)
    with pytest.raises(ValueError, match="vectorize must be True, False or 'auto'"):
        Lockstep([model], vectorize="yes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="2 callbacks for 1 runs"):
        Lockstep([model]).learn(100, callbacks=[None, None])
