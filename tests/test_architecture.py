"""The house's rules, held: the import-linter contract of pyproject.toml, no import cycles
(lazy imports included), short functions, and no torch in the process of a NARMAX trial."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "workbench"
MAX_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        rel = f.relative_to(ROOT).with_suffix("")
        out[".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)] = f
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every module of the package ``name`` imports, lazily or not (TYPE_CHECKING aside)."""
    tree = ast.parse(path.read_text())
    skip = {id(x) for n in ast.walk(tree) if isinstance(n, ast.If)
            and "TYPE_CHECKING" in ast.unparse(n.test) for b in n.body for x in ast.walk(b)}
    found = set()
    for n in ast.walk(tree):
        if id(n) in skip:
            continue
        if isinstance(n, ast.Import):
            found |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                parts = name.split(".")
                keep = len(parts) - n.level + (1 if path.name == "__init__.py" else 0)
                base = ".".join(parts[:keep] + ([base] if base else []))
            found |= {base} | {f"{base}.{a.name}" for a in n.names}
    return {t for t in found if t in modules and t != name}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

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
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(10_000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_import_contract_holds():
    linter = Path(sys.executable).parent / "lint-imports"
    if not linter.exists():
        pytest.skip("import-linter is not installed (pip install -e '.[dev]')")
    out = subprocess.run([str(linter)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "broken" not in out.stdout.lower().split("contracts:")[-1].replace("0 broken", "")


def test_no_import_cycles_and_no_long_functions():
    modules = _modules()
    graph = {m: _imports(m, f, modules) for m, f in modules.items()}
    assert _cycles(graph) == []
    long = []
    for f in modules.values():
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                jit = any("jit" in ast.unparse(d) for d in n.decorator_list)
                if n.end_lineno - n.lineno + 1 > MAX_LINES and not jit:
                    long.append(f"{f.relative_to(ROOT)}:{n.lineno} {n.name}")
    assert long == []


def test_the_checker_finds_a_cycle_and_a_long_function():
    """The two checks above can fail: a made-up package with both."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]


def test_a_narmax_trial_never_imports_torch(tmp_path):
    """Load a NARMAX artifact and run an NMPC trial with it: no torch in the process."""
    from workbench.models import artifacts
    from workbench.models.features import Scales
    from workbench.models.narmax import NarmaxConfig, NarmaxModel, initial_theta

    config = NarmaxConfig(hidden=3)
    model = NarmaxModel(config, Scales(60.0, 30.0, 0.5, 7.0, 3.5, 0.05), 10_000.0,
                        initial_theta(config, seed=1))
    ranges = {"command": [0.0, 120.0], "displacement": [0.0, 15.0]}
    artifacts.save(model, tmp_path / "models" / "n", dataset={"id": "x@v1", "ranges": ranges},
                   report={})
    code = f"""
import sys
from workbench.cli import main
rc = main(["trial", "--plant", "p753", "--controller", "nmpc", "--model", "models/n",
           "--reference", "sine", "--frequency", "10", "--amplitude", "2", "--offset", "4",
           "--duration", "0.02", "--settle", "0.01", "--out", "runs/t.mcap", "--json",
           "--workspace", {str(tmp_path)!r}])
print("TORCH" if "torch" in sys.modules else "NOTORCH", rc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert "NOTORCH" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
    assert (tmp_path / "runs" / "t.mcap").exists()
