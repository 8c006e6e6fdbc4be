"""sb3_dex's layers (docs/architecture.md): a module imports only from its own layer and the ones below it.

The imports are read from the source with ``ast`` (nothing is imported), including imports inside functions.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sb3_dex

PACKAGE = Path(sb3_dex.__file__).parent

#: the layers, lowest first; a module belongs to the layer of the longest name here that it equals or lies under
LAYERS: list[tuple[str, list[str]]] = [
    ("utilities", ["sb3_dex.version", "sb3_dex.fileio", "sb3_dex.common.checks", "sb3_dex.common.training"]),
    ("data and estimation", ["sb3_dex.demos", "sb3_dex.buffers", "sb3_dex.estimators", "sb3_dex.normalization"]),
    ("shared algorithm machinery", ["sb3_dex.common", "sb3_dex.demo_learning"]),
    ("DEX", ["sb3_dex.dex"]),
    ("methods built on DEX", ["sb3_dex.prodex"]),
    ("baselines", ["sb3_dex.baselines"]),
    ("many runs", ["sb3_dex.lockstep"]),
    # the package itself is the public API: it re-exports the layers below and registers the SurRoL ids (compat);
    # tools may use it, e.g. the zoo puts ``sb3_dex`` into the namespace of its YAML files
    (
        "tools and the public API",
        ["sb3_dex.zoo", "sb3_dex.benchmark", "sb3_dex.export", "sb3_dex.compat", "sb3_dex"],
    ),
]
RANK = {prefix: rank for rank, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    path = PACKAGE.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _imports(source: str, package: str) -> set[str]:
    """The sb3_dex modules a source file of ``package`` imports (a submodule imported by name from its package counts
    as that submodule)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                candidate = f"{base}.{alias.name}"
                found.add(candidate if _is_module(candidate) else base)
    return {name for name in found if name == "sb3_dex" or name.startswith("sb3_dex.")}


def layer_of(module: str) -> str:
    """The prefix of :data:`LAYERS` that ``module`` belongs to."""
    matches = [prefix for prefix in RANK if module == prefix or module.startswith(prefix + ".")]
    return max(matches, key=len)


def _file_imports(path: Path) -> set[str]:
    module = _module_name(path)
    return _imports(path.read_text(), module if path.name == "__init__.py" else module.rpartition(".")[0])


MODULES = {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def test_the_layer_table_names_only_existing_modules() -> None:
    assert all(_is_module(prefix) for prefix in RANK)
    # every module except the package itself lies under a named part of the package
    assert {module for module in MODULES if layer_of(module) == "sb3_dex"} == {"sb3_dex"}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_never_go_up_a_layer(module: str) -> None:
    own = layer_of(module)
    for imported in _file_imports(MODULES[module]):
        target = layer_of(imported)
        assert RANK[target] <= RANK[own], f"{module} ({LAYERS[RANK[own]][0]}) imports {imported} ({LAYERS[RANK[target]][0]})"
        if RANK[own] == RANK[target] == RANK["sb3_dex"]:
            assert target == own or "sb3_dex" in (own, target), f"{module} imports another tool: {imported}"


def test_the_check_finds_an_upward_import() -> None:
    source = "import numpy\ndef f():\n    from sb3_dex.dex import DEX\n    import sb3_dex.baselines.presets\n"
    assert _imports(source, "sb3_dex.common") == {"sb3_dex.dex", "sb3_dex.baselines.presets"}
    assert _imports("from .. import buffers\nfrom .policies import X\n", "sb3_dex.dex") == {
        "sb3_dex.buffers",
        "sb3_dex.dex.policies",
    }
    assert RANK[layer_of("sb3_dex.buffers")] < RANK[layer_of("sb3_dex.dex")]
    assert RANK[layer_of("sb3_dex.common.ddpg_family")] < RANK[layer_of("sb3_dex.baselines.presets")]
