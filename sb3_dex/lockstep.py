"""Lockstep training: K independent runs of one DDPG-family method, stepped together in one process.

A research result is a distribution over seeds; :class:`Lockstep` trains the runs of one method on one task as a
group. Each run is an ordinary model (own env, replay buffer, demonstrations, normaliser, networks, optimiser state,
logger and callbacks) and has its own random streams: the group switches Python's, NumPy's and torch's global
generators to a run's streams whenever it works for that run, so a run draws exactly what it would draw alone.

At each iteration every run collects its rollout (``train_freq`` env steps) and draws the minibatches of its
``train()`` call; then the gradient steps of all runs are taken, in one of two ways:

* ``vectorize=True``: the runs' weights and Adam states are stacked along a leading run axis and every gradient
  step is one batched computation: the method's own loss code (:meth:`DDPGFamily._critic_loss`, the method's
  hooks, :meth:`DDPGFamily._guided_actor_loss`) under ``torch.func.vmap`` over that axis, the sum of the runs'
  losses differentiated once (a run's loss depends only on its own slice, so no gradient flows between runs), one
  fused Adam step and one Polyak update for all runs. Results equal those of single runs to float rounding (batched
  matrix products round differently). This is what lets small networks fill a GPU.
* ``vectorize=False``: each run's own ``train()``, one run after the other. Results equal single runs bit for bit.
  On a CPU core this is as fast: a DDPG step is already bound by its matrix products there (see docs/benchmark.md).

``vectorize="auto"`` vectorises on CUDA when every run's step can be (see :meth:`DDPGFamily._plain_step`).

Example::

    from sb3_dex import lockstep

    models = lockstep.train("dex", "NeedlePick-v0", seeds=[0, 1, 2, 3, 4], total_timesteps=100_000)
    models[3].save("dex_seed3")  # an ordinary DEX model: DEX.load("dex_seed3") works
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import MaybeCallback, TrainFreq
from torch import nn
from torch.func import functional_call, vmap
from torch.utils._foreach_utils import _get_fused_kernels_supported_devices

from sb3_dex.baselines import make_model
from sb3_dex.common.checks import check_int
from sb3_dex.common.ddpg_family import DDPGFamily, Minibatch
from sb3_dex.common.training import TrainLog, optimize

Vectorize = bool | Literal["auto"]
#: settings every run of a group must share, so that its iterations and gradient steps line up
SCHEDULE = ("train_freq", "gradient_steps", "batch_size", "learning_starts", "n_envs", "policy_delay", "update_loop")
#: settings the loss code reads from the model, which a vectorised step takes from the first run for all
LOSS_SETTINGS = ("gamma", "tau", "target_policy_noise", "target_noise_clip", "action_l2", "guidance")
_MINIBATCH_FIELDS = ("replay", "demo", "expert", "expert_next", "alpha")


class RandomStreams:
    """The global random generators' states of one run (Python, NumPy, torch, and CUDA's when it is used)."""

    def __init__(self, cuda: bool) -> None:
        self.cuda = cuda and th.cuda.is_available()
        self.state = self._read()

    def _read(self) -> tuple[Any, ...]:
        cuda_state = th.cuda.get_rng_state() if self.cuda else None
        return random.getstate(), np.random.get_state(), th.get_rng_state(), cuda_state

    def _write(self, state: tuple[Any, ...]) -> None:
        random.setstate(state[0])
        np.random.set_state(state[1])
        th.set_rng_state(state[2])
        if self.cuda:
            th.cuda.set_rng_state(state[3])

    @classmethod
    def seeded(cls, seed: int, cuda: bool) -> RandomStreams:
        outer = cls(cuda)
        random.seed(seed)
        np.random.seed(seed)
        th.manual_seed(seed)
        streams = cls(cuda)
        outer._write(outer.state)
        return streams

    @contextmanager
    def active(self) -> Iterator[None]:
        """Run the body on these streams (and keep where it left them); the outer streams are restored after."""
        outer = self._read()
        self._write(self.state)
        try:
            yield
        finally:
            self.state = self._read()
            self._write(outer)


class _Caller(nn.Module):
    """Calls a function with the policy's parameters swapped (``torch.func.functional_call`` calls a module)."""

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, function: Callable[[], Any]) -> Any:
        return function()


@dataclass
class _Stacked:
    """The parameters of one network of every run, stacked along a leading run axis (and for an online network,
    the Adam that updates them)."""

    network: str
    names: list[str]
    online: list[th.Tensor]
    optimizer: th.optim.Optimizer | None = None


class Lockstep:
    """K runs of one DDPG-family method (DEX and its variants, DDPG/TD3 + HER, DDPGBC), trained in lockstep.

    The runs must share the settings that decide when they collect and update (``train_freq``, ``gradient_steps``,
    ``batch_size``, ``learning_starts``, ``n_envs``, ``policy_delay``); they may differ in anything else (seed, demos,
    ``k``, and, also when vectorised, ``alpha``). A vectorised group also needs the same networks, optimiser
    settings and the loss settings in :data:`LOSS_SETTINGS`.

    :param models: the runs, each with its own env (not trained together before unless resumed as a group)
    :param vectorize: ``True``: batched gradient steps (see the module docstring); ``False``: each run's own
        ``train()``; ``"auto"``: batched on CUDA when possible
    :param streams: each run's random streams (as :meth:`build` captures them); default: seeded from each model's
        ``seed``
    """

    def __init__(
        self, models: Sequence[DDPGFamily], vectorize: Vectorize = "auto", streams: Sequence[RandomStreams] | None = None
    ) -> None:
        self.models = list(models)
        _check_group(self.models)
        if vectorize not in (True, False, "auto"):
            raise ValueError(f"vectorize must be True, False or 'auto', got {vectorize!r}")
        cuda = self.models[0].device.type == "cuda"
        if streams is None:
            for index, model in enumerate(self.models):
                if model.seed is None:
                    raise ValueError(f"run {index} has no seed: every run of a lockstep group needs its own")
            streams = [RandomStreams.seeded(int(model.seed), cuda) for model in self.models]  # type: ignore[arg-type]
        if len(streams) != len(self.models):
            raise ValueError(f"{len(streams)} random streams for {len(self.models)} runs")
        self.streams = list(streams)
        problem = _vectorize_problem(self.models)
        if vectorize is True and problem:
            raise ValueError(f"this group cannot be vectorised: {problem}")
        self.vectorize = bool(vectorize is True or (vectorize == "auto" and cuda and not problem))

    @classmethod
    def build(
        cls, make_model: Callable[[int, int], DDPGFamily], seeds: Sequence[int], vectorize: Vectorize = "auto"
    ) -> Lockstep:
        """A group of ``make_model(index, seed)`` for each seed, each run keeping the random streams its
        construction left (so that each run draws exactly what the same model trained alone would)."""
        models, streams = [], []
        for index, seed in enumerate(seeds):
            model = make_model(index, seed)
            models.append(model)
            streams.append(RandomStreams(model.device.type == "cuda"))
        return cls(models, vectorize=vectorize, streams=streams)

    # ---------------------------------------------------------------------------------------------- learn
    def learn(
        self,
        total_timesteps: int,
        callbacks: Sequence[MaybeCallback] | None = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> Lockstep:
        """SB3's ``learn()`` for every run at once: rollouts run by run, then the gradient steps of all runs.

        :param total_timesteps: env steps of each run
        :param callbacks: one callback (or None) per run
        :param log_interval: episodes between log outputs of each run
        :param tb_log_name: tensorboard run name of each run (default: the algorithm's, with ``_run<i>``)
        :param reset_num_timesteps: start each run's step count at 0 (False: continue, e.g. after loading)
        :param progress_bar: a progress bar per run
        """
        check_int("total_timesteps", total_timesteps, minimum=1)
        callbacks = [None] * len(self.models) if callbacks is None else list(callbacks)
        if len(callbacks) != len(self.models):
            raise ValueError(f"{len(callbacks)} callbacks for {len(self.models)} runs: pass one per run (or None)")
        ends, hooks = [], []
        for index, (model, callback, streams) in enumerate(zip(self.models, callbacks, self.streams, strict=True)):
            name = tb_log_name or f"{type(model).__name__}_run{index}"
            with streams.active():
                end, hook = model._setup_learn(total_timesteps, callback, reset_num_timesteps, name, progress_bar)
                hook.on_training_start(locals(), globals())
            ends.append(end)
            hooks.append(hook)
        active = [index for index, model in enumerate(self.models) if model.num_timesteps < ends[index]]
        while active:
            ready: list[tuple[int, int]] = []
            for index in active:
                model = self.models[index]
                assert isinstance(model.train_freq, TrainFreq) and model.replay_buffer is not None
                with self.streams[index].active():
                    rollout = model.collect_rollouts(
                        model.env,  # type: ignore[arg-type]
                        train_freq=model.train_freq,
                        action_noise=model.action_noise,
                        callback=hooks[index],
                        learning_starts=model.learning_starts,
                        replay_buffer=model.replay_buffer,
                        log_interval=log_interval,
                    )
                if not rollout.continue_training:
                    ends[index] = model.num_timesteps
                elif model.num_timesteps > max(model.learning_starts, 0):
                    steps = model.gradient_steps if model.gradient_steps >= 0 else rollout.episode_timesteps
                    if steps > 0:
                        ready.append((index, steps))
            self._train(ready)
            active = [index for index in active if self.models[index].num_timesteps < ends[index]]
        for hook in hooks:
            hook.on_training_end()
        return self

    # ---------------------------------------------------------------------------------------------- train
    def _train(self, ready: list[tuple[int, int]]) -> None:
        if not self.vectorize:
            for index, steps in ready:
                model = self.models[index]
                with self.streams[index].active():
                    model.train(gradient_steps=steps, batch_size=model.batch_size)
            return
        # runs that a callback stopped early drop out; the others go on together
        for steps in sorted({steps for _, steps in ready}):
            self._train_vectorised([index for index, count in ready if count == steps], steps)

    def _train_vectorised(self, runs: list[int], gradient_steps: int) -> None:
        """The gradient steps of ``runs`` as batched computations, each run's step that of ``DDPGFamily.train``."""
        models = [self.models[index] for index in runs]
        first = models[0]
        clips, drawn = [], []
        for index, model in zip(runs, models, strict=True):
            with self.streams[index].active():
                clips.append(model._prepare_train())
                drawn.append(model._draw_minibatches(gradient_steps, model.batch_size))
        if len(set(clips)) != 1:
            raise ValueError(f"the runs' critic target clips differ ({clips}); a vectorised group needs one")
        template, steps = _stack_minibatches(drawn, first.device)
        actor, critic = _gather(models, "actor"), _gather(models, "critic")
        actor_target, critic_target = _gather_targets(models, "actor"), _gather_targets(models, "critic")
        stacks = [actor, critic, actor_target, critic_target]
        params = {name: tensor for stack in stacks for name, tensor in zip(stack.names, stack.online, strict=True)}
        values: dict[str, list[th.Tensor]] = {}
        clip = clips[0]
        caller = _Caller(first.policy)

        def per_run(loss: Callable[[Minibatch, TrainLog], th.Tensor]) -> Callable[..., tuple[th.Tensor, Any]]:
            """``loss`` of the first run's code on each run's parameters and minibatch, with what it logged."""

            def run_loss(run_params: dict[str, th.Tensor], tensors: dict[str, th.Tensor]) -> tuple[th.Tensor, Any]:
                batch, log = _rebuild(template, tensors), TrainLog()
                return functional_call(caller, run_params, (lambda: loss(batch, log),)), _logged(log)

            return vmap(run_loss, randomness="different")

        critic_losses = per_run(
            lambda batch, log: first._critic_loss(
                batch.replay, clip, log, first._target_term(batch), first._target_proposal(batch)
            )
        )
        actor_losses = per_run(lambda batch, log: first._guided_actor_loss(batch.replay, first._actor_term(batch, log)))
        for tensors in steps:
            for model in models:
                model._n_updates += 1
            losses, logged = critic_losses(params, tensors)
            optimize(critic.optimizer, losses.sum())  # type: ignore[arg-type]
            _keep(values, {"critic_loss": losses.detach(), **logged})
            if first._n_updates % first.policy_delay == 0:
                losses, logged = actor_losses(params, tensors)
                optimize(actor.optimizer, losses.sum())  # type: ignore[arg-type]
                _keep(values, {"actor_loss": losses.detach(), **logged})
                with th.no_grad():
                    th._foreach_lerp_(
                        [*actor_target.online, *critic_target.online], [*actor.online, *critic.online], first.tau
                    )
        _scatter(models, stacks)
        for run, model in enumerate(models):
            log = TrainLog()
            for key, stacked in values.items():
                target = log.summaries if key.startswith("summary:") else log.values
                target[key.removeprefix("summary:")].append(th.stack(stacked)[:, run].flatten())
            model._record_train(log)


def train(
    algo: str,
    env: str | Callable[[], Any],
    seeds: Sequence[int],
    total_timesteps: int,
    hyperparameters: Mapping[str, Sequence[Any]] | None = None,
    vectorize: Vectorize = "auto",
    callbacks: Sequence[MaybeCallback] | None = None,
    **kwargs: Any,
) -> list[BaseAlgorithm]:
    """Train one run of method ``algo`` per seed on ``env``, in lockstep; return the trained models.

    :param algo: a method of :func:`sb3_dex.baselines.make_model` in the DDPG family (``"dex"``, ``"dex_ra"``,
        ``"ddpgbc"``, ``"td3_norm"``, ...)
    :param env: a gymnasium id, or a function that makes a fresh env (each run gets its own)
    :param seeds: one seed per run
    :param total_timesteps: env steps of each run
    :param hyperparameters: constructor arguments that differ between the runs, one value per seed (e.g.
        ``{"alpha": [1, 5, 10]}``)
    :param vectorize: see :class:`Lockstep`
    :param callbacks: one callback (or None) per run
    :param kwargs: constructor arguments shared by every run (e.g. ``verbose``, ``learning_starts``)
    """
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds is empty: a lockstep group needs at least one run")
    for seed in seeds:
        check_int("seed", seed, minimum=0)
    per_run = dict(hyperparameters or {})
    for name, values in per_run.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) != len(seeds):
            raise ValueError(f"hyperparameters[{name!r}] must hold one value per seed ({len(seeds)}), got {values!r}")
        if name in kwargs or name == "seed":
            raise ValueError(f"{name!r} is given both per run (hyperparameters) and for all runs")
    if not (isinstance(env, str) or callable(env)):
        raise TypeError("env must be a gymnasium id or a function that makes an env: the runs cannot share one env")

    def make(index: int, seed: int) -> DDPGFamily:
        run_env = env if isinstance(env, str) else env()
        own = {name: values[index] for name, values in per_run.items()}
        model = make_model(algo, run_env, seed=seed, **kwargs, **own)
        if not groupable(type(model)):
            raise ValueError(f"{algo!r} cannot train in a lockstep group; groups take dex, ddpgbc, td3_norm, ...")
        return model  # type: ignore[return-value]

    group = Lockstep.build(make, seeds, vectorize=vectorize)
    group.learn(total_timesteps, callbacks=callbacks)
    return list(group.models)


# -------------------------------------------------------------------------------------------------- checks
def groupable(cls: type) -> bool:
    """Whether models of class ``cls`` can train in a lockstep group (DDPG-family methods with the family's
    ``train()``: DEX and its variants, DDPG/TD3 + HER, DDPGBC)."""
    return isinstance(cls, type) and issubclass(cls, DDPGFamily) and cls.train is DDPGFamily.train


def _check_group(models: list[DDPGFamily]) -> None:
    if not models:
        raise ValueError("a lockstep group needs at least one model")
    first = models[0]
    for index, model in enumerate(models):
        if not groupable(type(model)):
            raise TypeError(
                f"run {index} is a {type(model).__name__}: lockstep groups take the DDPG-family methods that train with "
                "the family's update loop (DEX and its variants, DDPG/TD3 + HER, DDPGBC)"
            )
        if type(model) is not type(first):
            raise TypeError(f"run {index} is a {type(model).__name__}, run 0 a {type(first).__name__}: one method per group")
        if model.env is None:
            raise ValueError(f"run {index} has no env: pass each model its own env")
        if model.device != first.device:
            raise ValueError(f"run {index} is on {model.device}, run 0 on {first.device}: one device per group")
        for name in SCHEDULE:
            if getattr(model, name) != getattr(first, name):
                raise ValueError(
                    f"run {index} has {name}={getattr(model, name)!r}, run 0 {getattr(first, name)!r}: the runs of a "
                    "group must share it (they collect and update together)"
                )
    if first.update_loop != "fast":
        raise ValueError("lockstep groups run the fast update loop (update_loop='fast')")
    for label, objects in (("model", models), ("env", [m.env for m in models])):
        if len({id(item) for item in objects}) != len(objects):
            raise ValueError(f"the same {label} appears twice in the group: each run needs its own")


def _vectorize_problem(models: list[DDPGFamily]) -> str | None:
    """Why the group's gradient steps cannot be batched (None: they can)."""
    first = models[0]
    for index, model in enumerate(models):
        if not model._plain_step():
            return f"{type(model).__name__}'s gradient step is its own (e.g. a second round, or an online BC estimator)"
        for network in ("actor", "critic"):
            if not isinstance(getattr(model, network).optimizer, (th.optim.Adam, th.optim.AdamW)):
                return f"run {index}'s {network} optimiser is not Adam"
        if model.actor_batch_norm_stats or model.critic_batch_norm_stats:
            return "the networks have batch normalisation"
        for name in LOSS_SETTINGS:
            if getattr(model, name, None) != getattr(first, name, None):
                return f"run {index} has {name}={getattr(model, name)!r}, run 0 {getattr(first, name)!r}"
        shapes = [tuple(p.shape) for p in model.policy.parameters()]
        if shapes != [tuple(p.shape) for p in first.policy.parameters()]:
            return f"run {index}'s networks differ from run 0's"
    return None


# ------------------------------------------------------------------------------------------ stacked data
def _gather(models: list[DDPGFamily], network: str) -> _Stacked:
    """The stacked weights of ``network`` (``"actor"`` or ``"critic"``) and an Adam over them holding the runs'
    optimiser states, stacked the same way (Adam works elementwise: one Adam over the stack is K Adams)."""
    optimizers = [getattr(model, network).optimizer for model in models]
    names = _names(models[0], optimizers[0])
    online = [th.stack([_parameter(model, name).detach() for model in models]).requires_grad_() for name in names]
    reference = optimizers[0].param_groups[0]
    for run, group in enumerate(optimizer.param_groups[0] for optimizer in optimizers):
        if group["lr"] != reference["lr"]:
            raise ValueError(f"run {run}'s {network} learning rate {group['lr']} differs from run 0's {reference['lr']}")
    fused = models[0].device.type in _get_fused_kernels_supported_devices()
    settings = {key: reference[key] for key in ("lr", "betas", "eps", "weight_decay", "amsgrad")}
    optimizer = type(optimizers[0])(online, fused=fused, **settings)
    states = [
        [optimizer_.state.get(_parameter(model, name)) for name in names]
        for model, optimizer_ in zip(models, optimizers, strict=True)
    ]
    if any(state for run in states for state in run):
        steps = {float(state["step"]) for run in states for state in run if state}
        if len(steps) != 1 or not all(all(run) for run in states):
            raise ValueError(f"the runs' {network} optimisers are at different steps ({sorted(steps)}): not one group")
        for position, tensor in enumerate(online):
            optimizer.state[tensor] = {
                key: th.stack([run[position][key] for run in states]) if key != "step" else states[0][position][key].clone()
                for key in states[0][position]
            }
    return _Stacked(network, names, online, optimizer)


def _gather_targets(models: list[DDPGFamily], network: str) -> _Stacked:
    names = [
        name.replace(f"policy.{network}.", f"policy.{network}_target.", 1)
        for name in _names(models[0], getattr(models[0], network).optimizer)
    ]
    online = [th.stack([_parameter(model, name).detach() for model in models]) for name in names]
    return _Stacked(f"{network}_target", names, online)


def _scatter(models: list[DDPGFamily], stacks: list[_Stacked]) -> None:
    """Write the stacked weights (and Adam states) back into each run's own networks and optimisers."""
    with th.no_grad():
        for stack in stacks:
            for run, model in enumerate(models):
                for name, tensor in zip(stack.names, stack.online, strict=True):
                    parameter = _parameter(model, name)
                    parameter.copy_(tensor[run])
                    if stack.optimizer is not None and tensor in stack.optimizer.state:
                        state = stack.optimizer.state[tensor]
                        getattr(model, stack.network).optimizer.state[parameter] = {
                            key: value.clone() if key == "step" else value[run].clone() for key, value in state.items()
                        }


def _names(model: DDPGFamily, optimizer: th.optim.Optimizer) -> list[str]:
    """The names (as seen from :class:`_Caller`) of the parameters ``optimizer`` updates, in its order."""
    by_id = {id(param): f"policy.{name}" for name, param in model.policy.named_parameters()}
    return [by_id[id(param)] for group in optimizer.param_groups for param in group["params"]]


def _parameter(model: DDPGFamily, name: str) -> nn.Parameter:
    return model.policy.get_parameter(name.removeprefix("policy."))


def _flat(batch: Minibatch) -> dict[str, th.Tensor]:
    """Every tensor of a minibatch, by a path name (``replay.observations``, ``expert``, ...)."""
    out: dict[str, th.Tensor] = {}
    for field in _MINIBATCH_FIELDS:
        value = getattr(batch, field)
        if value is None:
            continue
        if hasattr(value, "_asdict"):
            for name, item in value._asdict().items():
                if isinstance(item, dict):
                    out.update({f"{field}.{name}.{key}": tensor for key, tensor in item.items()})
                elif item is not None:
                    out[f"{field}.{name}"] = item
        else:
            out[field] = value if isinstance(value, th.Tensor) else th.tensor(float(value))
    return out


def _rebuild(template: Minibatch, tensors: dict[str, th.Tensor]) -> Minibatch:
    """The minibatch of ``template``'s layout holding ``tensors`` (the inverse of :func:`_flat`)."""
    fields: dict[str, Any] = {}
    for field in _MINIBATCH_FIELDS:
        value = getattr(template, field)
        if value is None or not hasattr(value, "_asdict"):
            fields[field] = None if value is None else tensors[field]
            continue
        items: dict[str, Any] = {}
        for name, item in value._asdict().items():
            if isinstance(item, dict):
                items[name] = {key: tensors[f"{field}.{name}.{key}"] for key in item}
            else:
                items[name] = None if item is None else tensors[f"{field}.{name}"]
        fields[field] = type(value)(**items)
    return Minibatch(1, **fields)


def _stack_minibatches(drawn: list[Minibatch], device: th.device) -> tuple[Minibatch, list[dict[str, th.Tensor]]]:
    """The first run's first minibatch (the layout every step shares), and per gradient step the tensors of every
    run stacked along a leading run axis."""
    flats = [_flat(batch) for batch in drawn]
    n_batches = drawn[0].n_batches
    for run, flat in enumerate(flats):
        if flat.keys() != flats[0].keys() or any(flat[key].shape != flats[0][key].shape for key in flat):
            raise ValueError(
                f"run {run}'s minibatches are laid out differently from run 0's (e.g. one run has alpha = 0): a "
                "vectorised group needs the same layout"
            )
    steps: list[dict[str, th.Tensor]] = [{} for _ in range(n_batches)]
    for key in flats[0]:
        stacked = th.stack([flat[key].to(device) for flat in flats])
        if stacked.dim() == 1:  # a value per call, e.g. alpha
            for step in steps:
                step[key] = stacked
            continue
        per_step = stacked.unflatten(1, (n_batches, -1)).movedim(1, 0).contiguous()
        for index, step in enumerate(steps):
            step[key] = per_step[index]
    return drawn[0].step(0), steps


def _logged(log: TrainLog) -> dict[str, th.Tensor]:
    """The values a step logged, as tensors (a vmapped function returns only tensors)."""
    out = {key: th.stack([th.as_tensor(value) for value in values]) for key, values in log.values.items()}
    out.update({f"summary:{key}": th.cat([value.flatten() for value in values]) for key, values in log.summaries.items()})
    return out


def _keep(values: dict[str, list[th.Tensor]], logged: dict[str, th.Tensor]) -> None:
    for key, value in logged.items():
        values.setdefault(key, []).append(value.detach())
