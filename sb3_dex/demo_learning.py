"""Kept for code and files of earlier releases, which import the mixins from this module path (now in ``common``)."""

from sb3_dex.common.demo_learning import DemoLearningMixin, DemoSource
from sb3_dex.common.off_policy import NormalizedOffPolicyMixin, TargetClip, is_goal_space

__all__ = ["DemoLearningMixin", "DemoSource", "NormalizedOffPolicyMixin", "TargetClip", "is_goal_space"]
