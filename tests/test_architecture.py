"""The house rules of the source tree, checked on its own text: no import circle (at any
depth, function-level imports included), no module reaching into another's private names,
``optcal``'s library never importing ``planning``, and one home for each convention."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("optcal", "planning")
# the one module allowed to define each convention
HOMES = {**{name: "optcal.model.transforms" for name in (
    "rot_x", "rot_y", "rot_z", "skew", "kabsch", "rpy_matrix", "pose_matrix", "rotation_to_rpy",
    "cayley", "frame_from_axis", "angular_jacobian")},
    "mdh_transform": "optcal.model.kinematics", "sphere_position_ca": "optcal.model.kinematics",
    "observability_indices": "optcal.identify.identifiability",
    "characteristic_length": "optcal.identify.identifiability"}
# names that were the same idea written again elsewhere; they must not come back
FORBIDDEN = {"_rx", "_ry", "_rz", "_skew", "skew3", "_mdh", "rigid_fit", "_z_to",
             "_angular_jacobian", "cayley_rotation", "best_rigid_fit"}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not MODULES[module].name == "__init__.py":
        base = base[:-1]
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str) -> set[str]:
    """The project modules ``module`` imports anywhere in its text."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node)
            names = [f"{target}.{a.name}" for a in node.names] + [target]
        else:
            continue
        for name in names:
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def _parent_packages(module: str) -> set[str]:
    parts = module.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts))}


def test_no_import_circle():
    # a package's __init__ importing its own submodules is not a circle of ideas: leave the
    # edges from a module to the packages that contain it out
    graph = {m: {i for i in _imports(m) if i not in _parent_packages(m)} for m in MODULES}
    assert _cycles(graph) == []


def test_the_library_never_imports_planning():
    for module in MODULES:
        if module.startswith("optcal") and not module.startswith("optcal.commands"):
            assert not any(i.startswith("planning") for i in _imports(module)), module


def test_no_private_name_is_imported_across_modules():
    bad = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and _resolve(module, node) in MODULES:
                bad += [f"{module}: {a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    assert bad == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_one_home_for_each_convention(module):
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    defined = {n.name for n in ast.walk(tree)
               if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    assert not defined & FORBIDDEN
    for name in defined & set(HOMES):
        assert HOMES[name] == module, f"{name} belongs in {HOMES[name]}"


def _observation_kinds() -> tuple[set[str], set[str]]:
    """The class names defined in ``optcal.observations`` and the kinds' names."""
    from optcal.observations import KINDS

    classes = set()
    for module, path in MODULES.items():
        if module.startswith("optcal.observations"):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            classes |= {n.name for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}
    return classes, {k.kind for k in KINDS}


def _name(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


@pytest.mark.parametrize("module", sorted(m for m in MODULES
                                          if not m.startswith("optcal.observations")))
def test_no_module_outside_the_observations_branches_on_their_kind(module):
    # each kind says what it does (residual, information, hold-out, live check); the rest
    # of the tree asks it, never which kind it holds
    classes, kinds = _observation_kinds()
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and _name(node.func) in {"isinstance", "issubclass"} \
                and len(node.args) == 2:
            target = node.args[1]
            names = [_name(e) for e in (target.elts if isinstance(target, ast.Tuple)
                                        else [target])]
            bad += [f"line {node.lineno}: isinstance on {n}" for n in names if n in classes]
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            asks_kind = any(isinstance(s, ast.Attribute) and s.attr == "kind" for s in sides) \
                or any(isinstance(s, ast.Call) and _name(s.func) == "type" for s in sides)
            names_kind = any(isinstance(s, ast.Constant) and s.value in kinds for s in sides) \
                or any(_name(s) in classes for s in sides)
            if asks_kind and names_kind:
                bad.append(f"line {node.lineno}: compares a kind")
        if isinstance(node, ast.MatchClass) and _name(node.cls) in classes:
            bad.append(f"line {node.lineno}: matches {_name(node.cls)}")
    assert bad == []
