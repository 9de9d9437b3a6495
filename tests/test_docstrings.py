"""Issue 17's documentation rule, held: every public function and class of the documented
packages has a docstring, the methods a user calls on a public class have one too, and a
function that takes a value named with a unit (``command_v``, ``t_ns``, ``rate_hz``) or a
signal (``u``, ``y``) says what it is in a numpydoc ``Parameters`` section."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("models", "logs", "datasets", "plants", "control")
# Files other branches were editing when this test was written: each leaves the list as it
# gains its docstrings (the last test fails once one of them needs no exemption).
PENDING = ("workbench/plants/pea.py",)
USER_METHODS = {"simulate", "predict", "step", "fit", "read", "frame", "open", "create",
                "reset", "write", "close", "split", "verify", "resolve", "publish"}
UNIT_SUFFIXES = ("_v", "_um", "_s", "_ns", "_hz", "_kg", "_n")
SIGNALS = {"u", "y"}
# A method that implements one of these protocols' methods is documented there (numpydoc's
# convention: an override inherits its docstring), unless it says more of its own.
PROTOCOLS = {"ControllerBase", "Controller", "PlantBase", "SteppedPlant", "Plant"}


def _public(node) -> bool:
    return isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_")


def _needs_parameters(fn: ast.FunctionDef) -> list[str]:
    args = fn.args.posonlyargs + fn.args.args + fn.args.kwonlyargs
    return [a.arg for a in args if a.arg in SIGNALS or a.arg.endswith(UNIT_SUFFIXES)]


def problems(source: str, where: str) -> list[str]:
    """Each missing docstring or ``Parameters`` section of one module's source, named."""
    out = []

    def check(node, name: str) -> None:
        doc = ast.get_docstring(node)
        if not doc:
            out.append(f"{where}:{node.lineno} {name} has no docstring")
        elif isinstance(node, ast.FunctionDef) and _needs_parameters(node) \
                and "Parameters\n----------" not in doc:
            out.append(f"{where}:{node.lineno} {name} takes {', '.join(_needs_parameters(node))}"
                       " but its docstring has no numpydoc Parameters section")

    for node in filter(_public, ast.parse(source).body):
        check(node, node.name)
        if isinstance(node, ast.ClassDef):
            implements = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases} \
                & PROTOCOLS
            for m in node.body:
                if implements and isinstance(m, ast.FunctionDef) and not ast.get_docstring(m) \
                        and m.name in ("reset", "step", "simulate", "close"):
                    continue
                if isinstance(m, ast.FunctionDef) and m.name in USER_METHODS:
                    check(m, f"{node.name}.{m.name}")
    return out


def _files() -> list[Path]:
    return sorted(f for p in PACKAGES for f in (ROOT / "workbench" / p).rglob("*.py")
                  if f.relative_to(ROOT).as_posix() not in PENDING)


def test_every_public_function_and_class_is_documented():
    found = [p for f in _files() for p in problems(f.read_text(), f.relative_to(ROOT))]
    assert found == [], "\n".join(found)


def test_the_checker_finds_each_kind_of_gap():
    """The check above can fail: a made-up module with one of each gap, and a clean one."""
    source = '''
def bare(x): pass
def _private(x): pass
def unit(command_v):
    """Apply a command."""
class Model:
    """A model."""
    def simulate(self, u): pass
    def helper(self): pass
def documented(u, t_ns):
    """Run.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Command, V.
    t_ns : int
        Time, ns.
    """
'''
    assert problems(source, "m.py") == [
        "m.py:2 bare has no docstring",
        "m.py:4 unit takes command_v but its docstring has no numpydoc Parameters section",
        "m.py:8 Model.simulate has no docstring",
    ]


def test_pending_files_still_exist_and_still_need_the_exemption():
    """An exemption outlives its reason: once a pending file is documented, drop it above."""
    for rel in PENDING:
        path = ROOT / rel
        assert path.exists(), f"{rel} is gone: remove it from PENDING"
        assert problems(path.read_text(), rel), f"{rel} is documented now: remove it from PENDING"
