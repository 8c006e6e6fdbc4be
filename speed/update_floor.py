"""What a DDPG gradient step of DEX's size costs with no RL machinery at all: the floor any update loop stands on.

A bare loop of plain torch (3x256 ReLU actor and critic with their targets, batch 128, one fixed random batch in
memory, no replay buffer, no normaliser, no logging): the critic step towards a clipped, penalised target, the actor
step with DEX's guidance term and the action penalty, fused Adam and one fused Polyak update, the same arithmetic
as a DEX step. Also the speed of one 128x256x256 matrix product, the bulk of that arithmetic.

    python speed/update_floor.py --steps 300 --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch as th
from torch import nn

STATE, ACTION, BATCH, WIDTH = 30, 5, 128, 256


def mlp(inputs: int, outputs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for size in (WIDTH, WIDTH, WIDTH):
        layers += [nn.Linear(inputs, size), nn.ReLU()]
        inputs = size
    return nn.Sequential(*layers, nn.Linear(inputs, outputs))


def bare_step_time(steps: int) -> float:
    """Seconds of CPU time per bare DEX-sized gradient step."""
    actor, critic, actor_target, critic_target = (
        mlp(STATE, ACTION),
        mlp(STATE + ACTION, 1),
        mlp(STATE, ACTION),
        mlp(STATE + ACTION, 1),
    )
    actor_optimizer = th.optim.Adam(actor.parameters(), fused=True)
    critic_optimizer = th.optim.Adam(critic.parameters(), fused=True)
    online = [*actor.parameters(), *critic.parameters()]
    targets = [*actor_target.parameters(), *critic_target.parameters()]
    states, actions, rewards, next_states = (
        th.randn(BATCH, STATE),
        th.randn(BATCH, ACTION),
        -th.rand(BATCH, 1),
        th.randn(BATCH, STATE),
    )
    expert, expert_next = th.randn(BATCH, ACTION).tanh(), th.randn(BATCH, ACTION).tanh()

    def step() -> None:
        with th.no_grad():
            next_actions = actor_target(next_states).tanh()
            penalty = 5 * (next_actions - expert_next).pow(2).mean(1, keepdim=True)
            target = (rewards + 0.99 * critic_target(th.cat([next_states, next_actions], 1)) - penalty).clamp(-500, 0)
        critic_loss = (critic(th.cat([states, actions], 1)) - target).pow(2).mean()
        critic_optimizer.zero_grad()
        critic_loss.backward(inputs=list(critic.parameters()))
        critic_optimizer.step()
        actions_pi = actor(states).tanh()
        actor_loss = -critic(th.cat([states, actions_pi], 1)).mean() + actions_pi.pow(2).mean()
        actor_loss = actor_loss + 5 * (actions_pi - expert).pow(2).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward(inputs=list(actor.parameters()))
        actor_optimizer.step()
        with th.no_grad():
            th._foreach_lerp_(targets, online, 0.005)

    for _ in range(20):
        step()
    started = time.process_time()
    for _ in range(steps):
        step()
    return (time.process_time() - started) / steps


def matmul_gflops(repeats: int = 500) -> float:
    left, right = th.randn(BATCH, WIDTH), th.randn(WIDTH, WIDTH)
    for _ in range(50):
        left @ right
    started = time.process_time()
    for _ in range(repeats):
        left @ right
    return 2 * BATCH * WIDTH * WIDTH * repeats / (time.process_time() - started) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    steps = [bare_step_time(args.steps) * 1e3 for _ in range(args.rounds)]
    flops = [matmul_gflops() for _ in range(args.rounds)]
    print(f"bare DEX-sized gradient step: {statistics.median(steps):.2f} ms (rounds: {', '.join(f'{s:.2f}' for s in steps)})")
    print(f"128x256x256 matrix product: {statistics.median(flops):.0f} GFLOP/s")


if __name__ == "__main__":
    main()
