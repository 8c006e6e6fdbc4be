"""The trial evaluation callback that makes the success rate the tuning objective of sb3-dex trials."""

from __future__ import annotations

import os
import socket

import numpy as np
from rl_zoo3.callbacks import TrialEvalCallback
from stable_baselines3.common.callbacks import EvalCallback

from sb3_dex.zoo.tuning import current_base


class SuccessTrialEvalCallback(TrialEvalCallback):
    """rl-zoo3's :class:`~rl_zoo3.callbacks.TrialEvalCallback`, reporting the success rate in sb3-dex trials.

    rl-zoo3 reports ``last_mean_reward`` to the trial at every evaluation (for pruning) and returns its last value as
    the objective. In a trial of an sb3-dex algorithm (one that runs inside :func:`sb3_dex.zoo.tuning.tuning`) this
    callback puts the evaluation **success rate** there instead, whenever the evaluation episodes report
    ``info["is_success"]`` (goal tasks); tasks without a success flag (ActiveTrack) keep the mean reward. The trial's
    user attributes say which (``objective``), keep the last mean reward (``last_mean_reward``) and name the worker
    that ran it (``worker``, ``host:pid``). Trials of other algorithms behave exactly as with rl-zoo3's callback.
    The constructor is rl-zoo3's.
    """

    reports_success = False

    def _init_callback(self) -> None:
        super()._init_callback()
        # `learn` runs in the objective's thread, inside the sb3-dex tuning context when the trial is ours
        self.reports_success = current_base() is not None
        if self.reports_success:
            self.trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")

    def _on_step(self) -> bool:
        if not self.reports_success:
            return super()._on_step()
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        continue_training = EvalCallback._on_step(self)
        self.eval_idx += 1
        mean_reward = self.last_mean_reward
        objective = "mean_reward"
        if len(self._is_success_buffer) > 0:
            objective = "success_rate"
            self.last_mean_reward = float(np.mean(self._is_success_buffer))
        self.trial.set_user_attr("objective", objective)
        self.trial.set_user_attr("last_mean_reward", float(mean_reward))
        self.trial.report(self.last_mean_reward, self.eval_idx)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return continue_training
