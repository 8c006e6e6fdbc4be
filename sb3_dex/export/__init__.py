"""Export a trained policy with its observation normalisation for deployment (TorchScript, or ONNX with the extra).

CLI: ``python -m sb3_dex.export MODEL.zip --format torchscript|onnx -o OUT [--check --env ID]`` (see ``--help``)
and ``docs/deployment.md``.
"""

from sb3_dex.export.exporter import (
    FORMATS,
    DeployablePolicy,
    ExportCheck,
    ExportedPolicy,
    ExportError,
    check_export,
    export_onnx,
    export_policy,
    export_torchscript,
    policy_input_names,
    sample_observations,
)

__all__ = [
    "FORMATS",
    "DeployablePolicy",
    "ExportCheck",
    "ExportError",
    "ExportedPolicy",
    "check_export",
    "export_onnx",
    "export_policy",
    "export_torchscript",
    "policy_input_names",
    "sample_observations",
]
