"""Which task phases a saved model's policies reach: its actor, the actor's Polyak-averaged target network, its
expert estimate acting alone, the action the critic prefers of actor and estimate (ProDEX's acting rule), and the
policy it deploys (``model.predict``, which the benchmark evaluates), on the benchmark's evaluation episodes; and the
scale of its critic's values on the demonstrations and on replay minibatches (a collapsing critic shows there first).

Reads a model saved by ``model.save`` (a benchmark checkpoint ``results/<sweep>/partial/<cell>/model.zip`` too) and,
for the estimate, the replay buffer saved beside it (it holds the demonstrations). Each policy runs the same
deterministic episodes (the benchmark's evaluation seeds for ``--seed``); the phases are those of
``scripts/diagnose_demo_guidance.py``.

Usage::

    python scripts/probe_phases.py --algo prodex --env BiPegTransfer-v0 --seed 0 \\
        --model results/prodex/partial/prodex__BiPegTransfer-v0__seed0__100000steps__100demos/model.zip

``--bounds 0.1 0.05 0`` adds, for an actor with a ``residual`` correction, the same actor with its correction scaled
to each bound (0: the BC estimate it corrects); ``--shrink 0.95`` the estimate with its actions times 0.95.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from diagnose_demo_guidance import PROBES, run_episode, summarise

import surgical_envs  # noqa: F401  (registers the task ids)
from sb3_dex.baselines import ALGORITHMS
from sb3_dex.common.critics import preferred, q_values, smallest
from sb3_dex.prodex.prodex import ADVANTAGE_WEIGHT_CLIP

Policy = Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]


def policies(model: Any) -> dict[str, Policy]:
    """The actor, its Polyak-averaged target, the expert estimate, the critic's choice between actor and estimate and
    the deployed policy, as ``policy(obs, expert_action)``."""

    def states(obs: dict[str, np.ndarray]) -> th.Tensor:
        tensor, _ = model.policy.obs_to_tensor(obs)
        return model.policy.state(tensor)

    # a loaded model's normaliser stays as it is: the demo states are normalised once, not at every step
    support = model._as_states(model.replay_buffer.demo_transitions(None, next_actions=False))

    def estimate(state: th.Tensor) -> th.Tensor:
        if model.expert.uses_support:
            return model.expert.estimate(state, support.observations, support.actions)
        return model.expert.estimate(state, None, None)

    def act(choose: Callable[[th.Tensor], th.Tensor]) -> Policy:
        def policy(obs: dict[str, np.ndarray], expert_action: np.ndarray) -> np.ndarray:
            with th.no_grad():
                return model.policy.unscale_action(choose(states(obs)).cpu().numpy())[0]

        return policy

    return {
        "actor": act(model.actor.mu),
        "actor target": act(model.actor_target.mu),
        "estimate": act(estimate),
        "critic's choice": act(lambda state: preferred(model.critic, state, model.actor.mu(state), estimate(state))[0]),
        "deployed": lambda obs, expert_action: model.predict(obs, deterministic=True)[0],
    }


def critic_summary(model: Any, rows: int = 2048) -> dict[str, dict[str, float]]:
    """Per data source, the mean and lowest critic value of the stored actions (clipped double Q), with twin critics
    the mean gap between the two, and with an advantage-weighted actor (``advantage_temperature``) the spread of the
    stored actions' advantages over the actor's and the mean of their regression weights and their share at the cap;
    replay rows are drawn (HER-relabelled) as the critic's minibatches are."""
    np.random.seed(0)
    sources = {
        "demos": model._as_states(model.replay_buffer.demo_transitions(None, next_actions=False)),
        "replay": model._as_states(model._sample_replay(1, rows)),
    }
    summary = {}
    with th.no_grad():
        for name, data in sources.items():
            values = q_values(model.critic, data.observations, data.actions)
            q = smallest(values)
            summary[name] = {"mean Q": float(q.mean()), "min Q": float(q.min())}
            if len(values) > 1:
                summary[name]["mean |Q1 - Q2|"] = float((values[0] - values[1]).abs().mean())
            if getattr(model, "advantage_temperature", 0):
                weights, advantages = model.advantage_weights(
                    data.observations, data.actions, model.actor.mu(data.observations)
                )
                summary[name]["advantage sd"] = float(advantages.std())
                summary[name]["mean weight"] = float(weights.mean())
                summary[name]["weight at cap"] = float((weights >= ADVANTAGE_WEIGHT_CLIP).float().mean())
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=["dex", "prodex"], required=True)
    parser.add_argument("--env", choices=sorted(PROBES), required=True)
    parser.add_argument("--model", type=Path, required=True, help="a saved model (.zip)")
    parser.add_argument("--buffer", type=Path, help="its replay buffer (default: replay_buffer.pkl beside the model)")
    parser.add_argument("--seed", type=int, default=0, help="the run's seed (picks the evaluation episodes)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument(
        "--bounds",
        type=float,
        nargs="*",
        default=[],
        help="for a ProDEX actor with a residual: also run it with its correction scaled to each of these bounds",
    )
    parser.add_argument(
        "--shrink", type=float, nargs="*", default=[], help="also run the estimate with its actions times each factor"
    )
    args = parser.parse_args()

    th.set_num_threads(1)
    env = gym.make(args.env)
    model = ALGORITHMS[args.algo].load(args.model, env=env, device="cpu")
    model.load_replay_buffer(args.buffer or args.model.with_name("replay_buffer.pkl"))
    probe = PROBES[args.env]
    seeds = [1_000_000 + 1000 * args.seed + i for i in range(args.episodes)]
    print(f"{args.model} at {model.num_timesteps} env steps, {args.episodes} episodes")
    if args.bounds:
        # the actor's base as the BC estimate is now (it is copied at every train() call, so it lags by one call)
        model._start_actor_from_bc()
        with th.no_grad():
            states = model._as_states(model.replay_buffer.demo_transitions(None, next_actions=False)).observations
            correction = model.actor.mu.bound * model.actor.mu.correction(states)
        rms = correction.pow(2).mean(0).sqrt()
        near_bound = (correction.abs() > 0.9 * model.actor.mu.bound).float().mean()
        print(f"correction on the demo states: rms per dimension {rms.min():.3f}-{rms.max():.3f}, ", end="")
        print(f"within 10 % of its bound {near_bound:.2%}")

    def report(name: str, policy: Policy) -> None:
        summary = summarise([run_episode(env, seed, probe, policy, None) for seed in seeds], probe)
        print(f"{name:>16}: success {summary['success']:.2f}, phases {json.dumps(summary['phase_reach'])}", flush=True)

    for name, figures in critic_summary(model).items():
        print(f"critic on {name}: " + ", ".join(f"{key} {value:.2f}" for key, value in figures.items()))
    probed = policies(model)
    for name, policy in probed.items():
        report(name, policy)
    for factor in args.shrink:
        report(f"estimate x {factor:g}", lambda obs, expert, f=factor: probed["estimate"](obs, expert) * f)
    for bound in args.bounds:
        model.actor.mu.bound = bound  # the actor's policy reads the bound at every call
        report(f"actor, bound {bound:g}", probed["actor"])


if __name__ == "__main__":
    main()
