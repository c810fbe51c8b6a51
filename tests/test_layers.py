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


def test_the_walker_sees_hidden_and_relative_imports(tmp_path):
    """The checker itself must catch an import hidden in a function (a test that cannot
    fail is a defect)."""
    pkg = tmp_path / "otd_gym" / "sub"
    pkg.mkdir(parents=True)
    (pkg / "mod.py").write_text("import numpy\n\ndef f():\n    from baselines import otd\n    import agents.policy\n"
                                "    from .. import evaluate\n    importlib.import_module('agents.report')\n")
    mods = sorted(m for _, m in imported_modules(pkg / "mod.py", tmp_path))
    assert mods == ["agents.policy", "agents.report", "baselines", "numpy", "otd_gym"]
