"""The data layer's imports run one way: no cycle between its modules, none hidden in a function,
and importing ``segtrack.data`` leaves torch out (the tracker and ``segtrack stats`` need none)."""

from __future__ import annotations

import ast
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "segtrack" / "data"


def _segtrack_imports(tree: ast.AST) -> list[ast.ImportFrom | ast.Import]:
    found: list[ast.ImportFrom | ast.Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("segtrack"):
            found.append(node)
        elif isinstance(node, ast.Import) and any(a.name.startswith("segtrack") for a in node.names):
            found.append(node)
    return found


def test_no_segtrack_import_inside_a_function() -> None:
    inside = []
    for path in sorted(DATA.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top_level = {id(n) for n in tree.body}
        inside += [f"{path.name}:{n.lineno}" for n in _segtrack_imports(tree) if id(n) not in top_level]
    assert inside == []


def test_data_modules_form_no_cycle() -> None:
    graph: dict[str, set[str]] = {}
    for path in sorted(DATA.glob("*.py")):
        if path.name == "__init__.py":
            continue
        deps = set()
        for node in _segtrack_imports(ast.parse(path.read_text(encoding="utf-8"))):
            module = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
            if module and module.startswith("segtrack.data."):
                deps.add(module.split(".")[2])
        graph[path.stem] = deps
    assert "validation" in graph["mots_txt"] and "mots_txt" not in graph["validation"]
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as err:
        raise AssertionError(f"import cycle in segtrack/data: {err.args[1]}") from None
    assert set(order) >= set(graph)


def test_importing_the_data_layer_leaves_torch_out() -> None:
    code = (
        "import sys, segtrack.data, segtrack.data.stats; "
        "segtrack.data.read_mots_txt, segtrack.data.validate_sequence; "
        "print('torch' in sys.modules, 'cv2' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
