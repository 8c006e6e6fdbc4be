"""Replay buffers that also hold expert demonstrations.

:class:`DemoHerReplayBuffer` (goal envs) and :class:`DemoReplayBuffer` (plain observation spaces) are drop-in
SB3 buffers with a second, separate *demonstration store* (a buffer of the same kind, one env column):

* ``sample()`` returns the agent batch. By default (``demo_in_replay=True``) the demonstrations also count as
  replay data, as in the DEX reference, whose replay buffer starts pre-filled with the demos: each batch element
  is drawn uniformly from agent and demo transitions together (and demos are never evicted), or, with
  ``demo_ratio=p``, is a demo transition with probability ``p`` however many agent transitions there are (RLPD's
  symmetric sampling: ``p = 0.5``). With ``demo_in_replay=False`` it is exactly the parent class's ``sample()``,
  which ``sample_agent()`` always is.
* ``sample_demos()`` draws a demo batch (HER-relabelled like agent data in the HER buffer) together with the
  *next* demo actions, for the critic-target guidance. Only transitions with a successor in their episode are
  drawn (the reference's ``her_seq`` sampler). With ``next_actions=False`` it draws from every demo transition
  (the reference's ``her`` sampler, used by DDPGBC, CoL, SQIL, AWAC and AMP).
* ``demo_transitions()`` returns the demos with their original goals, e.g. as a kNN support or a BC data set.
* ``sample_minibatches()`` / ``sample_agent_minibatches()`` / ``sample_demo_minibatches()`` draw every minibatch of
  one ``train()`` call in one go: minibatch ``i`` (rows ``[i·B, (i+1)·B)``) has exactly the distribution of one
  ``sample()`` / ``sample_agent()`` / ``sample_demos()`` call, but the index draws, HER relabelling and
  ``compute_reward`` run once for all of them. :func:`sample_minibatches` does the same for SB3's own buffers.

Observations are stored raw and normalised at sample time exactly like agent data (VecNormalize, if any).
The store is pickled with the buffer, so ``save_replay_buffer``/``load_replay_buffer`` keep the demos.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, NamedTuple, TypeVar, overload

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples, TensorDict
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.goal_selection_strategy import GoalSelectionStrategy
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_dex.demos import Demonstrations


class DemoSamples(NamedTuple):
    """A demo batch: the fields of SB3's replay samples plus ``next_actions`` (``a_{t+1}`` of the same episode)."""

    observations: TensorDict | th.Tensor
    actions: th.Tensor
    next_observations: TensorDict | th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    next_actions: th.Tensor
    discounts: th.Tensor | None = None


Samples = ReplayBufferSamples | DictReplayBufferSamples


#: a sample batch type; bound rather than constrained so that a batch typed ``Samples`` (either SB3 type, e.g. from
#: ``sample_agent``) can be passed, the batches' actual types agreeing at run time
AnySamples = TypeVar("AnySamples", bound=ReplayBufferSamples | DictReplayBufferSamples | DemoSamples)


def concat_samples(first: AnySamples, *others: AnySamples) -> AnySamples:
    """Concatenate SB3 sample batches of the same type along the batch axis."""
    fields: dict[str, Any] = {}
    for name, a in first._asdict().items():
        rest = [getattr(other, name) for other in others]
        if a is None or any(b is None for b in rest):
            fields[name] = None
        elif isinstance(a, dict):
            fields[name] = {key: th.cat([a[key], *(b[key] for b in rest)]) for key in a}
        else:
            fields[name] = th.cat([a, *rest])
    return type(first)(**fields)


def take_rows(samples: AnySamples, rows: th.Tensor | slice) -> AnySamples:
    """The rows ``rows`` (an index tensor or a slice) of every field of a sample batch."""
    fields: dict[str, Any] = {}
    for name, value in samples._asdict().items():
        if value is None:
            fields[name] = None
        elif isinstance(value, dict):
            fields[name] = {key: tensor[rows] for key, tensor in value.items()}
        else:
            fields[name] = value[rows]
    return type(samples)(**fields)


def minibatch_rows(stacked: Any, n_batches: int, index: int) -> Any:
    """Minibatch ``index`` of ``n_batches`` stacked along the rows (a sample batch or a tensor): its ``index``-th slice."""
    rows = len(stacked.actions if hasattr(stacked, "actions") else stacked) // n_batches
    piece = slice(index * rows, (index + 1) * rows)
    return take_rows(stacked, piece) if hasattr(stacked, "actions") else stacked[piece]


class Part(NamedTuple):
    """One part of a set of minibatches: rows drawn iid from one source (``rows``: their flat buffer indices), and how
    many of them each minibatch holds."""

    samples: Any
    counts: np.ndarray
    rows: np.ndarray


def assemble_minibatches(parts: list[Part], batch_size: int) -> Any:
    """Lay out parts as ``len(counts)`` minibatches of ``batch_size`` rows, one after the other.

    Minibatch ``i`` holds ``counts[i]`` rows of each part, the parts in the given order, as SB3's samplers concatenate
    them (e.g. real then virtual HER transitions). The rows of a part are iid, so which of them go to which
    minibatch does not matter; they are taken in order.
    """
    parts = [part for part in parts if part.counts.sum() > 0]
    counts = np.stack([part.counts for part in parts], axis=1)
    offsets = np.cumsum(counts, axis=1) - counts
    destinations = []
    for j, part_counts in enumerate(part.counts for part in parts):
        batch = np.repeat(np.arange(len(counts)), part_counts)
        within = np.arange(part_counts.sum()) - np.repeat(np.cumsum(part_counts) - part_counts, part_counts)
        destinations.append(batch * batch_size + offsets[batch, j] + within)
    order = np.argsort(np.concatenate(destinations), kind="stable")
    stacked = concat_samples(*(part.samples for part in parts))
    return take_rows(stacked, th.as_tensor(order, device=stacked.actions.device))


def her_parts(buffer: HerReplayBuffer, valid: np.ndarray, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
    """Real and virtual parts of HER minibatches of ``counts[i]`` rows each, drawn uniformly from the flat ``valid``
    indices of ``(buffer_size, n_envs)`` (SB3's ``HerReplayBuffer.sample``: the first ``int(her_ratio·n)`` rows of a
    minibatch relabelled, real rows first in the output)."""
    n_virtual = np.floor(buffer.her_ratio * counts).astype(np.int64)
    n_real = counts - n_virtual
    parts = []
    for part_counts, get_samples in ((n_real, buffer._get_real_samples), (n_virtual, buffer._get_virtual_samples)):
        if part_counts.sum():
            rows = np.random.choice(valid, size=int(part_counts.sum()))
            batch_index, env_index = np.unravel_index(rows, buffer.ep_length.shape)
            parts.append(Part(get_samples(batch_index, env_index, env), part_counts, rows))
    return parts


def sample_minibatches(buffer: ReplayBuffer, n_batches: int, batch_size: int, env: VecNormalize | None = None) -> Samples:
    """``n_batches`` minibatches of ``batch_size`` rows drawn in one go, as one batch of ``n_batches · batch_size`` rows.

    Rows ``[i·B, (i+1)·B)`` have the distribution of one ``buffer.sample(batch_size)``: for SB3's plain buffers that is
    ``n_batches · B`` iid rows; for its HER buffer the real/virtual split of each minibatch is kept. The demo buffers of
    this module also mix in their demonstrations per minibatch (:meth:`DemoHerReplayBuffer.sample_minibatches`).

    :param buffer: the replay buffer
    :param n_batches: number of minibatches
    :param batch_size: rows per minibatch
    :param env: VecNormalize whose statistics normalise the batch, if any
    """
    if isinstance(buffer, _DemoStoreMixin):
        return buffer.sample_minibatches(n_batches, batch_size, env)
    if isinstance(buffer, HerReplayBuffer):
        valid = _valid_her_rows(buffer)
        return assemble_minibatches(her_parts(buffer, valid, np.full(n_batches, batch_size), env), batch_size)
    return buffer.sample(n_batches * batch_size, env)


def _valid_her_rows(buffer: HerReplayBuffer) -> np.ndarray:
    valid = np.flatnonzero(buffer.ep_length > 0)
    if len(valid) == 0:
        raise RuntimeError(
            "Unable to sample before the end of the first episode. We recommend choosing a value "
            "for learning_starts that is greater than the maximum number of timesteps in the environment."
        )
    return valid


class _DemoStoreMixin:
    """The demonstration store shared by both buffers; ``_make_store`` and ``_sample_store`` differ per kind."""

    demo_store: ReplayBuffer | None
    demo_in_replay: bool
    demo_ratio: float | None
    #: an agent-only batch (what ``sample()`` returns with ``demo_in_replay=False``), defined by each buffer
    sample_agent: Callable[[int, VecNormalize | None], Samples]
    _demo_next_index: np.ndarray
    _demo_candidates: np.ndarray
    _device: th.device

    @property
    def device(self) -> th.device:
        return self._device

    @device.setter
    def device(self, value: th.device | str) -> None:
        # `load_replay_buffer` resets the outer buffer's device only: keep the store on the same one
        self._device = th.device(value)
        store = self.__dict__.get("demo_store")
        if store is not None:
            store.device = self._device

    @property
    def n_demo_transitions(self) -> int:
        return 0 if self.demo_store is None else self.demo_store.size()

    def add_demonstrations(
        self, demos: Demonstrations, scale_action: Callable[[np.ndarray], np.ndarray] | None = None
    ) -> None:
        """Replace the demonstration store with ``demos``.

        :param demos: the episodes (their observation layout must match the buffer's space)
        :param scale_action: maps env-unit actions to the [-1, 1] actions stored in buffers (``policy.scale_action``)
        """
        # one spare row: SB3's HER bookkeeping loses an episode that ends exactly where a full buffer wraps around
        store = self._make_store(demos.n_transitions + 1)
        next_index = np.full(demos.n_transitions, -1, dtype=np.int64)
        pos = 0
        for episode in demos:
            actions = episode.actions if scale_action is None else scale_action(episode.actions)
            for t in range(len(episode)):
                last = t == len(episode) - 1
                # a demo that was cut by a time limit bootstraps like an infinite-horizon episode
                infos = [{"TimeLimit.truncated": bool(last and not episode.terminations[t])}]
                store.add(  # type: ignore[call-arg]
                    _row(episode.observations, t),
                    _row(episode.observations, t + 1),
                    actions[t][None].astype(np.float32),
                    np.array([episode.rewards[t]], dtype=np.float32),
                    np.array([last or episode.terminations[t]]),
                    infos,
                )
                if not last:
                    next_index[pos] = pos + 1
                pos += 1
        self.demo_store = store
        self._demo_next_index = next_index
        self._demo_candidates = np.flatnonzero(next_index >= 0)

    @overload
    def sample_demos(
        self, batch_size: int, env: VecNormalize | None = None, next_actions: Literal[True] = True
    ) -> DemoSamples: ...

    @overload
    def sample_demos(self, batch_size: int, env: VecNormalize | None, next_actions: Literal[False]) -> Samples: ...

    @overload
    def sample_demos(self, batch_size: int, *, next_actions: Literal[False]) -> Samples: ...

    def sample_demos(
        self, batch_size: int, env: VecNormalize | None = None, next_actions: bool = True
    ) -> DemoSamples | Samples:
        """A demo batch, HER-relabelled like agent data in the HER buffer.

        :param batch_size: number of transitions
        :param env: VecNormalize whose statistics normalise the batch, if any
        :param next_actions: draw transitions that have a successor in their episode and return
            :class:`DemoSamples` with their next actions (the reference's ``her_seq`` sampler, for DEX); if False,
            draw from every demo transition and return SB3's samples type (the reference's ``her`` sampler)
        """
        self._check_demos()
        if not next_actions:
            index = np.random.randint(0, self.n_demo_transitions, size=batch_size)
            return self._sample_store(index, env, relabel=True)[0]
        self._check_next_actions()
        index = np.random.choice(self._demo_candidates, size=batch_size, replace=True)
        return self._with_next_actions(*self._sample_store(index, env, relabel=True))

    @overload
    def demo_transitions(self, env: VecNormalize | None = None, next_actions: Literal[True] = True) -> DemoSamples: ...

    @overload
    def demo_transitions(self, env: VecNormalize | None, next_actions: Literal[False]) -> Samples: ...

    @overload
    def demo_transitions(self, *, next_actions: Literal[False]) -> Samples: ...

    def demo_transitions(self, env: VecNormalize | None = None, next_actions: bool = True) -> DemoSamples | Samples:
        """The demo transitions with their original goals (a full kNN support or a supervised data set).

        :param env: VecNormalize whose statistics normalise them, if any
        :param next_actions: every transition that has a successor, as :class:`DemoSamples` with next actions; if
            False, every transition (also the last of each episode), as SB3's samples type
        """
        self._check_demos()
        if not next_actions:
            return self._sample_store(np.arange(self.n_demo_transitions), env, relabel=False)[0]
        return self._with_next_actions(*self._sample_store(self._demo_candidates, env, relabel=False))

    def _check_demos(self) -> None:
        if self.demo_store is None:
            raise RuntimeError("the buffer holds no demonstrations: call add_demonstrations() first")

    def _check_next_actions(self) -> None:
        if len(self._demo_candidates) == 0:
            raise RuntimeError("every demonstration episode has a single step: no transition has a next action")

    def _demo_share(self) -> float:
        """The probability that a replay row is a demo transition: ``demo_ratio`` if set, else demos and stored agent
        transitions alike (the open episodes, not yet sampleable, are a negligible part of the proportion)."""
        n_agent = self.size() * self.n_envs  # type: ignore[attr-defined]
        # buffers pickled before ``demo_ratio`` existed have no such attribute
        ratio = getattr(self, "demo_ratio", None)
        if ratio is not None and n_agent > 0:
            return ratio
        return self.n_demo_transitions / (self.n_demo_transitions + n_agent)

    def _set_demo_sampling(self, demo_in_replay: bool, demo_ratio: float | None) -> None:
        if demo_ratio is not None and not (0.0 <= demo_ratio <= 1.0):
            raise ValueError(f"demo_ratio must be None or a probability in [0, 1], got {demo_ratio!r}")
        if demo_ratio is not None and not demo_in_replay:
            raise ValueError("demo_ratio sets the share of demos in replay batches: it needs demo_in_replay=True")
        self.demo_in_replay = demo_in_replay
        self.demo_ratio = None if demo_ratio is None else float(demo_ratio)

    def _with_next_actions(self, samples: Samples, order: np.ndarray) -> DemoSamples:
        assert self.demo_store is not None
        next_actions = self.demo_store.to_torch(self.demo_store.actions[self._demo_next_index[order], 0])
        return DemoSamples(**samples._asdict(), next_actions=next_actions)

    def _mixed_sample(self, batch_size: int, env: VecNormalize | None) -> Samples:
        """Draw each element uniformly from agent and demo transitions together."""
        if not self.demo_in_replay or self.demo_store is None:
            return self.sample_agent(batch_size, env)
        from_demos = int(np.random.binomial(batch_size, self._demo_share()))
        if from_demos == 0:
            return self.sample_agent(batch_size, env)
        demo_part = self.demo_store.sample(from_demos, env=env)  # type: ignore[call-arg]
        if from_demos == batch_size:
            return demo_part
        return concat_samples(self.sample_agent(batch_size - from_demos, env), demo_part)

    def sample_minibatches(self, n_batches: int, batch_size: int, env: VecNormalize | None = None) -> Samples:
        """``n_batches`` replay minibatches drawn in one go (see :func:`sample_minibatches`): minibatch ``i`` is
        distributed as one ``sample(batch_size)``, demonstrations mixed in as there."""
        n_demo = np.zeros(n_batches, dtype=np.int64)
        if self.demo_in_replay and self.demo_store is not None:
            n_demo = np.random.binomial(batch_size, self._demo_share(), size=n_batches)
        parts = self._agent_parts(batch_size - n_demo, env)
        if n_demo.sum():
            parts += self._store_parts(np.arange(self.n_demo_transitions), n_demo, env)
        return assemble_minibatches(parts, batch_size)

    def sample_agent_minibatches(self, n_batches: int, batch_size: int, env: VecNormalize | None = None) -> Samples:
        """``n_batches`` minibatches of agent transitions only, drawn in one go: minibatch ``i`` is distributed as one
        ``sample_agent(batch_size)``."""
        return assemble_minibatches(self._agent_parts(np.full(n_batches, batch_size), env), batch_size)

    def sample_demo_minibatches(
        self, n_batches: int, batch_size: int, env: VecNormalize | None = None, next_actions: bool = True
    ) -> Any:
        """``n_batches`` demo minibatches drawn in one go: minibatch ``i`` (rows ``[i·B, (i+1)·B)``) is distributed as
        one ``sample_demos(batch_size, env, next_actions)``."""
        self._check_demos()
        if next_actions:
            self._check_next_actions()
        pool = self._demo_candidates if next_actions else np.arange(self.n_demo_transitions)
        parts = self._store_parts(pool, np.full(n_batches, batch_size), env)
        if next_actions:
            parts = [part._replace(samples=self._with_next_actions(part.samples, part.rows)) for part in parts]
        return assemble_minibatches(parts, batch_size)

    def _agent_parts(self, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        """Parts of minibatches with ``counts[i]`` agent rows each, drawn as ``sample_agent`` draws them."""
        raise NotImplementedError

    def _store_parts(self, pool: np.ndarray, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        """Parts of minibatches with ``counts[i]`` demo rows each, drawn uniformly from the store rows ``pool`` (and
        HER-relabelled like ``sample_demos``)."""
        raise NotImplementedError

    def _make_store(self, size: int) -> ReplayBuffer:
        raise NotImplementedError

    def _sample_store(self, index: np.ndarray, env: VecNormalize | None, relabel: bool) -> tuple[Samples, np.ndarray]:
        """Samples of the store rows ``index`` (HER-relabelled if ``relabel``) and the row of each sample, in order."""
        raise NotImplementedError


class DemoHerReplayBuffer(_DemoStoreMixin, HerReplayBuffer):
    """SB3's :class:`HerReplayBuffer` plus a HER-relabelled demonstration store.

    :param buffer_size: max number of agent transitions
    :param observation_space: goal-dict observation space
    :param action_space: action space
    :param env: the training env (HER computes relabelled rewards with its ``compute_reward``)
    :param device: PyTorch device
    :param n_envs: number of parallel envs
    :param optimize_memory_usage: not supported by HER (kept for the signature)
    :param handle_timeout_termination: treat time-limit truncation as non-terminal
    :param n_sampled_goal: virtual transitions per real one for agent data (4 ⇒ relabel probability 0.8)
    :param goal_selection_strategy: ``"future"``, ``"final"`` or ``"episode"`` for agent data
    :param copy_info_dict: pass stored infos to ``compute_reward``
    :param demo_n_sampled_goal: as ``n_sampled_goal``, for demo batches (default: the same)
    :param demo_goal_selection_strategy: as ``goal_selection_strategy``, for demo batches (default: the same)
    :param demo_in_replay: demos also count as replay data in ``sample()`` (the reference pre-fills its buffer)
    :param demo_ratio: the share of demo transitions in replay batches (``None``: their share of all stored
        transitions, as in the reference; ``0.5``: symmetric sampling)
    """

    demo_store: HerReplayBuffer | None

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        env: VecEnv,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_sampled_goal: int = 4,
        goal_selection_strategy: GoalSelectionStrategy | str = "future",
        copy_info_dict: bool = False,
        demo_n_sampled_goal: int | None = None,
        demo_goal_selection_strategy: GoalSelectionStrategy | str | None = None,
        demo_in_replay: bool = True,
        demo_ratio: float | None = None,
    ):
        check_goal_space(observation_space)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            env,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
            n_sampled_goal=n_sampled_goal,
            goal_selection_strategy=goal_selection_strategy,
            copy_info_dict=copy_info_dict,
        )
        self.demo_n_sampled_goal = n_sampled_goal if demo_n_sampled_goal is None else demo_n_sampled_goal
        self.demo_goal_selection_strategy = (
            self.goal_selection_strategy if demo_goal_selection_strategy is None else demo_goal_selection_strategy
        )
        self._set_demo_sampling(demo_in_replay, demo_ratio)
        self.demo_store = None
        self._demo_next_index = self._demo_candidates = np.zeros(0, dtype=np.int64)
        self._valid_index: np.ndarray | None = None

    def set_env(self, env: VecEnv) -> None:
        super().set_env(env)
        if self.demo_store is not None:
            self.demo_store.set_env(env)

    def add(self, *args: Any, **kwargs: Any) -> None:  # type: ignore[override]
        super().add(*args, **kwargs)
        self._valid_index = None

    def truncate_last_trajectory(self) -> None:
        super().truncate_last_trajectory()
        self._valid_index = None

    def __getstate__(self) -> dict[str, Any]:
        # the cached indices are derived from ep_length: rebuilt on the first sample, not saved with the buffer
        state = super().__getstate__()
        state["_valid_index"] = None
        return state

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:  # type: ignore[override]
        return self._mixed_sample(batch_size, env)  # type: ignore[return-value]

    def sample_agent(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:
        """SB3's HER sampling (same draws, same batch), but the indices of finished episodes are cached between
        ``add`` calls: SB3 rescans the whole ``(buffer_size, n_envs)`` array for every batch, which costs more than
        the rest of the sampling with a 1e6 buffer and 40 batches per episode."""
        if self._valid_index is None:
            self._valid_index = np.flatnonzero(self.ep_length > 0)
        if len(self._valid_index) == 0:
            raise RuntimeError(
                "Unable to sample before the end of the first episode. We recommend choosing a value "
                "for learning_starts that is greater than the maximum number of timesteps in the environment."
            )
        sampled = np.random.choice(self._valid_index, size=batch_size, replace=True)
        batch_index, env_index = np.unravel_index(sampled, self.ep_length.shape)
        n_virtual = int(self.her_ratio * batch_size)
        real = self._get_real_samples(batch_index[n_virtual:], env_index[n_virtual:], env)
        virtual = self._get_virtual_samples(batch_index[:n_virtual], env_index[:n_virtual], env)
        return concat_samples(real, virtual)  # type: ignore[return-value]

    def _agent_parts(self, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        if self._valid_index is None:
            self._valid_index = _valid_her_rows(self)
        return her_parts(self, self._valid_index, counts, env)

    def _store_parts(self, pool: np.ndarray, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        assert self.demo_store is not None
        return her_parts(self.demo_store, pool, counts, env)

    def _make_store(self, size: int) -> HerReplayBuffer:
        return HerReplayBuffer(
            size,
            self.observation_space,  # type: ignore[arg-type]
            self.action_space,
            env=self.env,  # type: ignore[arg-type]
            device=self.device,
            n_envs=1,
            handle_timeout_termination=self.handle_timeout_termination,
            n_sampled_goal=self.demo_n_sampled_goal,
            goal_selection_strategy=self.demo_goal_selection_strategy,
            copy_info_dict=self.copy_info_dict,
        )

    def _sample_store(self, index: np.ndarray, env: VecNormalize | None, relabel: bool) -> tuple[Samples, np.ndarray]:
        store = self.demo_store
        assert store is not None
        if not relabel:
            return store._get_real_samples(index, np.zeros_like(index), env), index
        n_virtual = int(store.her_ratio * len(index))
        virtual, real = index[:n_virtual], index[n_virtual:]
        zeros = np.zeros_like
        real_data = store._get_real_samples(real, zeros(real), env)
        virtual_data = store._get_virtual_samples(virtual, zeros(virtual), env)
        return concat_samples(real_data, virtual_data), np.concatenate((real, virtual))


class DemoReplayBuffer(_DemoStoreMixin, ReplayBuffer):
    """SB3's :class:`ReplayBuffer` plus a demonstration store, for plain (non-goal) observation spaces.

    :param buffer_size: max number of agent transitions
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel envs
    :param optimize_memory_usage: SB3's memory-efficient variant
    :param handle_timeout_termination: treat time-limit truncation as non-terminal
    :param demo_in_replay: demos also count as replay data in ``sample()``
    :param demo_ratio: the share of demo transitions in replay batches (``None``: their share of all stored
        transitions, as in the reference; ``0.5``: symmetric sampling)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        demo_in_replay: bool = True,
        demo_ratio: float | None = None,
    ):
        if isinstance(observation_space, spaces.Dict):
            raise ValueError("DemoReplayBuffer is for array observations; use DemoHerReplayBuffer for goal-dict observations")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        self._set_demo_sampling(demo_in_replay, demo_ratio)
        self.demo_store = None
        self._demo_next_index = self._demo_candidates = np.zeros(0, dtype=np.int64)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        return self._mixed_sample(batch_size, env)  # type: ignore[return-value]

    def sample_agent(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        return ReplayBuffer.sample(self, batch_size, env)

    def _agent_parts(self, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        return [Part(ReplayBuffer.sample(self, int(counts.sum()), env), counts, np.zeros(0, dtype=np.int64))]

    def _store_parts(self, pool: np.ndarray, counts: np.ndarray, env: VecNormalize | None) -> list[Part]:
        assert self.demo_store is not None
        rows = np.random.choice(pool, size=int(counts.sum()))
        return [Part(self.demo_store._get_samples(rows, env), counts, rows)]

    def _make_store(self, size: int) -> ReplayBuffer:
        return ReplayBuffer(
            size,
            self.observation_space,
            self.action_space,
            device=self.device,
            n_envs=1,
            handle_timeout_termination=self.handle_timeout_termination,
        )

    def _sample_store(self, index: np.ndarray, env: VecNormalize | None, relabel: bool) -> tuple[Samples, np.ndarray]:
        assert self.demo_store is not None
        return self.demo_store._get_samples(index, env), index


def check_goal_space(observation_space: spaces.Space) -> None:
    """Raise a clear error unless ``observation_space`` is a goal dict (observation, achieved_goal, desired_goal)."""
    required = {"observation", "achieved_goal", "desired_goal"}
    if not isinstance(observation_space, spaces.Dict) or not required <= set(observation_space.spaces):
        raise ValueError(
            "a HER buffer needs a goal-conditioned env with Dict observations holding 'observation', 'achieved_goal' and "
            f"'desired_goal' (and a compute_reward method); this env's observation space is {observation_space}. "
            "For plain observation spaces use DemoReplayBuffer (DEX picks it automatically when replay_buffer_class=None)."
        )


def _row(observations: np.ndarray | dict[str, np.ndarray], t: int) -> Any:
    if isinstance(observations, dict):
        return {key: value[t][None] for key, value in observations.items()}
    return observations[t][None]


__all__ = [
    "DemoHerReplayBuffer",
    "DemoReplayBuffer",
    "DemoSamples",
    "check_goal_space",
    "concat_samples",
    "sample_minibatches",
    "take_rows",
]
