"""The env package's layers: the world and its pieces, robots, task bases and envs, tasks; imports only go down."""

import ast
from pathlib import Path

import surgical_envs

PACKAGE = Path(surgical_envs.__file__).parent

#: layer of each module (package ``__init__`` files only re-export and are left out)
LAYERS = {
    "world": [
        "sim",
        "actions",
        "objects.base",
        "objects.scene",
        "ecm.scene",
        "ecm.kinematics",
        "psm.kinematics",
        "psm.expert",
    ],
    "robot": ["psm.arm", "psm.grasp", "psm.robot", "ecm.arm", "ecm.camera", "ecm.robot"],
    "env": ["base", "psm.task", "psm.env", "ecm.tracking", "ecm.env"],
    "task": [path.stem for path in (PACKAGE / "tasks").glob("*.py") if path.stem != "__init__"],
}
RANK = {name: rank for rank, names in enumerate(LAYERS.values()) for name in names}
RANK.update({f"tasks.{name}": RANK.pop(name) for name in LAYERS["task"]})
#: packages whose ``__init__`` re-exports one layer
PACKAGE_RANK = {"objects": 0}


def _imports(path: Path) -> set[str]:
    """The ``surgical_envs`` modules a file imports (a name imported from a package counts as its submodule)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                found.add(candidate if _is_module(candidate) else node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def _is_module(name: str) -> bool:
    parts = name.split(".")
    return parts[0] == "surgical_envs" and (PACKAGE.joinpath(*parts[1:]).with_suffix(".py")).exists()


def test_every_module_has_a_layer():
    modules = {
        ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
        for path in PACKAGE.rglob("*.py")
        if path.name != "__init__.py"
    }
    assert modules == set(RANK)


def test_imports_never_go_up_a_layer_and_never_into_sb3_dex():
    for module, rank in RANK.items():
        for imported in _imports(PACKAGE.joinpath(*module.split(".")).with_suffix(".py")):
            assert not imported.startswith("sb3_dex"), (module, imported)
            name = imported.removeprefix("surgical_envs.")
            imported_rank = RANK.get(name, PACKAGE_RANK.get(name))
            if imported.startswith("surgical_envs.") and imported_rank is not None:
                assert imported_rank <= rank, f"{module} ({rank}) imports {name} ({imported_rank})"
