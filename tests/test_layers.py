"""The package stack runs one way: otd_gym <- baselines <- agents <- command lines.

Every import statement of every module is read from its syntax tree (module level and
inside functions, ``import x`` and ``from x import y``, relative imports resolved), so an
import hidden in a function counts like any other."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# package -> the packages of this project it must never import
FORBIDDEN = {"otd_gym": ("baselines", "agents"), "baselines": ("agents",)}


def imported_modules(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, module) of every import in the file at ``path`` (a module under ``root``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = list(path.relative_to(root).with_suffix("").parts[:-1])  # the module's package
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
            out.append((node.lineno, str(node.args[0].value)))
    return out


def wrong_way_edges() -> list[str]:
    bad = []
    for package, forbidden in FORBIDDEN.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            for line, mod in imported_modules(path):
                top = mod.split(".")[0]
                if top in forbidden:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    return bad


def test_no_module_imports_a_layer_above_it():
    assert wrong_way_edges() == []


def import_graph(package: str = "agents", root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the modules of ``package`` it imports (anywhere in the file)."""
    graph: dict[str, set[str]] = {}
    for path in sorted((root / package).rglob("*.py")):
        mod = ".".join(path.relative_to(root).with_suffix("").parts)
        mod = mod.removesuffix(".__init__")
        graph[mod] = {m for _, m in imported_modules(path, root) if m.split(".")[0] == package and m != mod}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle of the graph, each once (a depth-first search from each module)."""
    cycles: set[tuple[str, ...]] = set()

    def walk(node: str, path: list[str]) -> None:
        for nxt in graph.get(node, ()):
            if nxt == path[0]:
                i = path.index(min(path))
                cycles.add(tuple(path[i:] + path[:i]))
            elif nxt not in path and nxt > path[0]:
                walk(nxt, path + [nxt])

    for start in graph:
        walk(start, [start])
    return [list(c) for c in sorted(cycles)]


def test_the_residual_reads_the_planner_and_neither_is_in_an_import_circle():
    """agents.residual builds on agents.planner (the planner target); the planner, its agents
    aside (they live in agents.residual), imports no residual, directly or round a circle."""
    graph = import_graph("agents")
    assert "agents.planner" in graph["agents.residual"]
    assert not any(m.startswith("agents.residual") for m in graph["agents.planner"])
    assert [c for c in import_cycles(graph) if {"agents.planner", "agents.residual"} & set(c)] == []


def test_the_cycle_finder_finds_a_circle(tmp_path):
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []
    pkg = tmp_path / "agents"  # the circle agents.planner and agents.residual had, one import in a function
    pkg.mkdir()
    (pkg / "residual.py").write_text("from agents.planner import Planner\n")
    (pkg / "planner.py").write_text("def agent():\n    from agents.residual import Residual\n")
    assert import_cycles(import_graph("agents", tmp_path)) == [["agents.planner", "agents.residual"]]


def test_the_walker_sees_hidden_and_relative_imports(tmp_path):
    """The checker itself must catch an import hidden in a function (a test that cannot
    fail is a defect)."""
    pkg = tmp_path / "otd_gym" / "sub"
    pkg.mkdir(parents=True)
    (pkg / "mod.py").write_text("import numpy\n\ndef f():\n    from baselines import otd\n    import agents.policy\n"
                                "    from .. import evaluate\n    importlib.import_module('agents.report')\n")
    mods = sorted(m for _, m in imported_modules(pkg / "mod.py", tmp_path))
    assert mods == ["agents.policy", "agents.report", "baselines", "numpy", "otd_gym"]
