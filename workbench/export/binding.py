"""The Python binding of an export: the generated C compiled with the system C compiler
through cffi (API mode: the compiler lays out the structs, calls cost ~0.1 µs), and loaded
into this process.

The binding compiles the export's units with the host helpers (`host/wb_host.c`: replay of
recorded inputs and per-step timing inside C). Flags: ``-O3 -march=native -ffp-contract=off
-fno-math-errno``: this machine's instruction set (the binding runs here only; a target's
build picks its own: the folder's README) and sqrt without errno, the NMPC step 1.25× faster
than at ``-O2`` with the same bits; no contraction into fused multiply-adds, which would change
the last bits against numba (which never fuses), and the verification's open-loop replay
amplifies any last-bit difference far past its 1e-9 bound (`docs/export.md`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import os
import shlex
import shutil
import sysconfig
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from workbench.errors import ConfigError, WorkbenchError
from workbench.export.cgen import Generated

FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno")
_COUNTER = itertools.count()


class CompilerMissing(ConfigError):
    """No C compiler where the binding needs one."""


class CompileFailed(WorkbenchError, RuntimeError):
    """The generated C did not compile (a bug of the generator: it is reported as such)."""


@dataclass
class Binding:
    lib: object
    ffi: object
    top: str
    precision: str
    compiler: str
    seconds: float

    @property
    def dtype(self) -> str:
        return "float64" if self.precision == "double" else "float32"


NO_COMPILE = "or pass --no-compile to write the C sources alone, unverified"


def compiler(instead: str = NO_COMPILE) -> str:
    """The C compiler cffi will run: ``$CC``, else the one Python was built with; ``instead``
    ends the refusal's message (what to do without one)."""
    spec = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    where = "$CC" if os.environ.get("CC") else "Python's build configuration"
    words = shlex.split(spec)
    exe = words[0] if words else "cc"
    if shutil.which(exe) is None:
        raise CompilerMissing(
            f"no C compiler: {exe!r} (named by {where}) is not installed or not on PATH; "
            f"install one (e.g. apt-get install gcc) or set CC, {instead}")
    return exe


def _cdef(gen: Generated) -> str:
    real = "double" if gen.precision == "double" else "float"
    top = gen.top
    if top == "narmax":
        return (f"typedef {real} wb_real;\n"
                "void wb_host_free_run(long n, const wb_real *u_v, wb_real *y_um, "
                "double *step_ns);\n")
    return (f"typedef {real} wb_real;\ntypedef struct {{ ...; }} wb_{top};\n"
            f"void wb_{top}_reset(wb_{top} *c, wb_real measurement_um, wb_real command_v);\n"
            f"wb_real wb_{top}_step(wb_{top} *c, const wb_real *reference_um, "
            "wb_real measurement_um);\n"
            f"void wb_{top}_internals(const wb_{top} *c, wb_real *out);\n"
            f"void wb_host_replay(wb_{top} *c, long n, const wb_real *reference_um, "
            "const wb_real *measurement_um, wb_real *command_v, wb_real *internals, "
            "double *step_ns);\n")


@contextlib.contextmanager
def _captured(path: Path):
    """The compiler writes to the process's stderr and stdout: keep them in a file."""
    saved = [os.dup(1), os.dup(2)]
    with open(path, "wb") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def build(gen: Generated, folder: Path, instead: str = NO_COMPILE) -> Binding:
    """Compile ``folder`` (where ``gen``'s files are written) into a module and load it."""
    import cffi

    cc = compiler(instead)
    ffi = cffi.FFI()
    ffi.cdef(_cdef(gen))
    name = f"_wb_{gen.top}_{gen.digest()[:12]}_{os.getpid()}_{next(_COUNTER)}"
    folder = Path(folder).resolve()
    ffi.set_source(name, '#include "wb_host.h"\n',
                   sources=[str(folder / s) for s in gen.sources] + [str(folder / "host" /
                                                                         "wb_host.c")],
                   include_dirs=[str(folder), str(folder / "host")],
                   extra_compile_args=list(FLAGS), libraries=["m"])
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="wb-cffi-") as tmp:
        log = Path(tmp) / "compiler.log"
        try:
            with _captured(log):
                so = ffi.compile(tmpdir=tmp, verbose=False)
        except Exception as exc:  # setuptools' CompileError, LinkError, cffi's errors
            text = log.read_text(errors="replace").strip() if log.exists() else ""
            first = next((line for line in text.splitlines() if "error" in line), text[:300])
            raise CompileFailed(f"the generated C did not compile with {cc}: "
                                f"{first or type(exc).__name__ + ': ' + str(exc)}") from exc
        spec = importlib.util.spec_from_file_location(name, so)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)  # loaded: the file may go with the folder
    return Binding(module.lib, module.ffi, gen.top, gen.precision, cc,
                   time.perf_counter() - started)
