"""The package's layout holds: small modules, no import cycles, lazy imports only for
optional dependencies, and a core that works without torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "kalicalib"
MAX_LINES = 400
# what may be imported inside a function: optional dependencies, and the modules that need them
LAZY_OK = {"torch.utils.tensorboard", ".source"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _target(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute name of what ``node`` (in ``module``) imports from."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _import_graph() -> dict[str, set[str]]:
    """Module → the kalicalib modules it imports at module level."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        edges = set()
        for node in ast.parse(path.read_text()).body:
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _target(name, path, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            edges |= {t for t in targets if t in modules and t != name}
        graph[name] = edges
    return graph


def test_no_module_is_over_400_lines():
    sizes = {name: len(path.read_text().splitlines()) for name, path in _modules().items()}
    assert {n: s for n, s in sizes.items() if s > MAX_LINES} == {}


def test_the_imports_have_no_cycle():
    graph = _import_graph()
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                # a package importing its own submodules is no cycle; a submodule importing
                # back into its package's __init__ would be
                cycle = path[path.index(nxt):] + [nxt]
                if not all(b.startswith(a + ".") for a, b in zip(cycle, cycle[1:])):
                    pytest.fail(f"import cycle: {' -> '.join(cycle)}")
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_function_level_imports_are_only_for_optional_dependencies():
    found = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Import):
                        found += [(name, a.name) for a in sub.names]
                    elif isinstance(sub, ast.ImportFrom):
                        found.append((name, "." * sub.level + (sub.module or "")))
    assert [f for f in found if f[1] not in LAZY_OK] == []


def test_the_core_imports_and_the_cli_starts_without_torch():
    code = """
import sys
sys.modules["torch"] = None  # as if torch were not installed
import kalicalib
from kalicalib import Camera, FIBA, PAPER_GRID, Registrar, Registration, RegistrationConfig
from kalicalib.network.config import NetConfig
from kalicalib.network.meta import ModelMeta, bundled_weights_path
from kalicalib.registration import register_heatmaps
from kalicalib.synthetic import SyntheticRenderer
from kalicalib.cli import main
assert NetConfig().n_channels == PAPER_GRID.n_channels
assert main(["evaluate", "--help"]) == 0
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "SystemExit: 0" in done.stderr or done.returncode == 0, done.stderr[-2000:]
    code = 'import sys; sys.modules["torch"] = None; from kalicalib.cli import main; ' \
           'raise SystemExit(main(["export", "--onnx", "x.onnx"]))'
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.count("\n") == 1 and "torch" in done.stderr, done.stderr
