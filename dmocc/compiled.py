"""The OCP's kernels (constraints and their derivatives) compiled to machine code, cached on disk.

CasADi runs an SX function on its virtual machine (about 10 ns per instruction
here); the same function as C compiled by gcc runs several times faster. The
kernels of :mod:`dmocc.derivatives` are compiled once per machine, for its
processor (``-march=native``): the shared library is named by a digest of the
function, the CasADi version, the compiler's ``--version`` line, the processor
and the flags, kept in ``$DMOCC_CACHE`` (default ``~/.cache/dmocc``) and loaded
with ``casadi.external`` on later runs. Compiling is opt-in (``DMOCC_COMPILE=1``, or
``--compile`` on the command line): gcc needs minutes for the tip pinch's kernels
(about 1.3 million instructions; once per machine and scenario structure), which
pays off for studies and sweeps, not for a first look. Without it CasADi's virtual
machine evaluates the same derivatives. Kernels compile in parallel, one per core, and in
the background (``compile_functions``; the optimised ones at the lowest priority, one batch at
a time per machine): the first solves run on the virtual machine, then on quick (-O0)
libraries, then on the optimised ones, a program building its solver again
whenever better libraries have appeared (``Kernels.ready``). ``DMOCC_COMPILE_WAIT=1``
compiles the optimised libraries before solving instead.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

import casadi as ca

# -O1: gcc's -O2 took 5 min on the largest kernel (the hand's DEL rows with contacts, 5 MB of C)
# against 1 min, and evaluated it in 0.20 ms against 0.22 ms; -march=native took it to 0.15 ms
# at the same compile time (-O3 -march=native: 7 min, 0.25 ms). The libraries are built on the
# machine that runs them, and named by the processor too (``_compiler_identity``).
FLAGS = ("-O1", "-march=native", "-fPIC", "-shared")
# The quick libraries, built first in the background: -O0 compiled the tip pinch's largest
# kernel (the rest of the program's Hessian, 6.5 MB of C) in 17 s against 173 s at -O1, and the
# hand's DEL Hessian in 8 s against 35 s; they ran in 1.22 and 0.76 ms against 0.77 and 0.30 ms.
QUICK_FLAGS = ("-O0", "-fPIC", "-shared")


@functools.lru_cache(maxsize=None)
def _native_target(cc: str) -> str | None:
    """What ``-march=native`` stands for with this compiler (``-march=znver3``; gcc and
    clang print it for ``-### -E -``), or None where the compiler does not take the flag."""
    probe = subprocess.run([cc, "-march=native", "-###", "-E", "-"], input="", capture_output=True, text=True)
    if probe.returncode != 0:
        return None
    return " ".join(sorted(set(re.findall(r'-march=(?!native)[\w.-]+|-target-cpu"? "?[\w.-]+', probe.stderr))))


def _flags(cc: str) -> tuple[str, ...]:
    """``FLAGS``, without ``-march=native`` where the compiler does not take it."""
    return FLAGS if _native_target(cc) is not None else tuple(f for f in FLAGS if f != "-march=native")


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


class Kernels(dict):
    """Functions by name, each from the best library the cache has: optimised (``FLAGS``),
    else quick (``QUICK_FLAGS``), else on CasADi's virtual machine while its libraries are
    being built. ``pending``: some function is not on its optimised library yet; ``ready()``:
    a better library is now in the cache for every function that is on the virtual machine
    or on a quick library (a program then builds its solver again, ``dmocc.program``)."""

    def __init__(self, functions: dict, waiting: list[tuple[Path, ...]] = ()):
        super().__init__(functions)
        self.waiting = list(waiting)  # per function not on its optimised library: the libraries that improve it

    @property
    def pending(self) -> bool:
        return bool(self.waiting)

    def ready(self) -> bool:
        return self.pending and all(any(p.exists() for p in better) for better in self.waiting)


def compile_functions(specs: list[tuple[str, str, Callable[[], ca.Function]]], progress=None,
                      background: bool | None = None) -> Kernels:
    """Functions by name from ``(name, digest, build)`` triples: ``build()`` forms the SX
    function; with compiling on, the compiled library named by ``digest`` (of whatever the
    function is formed from) is loaded from the cache, and built first if missing, so a
    cached kernel is never formed again.

    ``background`` (default: on unless ``DMOCC_COMPILE_WAIT=1``): the missing libraries are
    built in two stages while the functions run on the virtual machine: quick ones (-O0, a
    tenth of the compile time, 1.6-2.5 times the run time of the optimised ones) on threads of
    this process, then the optimised ones by compiler processes that outlive it (their
    sources and a build script under the cache's ``.build-*`` folders). Without background,
    the optimised libraries are built before returning."""
    cc = compiler()
    if cc is None:
        return Kernels({name: build() for name, _, build in specs})
    if background is None:
        background = os.environ.get("DMOCC_COMPILE_WAIT", "0").lower() not in ("1", "yes", "on", "true")
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    best, quick = (_library_paths(cc, folder, specs, flags) for flags in (_flags(cc), QUICK_FLAGS))
    missing = {name: build() for name, _, build in specs if not best[name].exists()}
    say = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if missing and not background:
        _build_libraries(cc, [(missing[n], best[n]) for n in missing], _flags(cc), folder, say, "")
        missing = {}
    if not missing:
        return Kernels({name: ca.external(name, str(path)) for name, path in best.items()})
    sources = _sources(missing, best, folder)
    no_quick = [n for n in missing if not quick[n].exists()]
    if no_quick:
        job = [(missing[n], quick[n], sources[n]) for n in no_quick]
        threading.Thread(target=_quick_then_best, args=(cc, job, [(best[n], sources[n]) for n in missing], folder, say),
                         name="dmocc-compile", daemon=False).start()
    else:
        _launch_best(cc, [(best[n], sources[n]) for n in missing], folder, say)
    functions, waiting = {}, []
    for name in best:
        if name not in missing:
            functions[name] = ca.external(name, str(best[name]))
        elif quick[name].exists():
            functions[name], _ = ca.external(name, str(quick[name])), waiting.append((best[name],))
        else:
            functions[name], _ = missing[name], waiting.append((quick[name], best[name]))
    return Kernels(functions, waiting)


def _library_paths(cc: str, folder: Path, specs, flags: tuple[str, ...]) -> dict[str, Path]:
    tag = hashlib.sha1((ca.__version__ + _compiler_identity(cc) + " ".join(flags)).encode()).hexdigest()[:6]
    return {name: folder / f"{name}_{digest[:16]}_{tag}.so" for name, digest, _ in specs}


def _sources(functions: dict[str, ca.Function], libraries: dict[str, Path], folder: Path) -> dict[str, Path]:
    """The C source of each function, in the build folder of its optimised library."""
    out = {}
    for name, f in functions.items():
        build = folder / f".build-{libraries[name].stem}"
        build.mkdir(exist_ok=True)
        src = build / f"{name}.c"
        if not src.exists():
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cg.add(f)
            cg.generate(str(build) + os.sep)
        out[name] = src
    return out


def _quick_then_best(cc: str, quick_job: list, best_job: list, folder: Path, say) -> None:
    try:
        _build_libraries(cc, [(f, lib) for f, lib, _ in quick_job], QUICK_FLAGS, folder, say, "quick (-O0) ",
                         sources={lib: src for _, lib, src in quick_job})
    except Exception as err:  # the functions stay on the virtual machine
        say(f"building the quick libraries failed; the kernels stay on the virtual machine: {err}")
    _launch_best(cc, best_job, folder, say)


def _build_libraries(cc: str, todo: list[tuple[ca.Function, Path]], flags: tuple[str, ...], folder: Path, say,
                     kind: str, sources: dict | None = None) -> None:
    """Compile ``todo`` (function, library) on one thread per core, with a line per kernel."""
    size = sum(f.n_instructions() for f, _ in todo)
    say(f"compiling {len(todo)} {kind}kernels ({size / 1e6:.1f} M instructions) with {cc}, once per machine; "
        f"cached in {folder}")
    t0, done = time.perf_counter(), 0
    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        futures = {pool.submit(_compile, cc, f, path, flags, (sources or {}).get(path)): f for f, path in todo}
        for k, fut in enumerate(as_completed(futures), 1):
            fut.result()
            f = futures[fut]
            done += f.n_instructions()
            elapsed = time.perf_counter() - t0
            # the ETA in proportion to the instructions left (compile time grows with them)
            say(f"  kernel {k}/{len(todo)} {f.name()} ({f.n_instructions() / 1e3:.0f} k instructions) "
                f"done; {elapsed:.0f} s so far, ETA {elapsed * (size - done) / max(done, 1):.0f} s")
    say(f"compiled in {time.perf_counter() - t0:.0f} s")


# a build folder younger than this is taken for a build in flight (of this or another process)
_BUILD_STALE = 3 * 3600.0


def _background_prefix(folder: Path) -> list[str]:
    """The command prefix of the background builds: the lowest CPU priority, so that they take
    only the time the solves leave, and one batch at a time on the machine (``flock`` on
    ``folder/.build.lock``). A sweep or a study that meets a new problem structure per case
    starts a batch per structure; on the 2-core machine five compilers beside two solves slowed
    those several-fold (a five-digit grasp's J0 of the robustness study took 1745 s, 2026-12-24).
    The priority is set twice: ``nice -n 19``, and the nice value of the builds' session's
    scheduling group (``/proc/self/autogroup``), without which Linux's autogroup scheduling
    shares the processor between sessions whatever their processes' nice values (measured:
    niced compilers in their own session still took 55 % of a core each beside two solves at
    28 %). Each tool is left out where the system does not have it."""
    prefix = ["sh", "-c", 'echo 19 > /proc/self/autogroup 2>/dev/null; exec "$@"', "sh"]
    prefix += ["nice", "-n", "19"] if shutil.which("nice") else []
    return prefix + (["flock", str(folder / ".build.lock")] if shutil.which("flock") else [])


def _launch_best(cc: str, todo: list[tuple[Path, Path]], folder: Path, say) -> None:
    """Start the optimised builds of ``todo`` (library, its C source) as compiler processes
    detached from this one (one per core at a time, at the lowest priority, after any batch
    already running: :func:`_background_prefix`): each compiles its build folder's source into a
    temporary library in the cache, removes the folder, then moves the library to its name. A
    build already in flight (a build script in a young folder) is not started again."""
    flags = " ".join(_flags(cc))
    scripts = []
    for lib, src in todo:
        script = src.parent / "build.sh"
        if lib.exists() or (script.exists() and time.time() - script.stat().st_mtime < _BUILD_STALE):
            continue
        # the build folder goes before the library appears: whoever sees the library sees no build in flight
        tmp = folder / f".{lib.name}.part"  # not *.so: counting the cache's libraries (dmocc.bench) skips it
        script.write_text(f'if "{cc}" {flags} "{src}" -o "{tmp}" -lm; then rm -rf "{src.parent}"; mv -f "{tmp}" "{lib}"; '
                          f'else rm -rf "{src.parent}" "{tmp}"; fi\n')
        scripts.append(str(script))
    if not scripts:
        return
    say(f"compiling {len(scripts)} optimised kernels ({' '.join(_flags(cc))}) in the background, in "
        f"processes that outlive this one; a later solve loads them from {folder}")
    # the list of scripts on the builder's standard input, from a file unlinked once it is open:
    # nothing here waits for the builds (they go on after this process ends)
    fd, jobs = tempfile.mkstemp(prefix=".build-jobs-", dir=folder)
    with os.fdopen(fd, "wb") as f:
        f.write("\0".join(scripts).encode())
    with open(jobs, "rb") as f:
        subprocess.Popen([*_background_prefix(folder), "xargs", "-0", "-n", "1", "-P", str(max(1, os.cpu_count() or 1)),
                          "sh"], stdin=f, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    os.unlink(jobs)


@functools.lru_cache(maxsize=None)
def _compiler_identity(cc: str) -> str:
    """The first line of ``cc --version`` and the processor ``-march=native`` stands for there
    (a new compiler, or a cache shared with another processor, gets new libraries)."""
    out = subprocess.run([cc, "--version"], capture_output=True, text=True)
    version = (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else cc
    return f"{version} {_native_target(cc) or ''}".strip()


def _compile(cc: str, f: ca.Function, path: Path, flags: tuple[str, ...] | None = None,
             source: Path | None = None) -> None:
    """Compile ``f`` (or its C ``source``, when written already) into the library ``path``."""
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        if source is None:
            source = Path(tmp) / f"{f.name()}.c"
            cg = ca.CodeGenerator(source.name, {"with_header": False})
            cg.add(f)
            cg.generate(tmp + os.sep)
        lib = Path(tmp) / path.name
        run = subprocess.run([cc, *(flags or _flags(cc)), str(source), "-o", str(lib), "-lm"], capture_output=True,
                             text=True)
        if run.returncode != 0:
            raise RuntimeError(f"compiling the kernel {f.name()} failed:\n{run.stderr[-2000:]}")
        os.replace(lib, path)  # atomic: a parallel run sees the whole library or none
