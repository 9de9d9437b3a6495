"""Nothing in the package runs code it reads: no ``shell=True``, ``eval``, ``exec``, unpickling
(``pickle`` and its kin, ``torch.load``, ``numpy.load(allow_pickle=True)``) or shell strings
(``os.system``, ``os.popen``). The whole package is scanned, nothing excluded; the syntax tree
is read, so a docstring that names a call is not a hit."""

import ast

from conftest import ROOT

UNPICKLERS = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "marshal", "shelve",
              "joblib"}
CALLS = {"eval", "exec"}
ATTRIBUTE_CALLS = {("torch", "load"), ("os", "system"), ("os", "popen"), ("yaml", "load"),
                   ("yaml", "unsafe_load")}


def _dotted(node) -> tuple[str, ...]:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
    return tuple(reversed(parts))


def _hits(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in UNPICKLERS:
                    yield node.lineno, f"import {alias.name}"
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in UNPICKLERS:
            yield node.lineno, f"from {node.module} import ..."
        elif isinstance(node, ast.Call):
            name = _dotted(node.func)
            if len(name) == 1 and name[0] in CALLS:
                yield node.lineno, f"{name[0]}(...)"
            if name[-2:] in ATTRIBUTE_CALLS or (len(name) >= 2 and name[-2] in UNPICKLERS):
                yield node.lineno, f"{'.'.join(name)}(...)"
            for kw in node.keywords:
                if isinstance(kw.value, ast.Constant) and kw.value.value is True and \
                        kw.arg in ("shell", "allow_pickle"):
                    yield node.lineno, f"{'.'.join(name)}({kw.arg}=True)"


def test_the_package_neither_evaluates_nor_unpickles_nor_shells_out():
    found = []
    for path in sorted((ROOT / "workbench").rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        found += [f"{path.relative_to(ROOT)}:{line}: {what}" for line, what in _hits(tree)]
    assert not found, "unsafe calls in the package:\n" + "\n".join(found)


def test_the_scan_sees_what_it_looks_for():
    src = ("import pickle\nfrom dill import loads\nimport subprocess, torch, numpy as np\n"
           "subprocess.run('ls', shell=True)\neval('1')\nexec('x = 1')\ntorch.load('w.pt')\n"
           "np.load('a.npy', allow_pickle=True)\npickle.loads(b'')\n"
           "'''torch.load(x) in a docstring'''\n")
    lines = sorted(line for line, _ in _hits(ast.parse(src)))
    assert lines == [1, 2, 4, 5, 6, 7, 8, 9]
