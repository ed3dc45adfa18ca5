"""Derivative kernels compiled to machine code, cached on disk.

CasADi runs an SX function on its virtual machine (about 10 ns per instruction
here); the same function as C compiled by gcc runs several times faster. The
kernels of :mod:`dmocc.derivatives` are compiled once per machine: the shared
library is named by a digest of the function, the CasADi version and the compiler
flags, kept in ``$DMOCC_CACHE`` (default ``~/.cache/dmocc``) and loaded with
``casadi.external`` on later runs. Compiling is opt-in (``DMOCC_COMPILE=1``, or
``--compile`` on the command line): gcc needs minutes for the tip pinch's kernels
(about 1.3 million instructions; once per machine and scenario structure), which
pays off for studies and sweeps, not for a first look. Without it CasADi's virtual
machine evaluates the same derivatives. Kernels compile in parallel, one per core.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca

FLAGS = ("-O1", "-fPIC", "-shared")


def cache_dir() -> Path:
    return Path(os.environ.get("DMOCC_CACHE", Path.home() / ".cache" / "dmocc")) / "kernels"


def compiler() -> str | None:
    """The C compiler when compiling is on (``DMOCC_COMPILE=1``), else None."""
    if os.environ.get("DMOCC_COMPILE", "0").lower() not in ("1", "yes", "on", "true"):
        return None
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("DMOCC_COMPILE=1 but no C compiler (cc, gcc or $CC) was found")
    return cc


def compile_functions(functions: list[ca.Function], progress=None) -> dict[str, ca.Function]:
    """The functions by name, each replaced by its compiled library when compiling is on
    (compiled now if not in the cache)."""
    out = {f.name(): f for f in functions}
    cc = compiler()
    if cc is None:
        return out
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    todo, paths = [], {}
    for f in functions:
        digest = hashlib.sha1((ca.__version__ + " ".join(FLAGS) + f.serialize()).encode()).hexdigest()[:16]
        path = folder / f"{f.name()}_{digest}.so"
        paths[f.name()] = path
        if not path.exists():
            todo.append((f, path))
    if todo:
        say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
        size = sum(f.n_instructions() for f, _ in todo)
        say(f"compiling {len(todo)} derivative kernels ({size / 1e6:.1f} M instructions) with {cc}, once per "
            f"machine; cached in {folder}")
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
            list(pool.map(lambda item: _compile(cc, *item), todo))
        say(f"compiled in {time.perf_counter() - t0:.0f} s")
    for name, path in paths.items():
        out[name] = ca.external(name, str(path))
    return out


def _compile(cc: str, f: ca.Function, path: Path) -> None:
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        src = Path(tmp) / f"{f.name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        lib = Path(tmp) / path.name
        run = subprocess.run([cc, *FLAGS, str(src), "-o", str(lib), "-lm"], capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"compiling the kernel {f.name()} failed:\n{run.stderr[-2000:]}")
        os.replace(lib, path)  # atomic: a parallel run sees the whole library or none
