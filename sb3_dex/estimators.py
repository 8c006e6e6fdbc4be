"""Expert-action estimators: ``π̂ᵉ(s)``, the expert's action at any state, including states no demo visited.

All estimators work on batches of normalised states (the networks' input space, see ``DEXPolicy.state``).
A support set ``(support_states, support_actions)`` of demonstration pairs is passed on every call: the kNN
estimator regresses over it, the BC estimator ignores it.
"""

from __future__ import annotations

import copy
from typing import Protocol, runtime_checkable

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_dex.common.training import optimize


@runtime_checkable
class ExpertEstimator(Protocol):
    """What DEX needs from an estimator of the expert's action.

    ``uses_support``: whether :meth:`estimate` reads the support set (if not, DEX samples no demo batch for it).
    Custom estimators are pickled with the model, so they must be picklable.
    """

    uses_support: bool

    def estimate(self, states: th.Tensor, support_states: th.Tensor, support_actions: th.Tensor) -> th.Tensor:
        """Estimated expert actions ``(B, action_dim)`` (in [-1, 1]) for ``states`` ``(B, state_dim)``."""
        ...


class KNNExpert:
    """k-nearest-neighbour locally weighted regression (the paper's Eq. 5).

    For a query state x, take the k support states nearest to x in Euclidean distance ``d_i``, weight them with an
    exponential kernel ``w_i = exp(-d_i / T) / Σ_j exp(-d_j / T)`` and return ``Σ_i w_i a_i``. The reference uses
    T = 1 on raw distances. Vectorised over the batch with ``cdist`` + ``topk``.

    :param k: number of neighbours (paper: 5)
    :param temperature: kernel temperature T
    """

    uses_support = True

    def __init__(self, k: int = 5, temperature: float = 1.0):
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        self.k = k
        self.temperature = temperature

    def estimate(self, states: th.Tensor, support_states: th.Tensor, support_actions: th.Tensor) -> th.Tensor:
        """Also over leading batch axes: ``states (..., B, D)`` against ``support_states (..., M, D)`` (broadcast)."""
        if self.k > support_states.shape[-2]:
            raise ValueError(f"k = {self.k} is larger than the support set ({support_states.shape[-2]} demo states)")
        distances = th.cdist(states, support_states)
        nearest, index = distances.topk(self.k, dim=-1, largest=False)
        weights = th.softmax(-nearest / self.temperature, dim=-1)
        leading = th.broadcast_shapes(index.shape[:-2], support_actions.shape[:-2])
        actions = support_actions.expand(*leading, *support_actions.shape[-2:])
        # the actions of the k nearest support states: (..., B, k, A)
        neighbours = th.take_along_dim(actions.unsqueeze(-3), index.expand(*leading, *index.shape[-2:]).unsqueeze(-1), dim=-2)
        return th.einsum("...bk,...bka->...ba", weights, neighbours)


class BCExpert(nn.Module):
    """A behaviour-cloned expert: an MLP (tanh output) regressing demo actions from demo states (DEX-BC).

    Trained before learning (``pretrain_steps`` minibatches) and, if ``online``, one step per DEX gradient step on the
    demo batch, so it follows the moving observation normaliser. Saved and restored with the model.

    With ``ema``, the estimate is a Polyak average of the trained network's weights (``average``): the trained
    network's skill as a policy swings from one checkpoint to the next (on BiPegTransfer-v0 0.3–0.8 between 9k and
    18k steps, where the average of rate 0.01 holds 0.7–1.0; ``docs/prodex.md``).

    :param state_dim: state size
    :param action_dim: action size
    :param net_arch: hidden layers
    :param learning_rate: Adam learning rate
    :param pretrain_steps: minibatch updates before learning starts
    :param online: keep training on the demo batch during learning
    :param ema: ``None``: the estimate is the trained network; a rate in (0, 1]: the estimate is the average of its
        weights, moved by this rate towards them after every step
    """

    uses_support = False

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        net_arch: list[int] | tuple[int, ...] = (256, 256, 256),
        learning_rate: float = 1e-3,
        pretrain_steps: int = 2000,
        online: bool = True,
        ema: float | None = None,
    ):
        super().__init__()
        if ema is not None and (isinstance(ema, bool) or not isinstance(ema, (int, float)) or not 0 < ema <= 1):
            raise ValueError(f"the BC estimator's ema must be None or a rate in (0, 1], got {ema!r}")
        self.pretrain_steps = pretrain_steps
        self.online = online
        self.ema = ema
        self.net = nn.Sequential(*create_mlp(state_dim, action_dim, list(net_arch), squash_output=True))
        self.optimizer = th.optim.Adam(self.net.parameters(), lr=learning_rate)
        self.average = copy.deepcopy(self.net).requires_grad_(False) if ema is not None else None

    @property
    def policy(self) -> nn.Sequential:
        """The network that gives the estimate: the trained one, or with ``ema`` its average."""
        return self.net if self.average is None else self.average

    def estimate(
        self, states: th.Tensor, support_states: th.Tensor | None = None, support_actions: th.Tensor | None = None
    ) -> th.Tensor:
        return self.policy(states)

    def train_step(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """One supervised step on ``(states, actions)``; returns the loss ``mean ‖π(s) - a‖² / dim_a`` (detached)."""
        loss = optimize(self.optimizer, action_distance(self.net(states), actions).mean())
        if self.average is not None and self.ema is not None:
            with th.no_grad():
                th._foreach_lerp_(list(self.average.parameters()), list(self.net.parameters()), self.ema)
        return loss


def action_distance(a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """``d(a, b) = ‖a - b‖² / dim_a`` per row (the paper's normalised action distance)."""
    return (a - b).pow(2).mean(dim=-1)
