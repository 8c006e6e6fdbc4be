"""Surgical-robot tasks modelled on SurRoL and the da Vinci Research Kit, built from primitives.

Importing this package registers the gymnasium IDs below; each task lives in its own module under
``surgical_envs.tasks`` and is only imported when it is made.
"""

from gymnasium.envs.registration import register, registry

#: gymnasium id -> (entry point, max episode steps, domain)
TASKS: dict[str, tuple[str, int, str]] = {
    "ECMReach-v0": ("surgical_envs.tasks.ecm_reach:ECMReach", 50, "ecm"),
    "MisOrient-v0": ("surgical_envs.tasks.misorient:MisOrient", 50, "ecm"),
    "StaticTrack-v0": ("surgical_envs.tasks.static_track:StaticTrack", 50, "ecm"),
    "ActiveTrack-v0": ("surgical_envs.tasks.active_track:ActiveTrack", 500, "ecm"),
    "NeedleReach-v0": ("surgical_envs.tasks.needle_reach:NeedleReach", 50, "psm"),
    "GauzeRetrieve-v0": ("surgical_envs.tasks.gauze_retrieve:GauzeRetrieve", 50, "psm"),
    "NeedlePick-v0": ("surgical_envs.tasks.needle_pick:NeedlePick", 50, "psm"),
    "PegTransfer-v0": ("surgical_envs.tasks.peg_transfer:PegTransfer", 50, "psm"),
    "NeedleRegrasp-v0": ("surgical_envs.tasks.needle_regrasp:NeedleRegrasp", 50, "bipsm"),
    "BiPegTransfer-v0": ("surgical_envs.tasks.bi_peg_transfer:BiPegTransfer", 50, "bipsm"),
}

for _env_id, (_entry_point, _steps, _domain) in TASKS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)

__all__ = ["TASKS"]
