"""Surgical-robot tasks modelled on SurRoL and the da Vinci Research Kit, built from primitives.

Importing this package registers the gymnasium IDs of :data:`TASKS`; each task lives in its own module under
``surgical_envs.tasks`` and is only imported when it is made. :data:`TASKS` is the one list of the tasks: the
benchmark and the zoo read their ids and domains from it.
"""

from typing import NamedTuple

from gymnasium.envs.registration import register, registry

from surgical_envs.actions import InvalidActionError, check_action


class TaskInfo(NamedTuple):
    """Registration data of one task.

    :param entry_point: ``module:Class`` of the env
    :param max_episode_steps: the time limit
    :param domain: ``"ecm"``, ``"psm"`` or ``"bipsm"`` (a key of :data:`DOMAINS`)
    """

    entry_point: str
    max_episode_steps: int
    domain: str


#: domain key -> the name the paper's tables use
DOMAINS: dict[str, str] = {"ecm": "ECM", "psm": "PSM", "bipsm": "Bi-PSM"}

#: gymnasium id -> registration data, in the order of the paper's Table I
TASKS: dict[str, TaskInfo] = {
    "ECMReach-v0": TaskInfo("surgical_envs.tasks.ecm_reach:ECMReach", 50, "ecm"),
    "MisOrient-v0": TaskInfo("surgical_envs.tasks.misorient:MisOrient", 50, "ecm"),
    "StaticTrack-v0": TaskInfo("surgical_envs.tasks.static_track:StaticTrack", 50, "ecm"),
    "ActiveTrack-v0": TaskInfo("surgical_envs.tasks.active_track:ActiveTrack", 500, "ecm"),
    "NeedleReach-v0": TaskInfo("surgical_envs.tasks.needle_reach:NeedleReach", 50, "psm"),
    "GauzeRetrieve-v0": TaskInfo("surgical_envs.tasks.gauze_retrieve:GauzeRetrieve", 50, "psm"),
    "NeedlePick-v0": TaskInfo("surgical_envs.tasks.needle_pick:NeedlePick", 50, "psm"),
    "PegTransfer-v0": TaskInfo("surgical_envs.tasks.peg_transfer:PegTransfer", 50, "psm"),
    "NeedleRegrasp-v0": TaskInfo("surgical_envs.tasks.needle_regrasp:NeedleRegrasp", 50, "bipsm"),
    "BiPegTransfer-v0": TaskInfo("surgical_envs.tasks.bi_peg_transfer:BiPegTransfer", 50, "bipsm"),
}


def task_ids(domain: str | None = None) -> list[str]:
    """The task ids of one domain (a key of :data:`DOMAINS`), or of all domains, in :data:`TASKS` order.

    :param domain: ``"ecm"``, ``"psm"``, ``"bipsm"`` or ``None`` for every task
    """
    if domain is not None and domain not in DOMAINS:
        raise ValueError(f"unknown domain {domain!r}; choose from {sorted(DOMAINS)}")
    return [env_id for env_id, info in TASKS.items() if domain is None or info.domain == domain]


for _env_id, _info in TASKS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_info.entry_point, max_episode_steps=_info.max_episode_steps)

__all__ = ["DOMAINS", "TASKS", "InvalidActionError", "TaskInfo", "check_action", "task_ids"]
