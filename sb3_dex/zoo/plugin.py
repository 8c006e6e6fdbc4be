"""How sb3-dex extends rl-zoo3 2.9 (called by the start-up hook right after each module runs, or by ``register_all``).

* ``rl_zoo3.utils``: the project's algorithms join ``ALGOS`` (the one dict that train, enjoy, record_video and
  record_training read ``--algo`` choices from), the tasks are registered (``import surgical_envs``, so
  ``--env NeedlePick-v0`` needs no ``--gym-packages``, which rl-zoo3 imports only after parsing ``--algo``), and
  the demo buffers become names that ``-params`` values can use.
* ``rl_zoo3.hyperparams_opt``: a sampler and a converter per algorithm (:mod:`sb3_dex.zoo.tuning`).
* ``rl_zoo3.exp_manager``: the demo buffers become names that YAML strings can use (rl-zoo3 evaluates
  ``replay_buffer_class`` / ``policy_kwargs`` strings in this module's globals); trials report the success rate
  (:class:`~sb3_dex.zoo.callbacks.SuccessTrialEvalCallback`); and three ``ExperimentManager`` methods get a
  wrapper that acts for sb3-dex algorithms only: ``__init__`` (without ``--conf-file``, the packaged
  ``zoo_hyperparams/<algo>.yml``), ``read_hyperparameters`` (``--trial-id 0`` is honoured, which rl-zoo3 skips; tuned
  dicts extend the YAML's; a warning when ``normalize`` would normalise rewards) and ``objective`` (the tuning context).

Every step is idempotent, so the hook and an explicit ``register_all()`` can both run.
"""

from __future__ import annotations

import functools
import inspect
import logging
import sys
from collections import OrderedDict
from collections.abc import Callable
from pprint import pprint
from types import ModuleType
from typing import Any

from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

import sb3_dex
from sb3_dex.buffers import DemoHerReplayBuffer, DemoReplayBuffer
from sb3_dex.zoo.registry import registered_algorithms
from sb3_dex.zoo.tuning import TuningBase, convert_params, is_goal_space, make_sampler, merge_tuned, tuning

logger = logging.getLogger("sb3_dex.zoo")

#: names that rl-zoo3's ``eval`` of YAML strings and ``-params`` values can use
NAMES: dict[str, Any] = {
    "DemoHerReplayBuffer": DemoHerReplayBuffer,
    "DemoReplayBuffer": DemoReplayBuffer,
    "sb3_dex": sb3_dex,
}

_owned: set[str] = set()


def owns(algo: str | None) -> bool:
    """Whether ``--algo algo`` is one of the algorithms that sb3-dex registered with rl-zoo3."""
    return algo in _owned


def hyperparams_path(algo: str) -> str | None:
    """Path of the packaged ``<algo>.yml``, if sb3-dex ships one (see :func:`sb3_dex.zoo.hyperparams_dir`)."""
    from sb3_dex.zoo import hyperparams_dir

    path = hyperparams_dir() / f"{algo}.yml"
    return str(path) if path.is_file() else None


def _inject_names(module: ModuleType) -> None:
    for name, value in NAMES.items():
        module.__dict__.setdefault(name, value)


def extend_utils(module: ModuleType) -> None:
    """Register the algorithms in ``ALGOS`` and the tasks with gymnasium."""
    import surgical_envs  # noqa: F401  (registers the task ids)

    for name, algorithm in registered_algorithms().items():
        present = module.ALGOS.get(name)
        if present is None or present is algorithm:
            module.ALGOS[name] = algorithm
            _owned.add(name)
        elif name not in _owned:
            logger.warning(
                "sb3-dex: --algo %s is rl-zoo3's %s; %s is not registered under that name (give it a `zoo_name`).",
                name,
                present.__name__,
                algorithm.__name__,
            )
    _inject_names(module)


def extend_hyperparams_opt(module: ModuleType) -> None:
    """Add a sampler and a converter for each registered algorithm."""
    algorithms = registered_algorithms()
    for name in sorted(_owned):
        module.HYPERPARAMS_SAMPLER.setdefault(name, make_sampler(algorithms[name]))
        module.HYPERPARAMS_CONVERTER.setdefault(name, convert_params)


def extend_exp_manager(module: ModuleType) -> None:
    """Names for YAML strings, the success-rate trial callback, and the ``ExperimentManager`` wrappers."""
    from sb3_dex.zoo.callbacks import SuccessTrialEvalCallback

    _inject_names(module)
    if module.TrialEvalCallback is not SuccessTrialEvalCallback:
        if not issubclass(SuccessTrialEvalCallback, module.TrialEvalCallback):
            raise TypeError("rl_zoo3.exp_manager.TrialEvalCallback is not rl_zoo3.callbacks.TrialEvalCallback")
        module.TrialEvalCallback = SuccessTrialEvalCallback  # type: ignore[attr-defined]
    manager = module.ExperimentManager
    _wrap(manager, "__init__", _packaged_config)
    _wrap(manager, "read_hyperparameters", functools.partial(_trial_aware_read, namespace=module.__dict__))
    _wrap(manager, "objective", _tuning_objective)


#: rl-zoo3 module -> what sb3-dex does once it has run
EXTENSIONS: dict[str, Callable[[ModuleType], None]] = {
    "rl_zoo3.utils": extend_utils,
    "rl_zoo3.hyperparams_opt": extend_hyperparams_opt,
    "rl_zoo3.exp_manager": extend_exp_manager,
}


def extend(name: str, module: ModuleType) -> None:
    """Extend the rl-zoo3 module ``name`` (which has just run)."""
    EXTENSIONS[name](module)


# --------------------------------------------------------------------------------------------- ExperimentManager
def _wrap(cls: type, name: str, make: Callable[[Callable[..., Any]], Callable[..., Any]]) -> None:
    original = getattr(cls, name)
    if getattr(original, "__sb3_dex_wrapped__", False):
        return
    wrapper = functools.update_wrapper(make(original), original)
    wrapper.__sb3_dex_wrapped__ = True  # type: ignore[attr-defined]
    setattr(cls, name, wrapper)


def _packaged_config(original: Callable[..., None]) -> Callable[..., None]:
    signature = inspect.signature(original)

    def __init__(*args: Any, **kwargs: Any) -> None:
        bound = signature.bind(*args, **kwargs)
        algo = bound.arguments.get("algo")
        if owns(algo) and not bound.arguments.get("config"):
            path = hyperparams_path(algo)  # type: ignore[arg-type]
            if path is not None:
                bound.arguments["config"] = path
        original(*bound.args, **bound.kwargs)

    return __init__


def _trial_aware_read(original: Callable[[Any], Any], namespace: dict[str, Any]) -> Callable[[Any], Any]:
    def read_hyperparameters(self: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        if not owns(self.algo):
            return original(self)
        if self.storage and self.study_name and self.trial_id is not None:
            hyperparams, saved = _read_with_trial(self, original, namespace)
        else:
            hyperparams, saved = original(self)
        _check_normalization(hyperparams, namespace)
        return hyperparams, saved

    return read_hyperparameters


def _read_with_trial(manager: Any, original: Callable[[Any], Any], namespace: dict[str, Any]) -> tuple[dict, dict]:
    """The YAML entry, then the trial's hyperparameters (dicts merged), then ``-params``: rl-zoo3's precedence."""
    trial_id, custom = manager.trial_id, manager.custom_hyperparams
    # rl-zoo3 tests `if ... and self.trial_id:` and so skips trial 0: apply the trial here, for every id
    manager.trial_id, manager.custom_hyperparams = None, None
    try:
        hyperparams, _ = original(manager)
    finally:
        manager.trial_id, manager.custom_hyperparams = trial_id, custom
    print(f"Loading trial {trial_id} of study {manager.study_name!r} from {manager.storage}")
    try:
        tuned = manager.load_trial(manager.storage, manager.study_name, trial_id)
    except IndexError as exc:
        raise ValueError(f"study {manager.study_name!r} in {manager.storage} has no trial {trial_id}") from exc
    hyperparams = merge_tuned(hyperparams, tuned, namespace)
    hyperparams.update(custom or {})
    saved = OrderedDict((key, hyperparams[key]) for key in sorted(hyperparams))
    print("Hyperparameters with the trial's values:")
    pprint(saved)
    return hyperparams, saved


def _check_normalization(hyperparams: dict[str, Any], namespace: dict[str, Any]) -> None:
    normalize = hyperparams.get("normalize")
    if not normalize:
        return
    options = eval(normalize, dict(namespace)) if isinstance(normalize, str) else normalize
    if not isinstance(options, dict) or options.get("norm_reward", True):
        logger.warning(
            "sb3-dex: `normalize` also normalises rewards; the project's algorithms normalise observations in the policy "
            "and their critic-target clip assumes raw rewards. Drop `normalize`, or use "
            '"dict(norm_obs=True, norm_reward=False)" (the policy\'s own normaliser is then switched off).'
        )


def _tuning_objective(original: Callable[[Any, Any], float]) -> Callable[[Any, Any], float]:
    def objective(self: Any, trial: Any) -> float:
        if not owns(self.algo):
            return original(self, trial)
        with tuning(TuningBase(dict(self._hyperparams), _uses_her(self))):
            return original(self, trial)

    return objective


def _uses_her(manager: Any) -> bool:
    """Whether the tuned model relabels goals: a HER buffer named in the YAML, or none named and a goal env."""
    cached = getattr(manager, "_sb3_dex_uses_her", None)
    if cached is None:
        buffer_class = manager._hyperparams.get("replay_buffer_class")
        if buffer_class is not None:
            cached = issubclass(buffer_class, HerReplayBuffer)
        else:
            env = manager.create_envs(1, eval_env=True)
            try:
                cached = is_goal_space(env.observation_space)
            finally:
                env.close()
        manager._sb3_dex_uses_her = cached
    return bool(cached)


def register_all() -> None:
    """Register sb3-dex with rl-zoo3 in this process, as the start-up hook does when rl-zoo3 is imported.

    For editable installs, ``python -S`` and other cases without the hook (e.g. a notebook:
    ``import sb3_dex.zoo; sb3_dex.zoo.register_all()`` before using rl-zoo3's functions).
    """
    import importlib

    for name in EXTENSIONS:
        extend(name, sys.modules.get(name) or importlib.import_module(name))
