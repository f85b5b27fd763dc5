"""The layout in ARCHITECTURE.md holds for the code: imports only downward (every import of a shipped module is
one its row lists), no bpy in the core, no module over 450 lines, no private name taken from another module.

The checks read the source (``ast``), imports inside functions included, so a lazy import cannot hide a layer
violation. Each check also runs on a deliberately broken copy of one module, so it is shown to fail."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAX_LINES = 450
BLENDER_MODULES = ("bpy", "bpy_extras", "mathutils", "bmesh", "gpu", "bl_math", "idprop")
CORE_LAST_LAYER = 15  # layers 1-15 are the bpy-free core (ARCHITECTURE.md)


def layout():
    """{row key: (layer, set of row keys it may import)} from ARCHITECTURE.md's table; a key is a folder with a
    trailing slash (``geometry/``) or a top-level module (``errors.py``)."""
    rows = {}
    for line in (ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or not cells[0].isdigit():
            continue
        key = cells[1].strip("`")
        allowed = set(re.findall(r"`([^`]+)`", cells[3]))
        rows[key] = (int(cells[0]), allowed)
    return rows


def shipped_files():
    """Every shipped Python file (the package: everything but tests/ and tools/)."""
    skip = ("tests", "tools", "build", "dist", "out", "wheels")
    return sorted(p for p in ROOT.rglob("*.py")
                  if p.relative_to(ROOT).parts[0] not in skip and not p.relative_to(ROOT).parts[0].startswith("."))


def row_of(rel, rows):
    """The table row a shipped file (path relative to the root, '/'-separated) belongs to: its folder, or itself."""
    if "/" not in rel:
        return rel
    folder = rel.rsplit("/", 1)[0] + "/"
    return folder if folder in rows else None


def module_name(rel):
    parts = rel[:-3].split("/")
    return parts[:-1] if parts[-1] == "__init__" else parts


def is_package(rel):
    return rel.endswith("__init__.py")


def target_files(rel, node):
    """Paths (relative, '/'-separated) of the package's own files an ImportFrom node names, resolved as Python
    resolves relative imports; absolute imports of other packages give nothing."""
    if node.level == 0:
        return []
    here = module_name(rel)
    base = here if is_package(rel) else here[:-1]
    base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
    mod = base + (node.module.split(".") if node.module else [])
    out = []
    for alias in node.names:
        for cand in (mod + [alias.name], mod):
            p = "/".join(cand)
            if (ROOT / (p + ".py")).is_file():
                out.append(p + ".py")
                break
            if cand and (ROOT / p / "__init__.py").is_file():
                out.append(p + "/__init__.py")
                break
    return out


def layer_violations(rel, source, rows):
    """Imports of ``rel`` (given as ``source``) that its row does not allow."""
    mine = row_of(rel, rows)
    if mine is None:
        return [f"{rel}: its folder is not in ARCHITECTURE.md's table"]
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            for tgt in target_files(rel, node):
                theirs = row_of(tgt, rows)
                if theirs == mine:
                    continue
                if theirs is None or theirs not in rows[mine][1]:
                    bad.append(f"{rel}:{node.lineno} imports {tgt} ({theirs}), which {mine} may not import")
    return bad


def bpy_imports(source):
    """Line numbers where ``source`` imports a Blender module."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        if any(n.split(".")[0] in BLENDER_MODULES for n in names):
            lines.append(node.lineno)
    return lines


def private_reaches(rel, source):
    """Private names (a leading underscore) that ``rel`` takes from another module of the package: imported by
    name, or read as an attribute of an imported module."""
    bad, modules = [], set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level:
            targets = target_files(rel, node)
            for alias in node.names:
                if any(t.endswith(f"/{alias.name}.py") or t.endswith(f"/{alias.name}/__init__.py") or t == f"{alias.name}.py"
                       for t in targets):
                    modules.add(alias.asname or alias.name)
                elif alias.name.startswith("_") and not alias.name.startswith("__"):
                    bad.append(f"{rel}:{node.lineno} imports {alias.name}")
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            bad.append(f"{rel}:{node.lineno} reads {node.value.id}.{node.attr}")
    return bad


# ------------------------------------------------------------------------------------------ the table itself


def test_table_covers_every_folder_and_only_points_up():
    rows = layout()
    assert len(rows) >= 20, "ARCHITECTURE.md's layout table was not found"
    for key, (layer, allowed) in rows.items():
        for a in allowed:
            assert a in rows, f"{key} may import {a}, which is not a row of the table"
            assert rows[a][0] < layer, f"{key} (layer {layer}) may import {a} (layer {rows[a][0]}): not downward"
    missing = {row_of(p.relative_to(ROOT).as_posix(), rows) for p in shipped_files()} - set(rows)
    assert not missing and None not in {row_of(p.relative_to(ROOT).as_posix(), rows) for p in shipped_files()}, \
        f"shipped files outside the table: {missing}"


# ------------------------------------------------------------------------------------------ the code


def test_imports_go_only_downward():
    rows = layout()
    bad = []
    for p in shipped_files():
        rel = p.relative_to(ROOT).as_posix()
        bad += layer_violations(rel, p.read_text(encoding="utf-8"), rows)
    assert not bad, "\n".join(bad)


def test_core_never_imports_bpy():
    rows = layout()
    bad = []
    for p in shipped_files():
        rel = p.relative_to(ROOT).as_posix()
        if rows[row_of(rel, rows)][0] <= CORE_LAST_LAYER:
            bad += [f"{rel}:{n}" for n in bpy_imports(p.read_text(encoding="utf-8"))]
    assert not bad, "the bpy-free core imports Blender: " + ", ".join(bad)


def test_no_module_over_450_lines():
    long_ = {p.relative_to(ROOT).as_posix(): n for p in shipped_files()
             if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long_, f"modules over {MAX_LINES} lines: {long_}"


def test_no_private_names_across_modules():
    bad = []
    for p in shipped_files():
        bad += private_reaches(p.relative_to(ROOT).as_posix(), p.read_text(encoding="utf-8"))
    assert not bad, "\n".join(bad)


# ------------------------------------------------------------------------------------------ the checks can fail


@pytest.mark.parametrize("rel, injected", [
    ("geometry/mesh.py", "from ..inference.checks import quality\n"),          # a low stage importing a high one
    ("rigging/body/parts.py", "from ...texturing.photo import fill\n"),        # sideways-up
    ("inference/photo/person.py", "def f():\n    from ..checks.quality import assess\n"),  # lazy, inside a function
    ("ui/panel.py", "from ..operators.base import JobOperator\n"),             # the old ui ↔ operators cycle
])
def test_layer_check_fails_on_an_upward_import(rel, injected):
    rows = layout()
    source = (ROOT / rel).read_text(encoding="utf-8")
    assert not layer_violations(rel, source, rows)
    assert layer_violations(rel, source + "\n" + injected, rows)


@pytest.mark.parametrize("rel", ["geometry/raster.py", "inference/builtin/path.py", "texturing/photo/fill.py"])
def test_bpy_check_fails_on_a_core_module_importing_bpy(rel):
    source = (ROOT / rel).read_text(encoding="utf-8")
    assert not bpy_imports(source)
    assert bpy_imports(source + "\ndef f():\n    import bpy\n")
    assert bpy_imports(source + "\nfrom mathutils import Matrix\n")


def test_private_check_fails_on_a_private_import():
    rel = "inference/photo/face_mesh.py"
    source = (ROOT / rel).read_text(encoding="utf-8")
    assert not private_reaches(rel, source)
    assert private_reaches(rel, source + "\nfrom .blazepose import _sigmoid\n")
    assert private_reaches(rel, source + "\nfrom . import blazepose\nx = blazepose._sigmoid\n")
