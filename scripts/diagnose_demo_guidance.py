"""Where demo-guided learning fails: DEX's expert estimate and the task phases along the agent's own episodes.

Trains DEX with the paper's settings (or ProDEX, ``--algo prodex``, docs/prodex.md, or the DDPGBC baseline,
``--algo ddpgbc``) on one task and, every ``--every`` env steps, runs ``--episodes`` deterministic episodes of a
separate env. At every step of them it records

* the agent's action a = π(s) and the scripted expert's action e at the same env state (the expert is queried once
  per step on the agent's trajectory, as demo collection queries it, so its waypoint plan advances only when the
  agent's arms meet the expert's own completion tolerances),
* DEX's expert estimate ê = π̂ᵉ(s) as training computes it: kNN-LWR (k = ``model.k``) over a fresh support set of
  ``demo_batch_size`` HER-relabelled demo transitions in the model's normalised state space, and ê_all over every
  demo transition with its original goal (a model without an estimator of its own, DDPGBC, gets DEX's: k = 5),
* the BC estimate ê_bc: the package's BC estimator (3×256) fitted anew at each evaluation, in the normaliser of the
  moment, for ``BC_STEPS`` minibatches on every demo transition with its original goal (ProDEX's pretraining),
* the distances d(ê, e), d(a, e), d(ê_all, e), d(ê_bc, e) and d(a, ê), with d(x, y) = ‖x - y‖² / dim_a,
* the task phases reached (which arm holds the object, the weld, the goal), the expert's waypoint index and the
  distance of the achieved goal to the goal.

The same phases are measured once, after training, for the scripted expert alone and for the expert with the
training exploration noise (Gaussian, std 0.1, clipped to the action bounds); on the expert's own episodes the
estimate error is measured too (with the trained model's normaliser), as the reference for the agent's.
The diagnostics restore NumPy's and PyTorch's random state, so training draws the same numbers as without them.

Usage::

    python scripts/diagnose_demo_guidance.py --env NeedleRegrasp-v0 --seed 0 --steps 30000 --every 10000 \
        --episodes 10 --out results/diagnosis/NeedleRegrasp-v0_seed0.json \
        --plot docs/images/bimanual_NeedleRegrasp-v0.png
"""

from __future__ import annotations

import argparse
import ast
import importlib
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_dex
from sb3_dex.baselines.ddpgbc import DDPGBC
from sb3_dex.demos.collect import find_expert
from sb3_dex.estimators import BCExpert, KNNExpert, action_distance

#: demo cache shared with the benchmark (results/table1)
DEMO_CACHE = "results/table1/demos"
#: the training exploration noise of DEX (std of the Gaussian)
TRAINING_NOISE = 0.1
#: scripted-expert episodes (clean and noisy) measured after training
EXPERT_EPISODES = 5
#: minibatches (of 128) that fit the BC estimate at each evaluation: ProDEX's pretraining of its BC estimator
BC_STEPS = 10_000
#: the distances recorded per step: name -> (first, second) of the per-step actions
DISTANCES = {
    "estimate_vs_expert": ("estimate", "expert"),
    "agent_vs_expert": ("agent", "expert"),
    "estimate_all_vs_expert": ("estimate_all", "expert"),
    "estimate_bc_vs_expert": ("estimate_bc", "expert"),
    "agent_vs_estimate": ("agent", "estimate"),
}

Phases = dict[str, bool]


@dataclass(frozen=True)
class Probe:
    """The phases of one task, in the order an episode passes them, and how to read them off the env.

    :param names: phase names, in task order
    :param read: the phases true at the current step, given the unwrapped env and the last info
    """

    names: tuple[str, ...]
    read: Callable[[Any, dict[str, Any]], Phases]


def _grasp_state(env: Any) -> tuple[int, bool]:
    grasp = env.robot.grasp
    return grasp.holder, grasp.weld is not None


def _pick(env: Any, info: dict[str, Any]) -> Phases:
    holder, welded = _grasp_state(env)
    # the weld forms once the held object is lifted a few millimetres above where it settled: the lift
    return {"grasp": holder == 0, "lift": holder == 0 and welded, "at_goal": bool(info["is_success"])}


def _needle_regrasp(env: Any, info: dict[str, Any]) -> Phases:
    holder, _ = _grasp_state(env)
    return {
        # PSM2 closes on the wire while PSM1 still holds: the shared holder lets PSM2 take over only after PSM1 opens
        "psm2_contact": all(env.robot.grasp.touching(1)),
        "psm1_released": holder != 0,
        "psm2_holds": holder == 1,
        "at_goal": bool(info["is_success"]),
    }


def _bi_peg_transfer(env: Any, info: dict[str, Any]) -> Phases:
    holder, welded = _grasp_state(env)
    # the weld forms once the block is 0.01 S above the goal height: the lift
    return {
        "psm2_grasp": holder == 1,
        "lift": holder == 1 and welded,
        "handover": holder == 0,
        "placed": bool(info["is_success"]),
    }


#: the demo-learning methods the script trains
ALGORITHMS = {"dex": sb3_dex.DEX, "prodex": sb3_dex.ProDEX, "ddpgbc": DDPGBC}

PROBES = {
    "NeedlePick-v0": Probe(("grasp", "lift", "at_goal"), _pick),
    "GauzeRetrieve-v0": Probe(("grasp", "lift", "at_goal"), _pick),
    "PegTransfer-v0": Probe(("grasp", "lift", "at_goal"), _pick),
    "NeedleRegrasp-v0": Probe(("psm2_contact", "psm1_released", "psm2_holds", "at_goal"), _needle_regrasp),
    "BiPegTransfer-v0": Probe(("psm2_grasp", "lift", "handover", "placed"), _bi_peg_transfer),
}


@contextmanager
def preserved_random_state() -> Iterator[None]:
    """Run a block without changing the global random streams that training draws from."""
    np_state, th_state = np.random.get_state(), th.random.get_rng_state()
    try:
        yield
    finally:
        np.random.set_state(np_state)
        th.random.set_rng_state(th_state)


class Estimator:
    """The expert estimates at single observations, in the model's normalised state space as it is now.

    Built from the model as it is now (its normaliser moves during training): the full support holds every demo
    transition with its original goal; the batch support is drawn anew for each query, as each gradient step draws
    its own demo minibatch. The estimator is the model's own (DEX's kNN-LWR, ProDEX's BC network), or DEX's kNN-LWR
    for a model that has none (DDPGBC); the BC estimate is fitted to the full support.

    :param model: a model that learns from demos (DEX, ProDEX, DDPGBC)
    :param bc_steps: minibatches that fit the BC estimate
    """

    def __init__(self, model: Any, bc_steps: int = BC_STEPS):
        self.model = model
        own = getattr(model, "expert", None)
        self.expert = KNNExpert() if own is None else own
        transitions = model.replay_buffer.demo_transitions(env=model._vec_normalize_env)
        self.all_support = model._as_states(transitions)
        self.bc = fit_bc(self.all_support.observations, self.all_support.actions, bc_steps)

    def state(self, obs: dict[str, np.ndarray]) -> th.Tensor:
        tensor, _ = self.model.policy.obs_to_tensor(obs)
        with th.no_grad():
            return self.model.policy.state(tensor)

    def batch(self, state: th.Tensor) -> th.Tensor:
        demo = self.model._sample_demos(1, self.model.demo_batch_size, next_actions=True)
        with th.no_grad():
            return self.expert.estimate(state, demo.observations, demo.actions)[0]

    def full(self, state: th.Tensor) -> th.Tensor:
        with th.no_grad():
            return self.expert.estimate(state, self.all_support.observations, self.all_support.actions)[0]

    def cloned(self, state: th.Tensor) -> th.Tensor:
        with th.no_grad():
            return self.bc.estimate(state)[0]


def fit_bc(states: th.Tensor, actions: th.Tensor, steps: int, batch_size: int = 128) -> BCExpert:
    """The package's BC estimator fitted by ``steps`` minibatch updates on ``(states, actions)``."""
    bc = BCExpert(states.shape[-1], actions.shape[-1]).to(states.device)
    for _ in range(steps):
        rows = th.randint(len(states), (batch_size,), device=states.device)
        bc.train_step(states[rows], actions[rows])
    return bc


def run_episode(
    env: gym.Env,
    seed: int,
    probe: Probe,
    policy: Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray],
    estimator: Estimator | None,
) -> dict[str, Any]:
    """One episode driven by ``policy(obs, expert_action)``; the per-step records and the episode's phases.

    :return: ``phases`` (reached at some step), ``success`` (at the last step), ``goal_distance`` (last step) and
        ``min_goal_distance``, ``waypoint`` (the expert's last waypoint index), and ``steps``: per step the stage
        (furthest phase reached so far, -1 for none) and, with an estimator, the distances
    """
    expert = find_expert(env)
    unwrapped: Any = env.unwrapped
    obs, info = env.reset(seed=seed)
    reached = dict.fromkeys(probe.names, False)
    steps, goal_distances = [], []
    done = False
    while not done:
        expert_action = np.asarray(expert(obs), dtype=np.float32)
        action = policy(obs, expert_action)
        record: dict[str, Any] = {"stage": max((i for i, name in enumerate(probe.names) if reached[name]), default=-1)}
        if estimator is not None:
            state = estimator.state(obs)
            actions = {
                "agent": th.as_tensor(action),
                "expert": th.as_tensor(expert_action),
                "estimate": estimator.batch(state),
                "estimate_all": estimator.full(state),
                "estimate_bc": estimator.cloned(state),
            }
            for name, (first, second) in DISTANCES.items():
                record[name] = float(action_distance(actions[first], actions[second]))
        steps.append(record)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        for name, value in probe.read(unwrapped, info).items():
            reached[name] |= value
        goal_distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
    return {
        "phases": reached,
        "success": bool(info["is_success"]),
        "goal_distance": goal_distances[-1],
        "min_goal_distance": min(goal_distances),
        "waypoint": int(unwrapped.task.expert.current),
        "steps": steps,
    }


def summarise(episodes: list[dict[str, Any]], probe: Probe) -> dict[str, Any]:
    """Fractions of episodes that reached each phase, last-step success, goal distances and the mean distances
    (over all steps, and per stage: the steps whose furthest phase reached so far is that phase)."""
    summary: dict[str, Any] = {
        "episodes": len(episodes),
        "success": float(np.mean([ep["success"] for ep in episodes])),
        "phase_reach": {name: float(np.mean([ep["phases"][name] for ep in episodes])) for name in probe.names},
        "goal_distance": float(np.mean([ep["goal_distance"] for ep in episodes])),
        "min_goal_distance": float(np.mean([ep["min_goal_distance"] for ep in episodes])),
        "expert_waypoint": float(np.mean([ep["waypoint"] for ep in episodes])),
    }
    steps = [step for ep in episodes for step in ep["steps"]]
    if "agent_vs_expert" in steps[0]:
        summary["distance"] = {name: float(np.mean([step[name] for step in steps])) for name in DISTANCES}
        stages = {"start": -1, **{name: i for i, name in enumerate(probe.names)}}
        summary["distance_by_stage"] = {
            stage: {"steps": len(at), **{name: float(np.mean([step[name] for step in at])) for name in DISTANCES}}
            for stage, index in stages.items()
            if (at := [step for step in steps if step["stage"] == index])
        }
    return summary


class Diagnosis(BaseCallback):
    """Every ``every`` env steps: the agent's evaluation episodes, summarised, and the JSON file rewritten.

    :param eval_env: the evaluation env
    :param probe: the task's phases
    :param every: env steps between evaluations
    :param episodes: episodes per evaluation
    :param eval_seed: seed of the first evaluation episode (the same episodes at every evaluation)
    :param write: called with the list of summaries after each evaluation
    """

    def __init__(
        self,
        eval_env: gym.Env,
        probe: Probe,
        every: int,
        episodes: int,
        eval_seed: int,
        write: Callable[[list[dict[str, Any]]], None],
    ):
        super().__init__()
        self.eval_env, self.probe, self.every, self.episodes, self.eval_seed = eval_env, probe, every, episodes, eval_seed
        self.write = write
        self.evaluations: list[dict[str, Any]] = []
        self.next_eval = every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.evaluations.append({"timesteps": self.num_timesteps, **self.evaluate()})
            self.next_eval += self.every
            self.write(self.evaluations)
        return True

    def evaluate(self) -> dict[str, Any]:
        model: Any = self.model
        with preserved_random_state():
            estimator = Estimator(model)
            episodes = [
                run_episode(self.eval_env, self.eval_seed + i, self.probe, agent_policy(model), estimator)
                for i in range(self.episodes)
            ]
        return summarise(episodes, self.probe)


def agent_policy(model: Any) -> Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]:
    """The agent's deterministic action (the benchmark's evaluation)."""
    return lambda obs, expert_action: model.predict(obs, deterministic=True)[0]


def noisy_expert_policy(rng: np.random.Generator, std: float) -> Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]:
    """The expert with DEX's exploration noise: Gaussian, clipped to the action bounds as training clips it."""

    def act(obs: dict[str, np.ndarray], expert_action: np.ndarray) -> np.ndarray:
        return np.clip(expert_action + rng.normal(0.0, std, expert_action.shape), -1.0, 1.0).astype(np.float32)

    return act


def plot(result: dict[str, Any], path: Path) -> None:
    """Distances vs env steps (left) and phase-reach fractions vs env steps (right; the scripted expert and the
    noisy expert as markers on the right edge)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evaluations = result["evaluations"]
    steps = [ev["timesteps"] for ev in evaluations]
    run = f"{result['env']}, {ALGORITHMS[result['algo']].__name__}"
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for name in DISTANCES:
        left.plot(steps, [ev["distance"][name] for ev in evaluations], marker="o", label=name.replace("_", " "))
    # the estimator's error where the demos are, the reference for its error where the agent goes
    own = result["expert"]["distance"]["estimate_vs_expert"]
    left.axhline(own, linestyle="--", color=colours[0], label="estimate vs expert, expert's episodes")
    left.set(xlabel="env steps", ylabel="d = ‖x − y‖² / dim_a", title=f"{run}: action distances")
    left.legend(fontsize=8)
    names = result["phases"]
    for i, name in enumerate([*names, "success"]):
        colour = colours[i % len(colours)]
        values = [ev["phase_reach"][name] if name in names else ev["success"] for ev in evaluations]
        right.plot(steps, values, marker="o", color=colour, label=name)
        # the references side by side right of the curves, so that equal fractions stay visible
        edge = steps[-1] * (1.04 + 0.015 * i)
        for key, marker in (("expert", "*"), ("noisy_expert", "x")):
            reference = result[key]
            right.plot(edge, reference["phase_reach"][name] if name in names else reference["success"], marker, color=colour)
    right.set(
        xlabel="env steps (★ expert, × noisy expert)",
        ylabel="fraction of episodes",
        ylim=(-0.05, 1.05),
        title=f"{run}: phases reached",
    )
    right.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True, choices=sorted(PROBES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--algo", choices=sorted(ALGORITHMS), default="dex", help="DEX, ProDEX or DDPGBC")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="a constructor argument (a Python literal)"
    )
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--every", type=int, default=10_000)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True, help="JSON file of the per-evaluation summaries")
    parser.add_argument("--plot", type=Path, help="PNG file of the plots")
    args = parser.parse_args()

    th.set_num_threads(1)
    importlib.import_module("surgical_envs")  # registers the task ids
    probe = PROBES[args.env]
    # the benchmark's evaluation seeds (sb3_dex.benchmark.train)
    eval_seed = 1_000_000 + 1000 * args.seed
    started = time.time()
    env, eval_env = gym.make(args.env), gym.make(args.env)
    algorithm = ALGORITHMS[args.algo]
    settings = {key: ast.literal_eval(value) for key, _, value in (item.partition("=") for item in args.set)}
    model = algorithm("MultiInputPolicy", env, seed=args.seed, demo_cache_dir=DEMO_CACHE, device="cpu", **settings)
    result: dict[str, Any] = {
        "env": args.env,
        "algo": args.algo,
        "seed": args.seed,
        "steps": args.steps,
        "every": args.every,
        "episodes": args.episodes,
        "eval_seed": eval_seed,
        "settings": {
            **{name: getattr(model, name) for name in ("alpha", "k", "bc_weight") if hasattr(model, name)},
            "demo_batch_size": model.demo_batch_size,
            "n_demos": 100,
            **settings,
        },
        "phases": list(probe.names),
        "evaluations": [],
    }

    def write(evaluations: list[dict[str, Any]]) -> None:
        result.update(evaluations=evaluations, wall_time_s=round(time.time() - started, 1))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
        print(f"{evaluations[-1]['timesteps']} steps: {json.dumps(evaluations[-1]['phase_reach'])}", flush=True)

    diagnosis = Diagnosis(eval_env, probe, args.every, args.episodes, eval_seed, write)
    model.learn(args.steps, callback=diagnosis)

    with preserved_random_state():
        estimator = Estimator(model)
        rng = np.random.default_rng(args.seed)
        seeds = [eval_seed + i for i in range(EXPERT_EPISODES)]
        clean = [run_episode(eval_env, s, probe, lambda obs, e: e, estimator) for s in seeds]
        noisy = [run_episode(eval_env, s, probe, noisy_expert_policy(rng, TRAINING_NOISE), estimator) for s in seeds]
    result.update(expert=summarise(clean, probe), noisy_expert=summarise(noisy, probe))
    write(diagnosis.evaluations)
    if args.plot is not None:
        plot(result, args.plot)
    env.close()
    eval_env.close()


if __name__ == "__main__":
    main()
