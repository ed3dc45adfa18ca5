"""The packages import one way (issue 29): hand models -> mechanics -> the program layer ->
grasp analysis (quality, synergies) -> the OCP -> studies -> views -> the command line. Read
from the sources (every import, at module level or inside a function), so that an import
hidden in a function to dodge a cycle counts too."""

import ast
import fnmatch
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hand_models", "dmocc", "quality", "synergies")

# (layer, module patterns), lowest first; a module may import its own layer and the ones below
LAYERS = [
    ("hand models", ["hand_models.*"]),
    ("mechanics", ["dmocc.results", "dmocc.extras", "dmocc.lagrangian", "dmocc.contacts", "dmocc.simulate", "dmocc.checks"]),
    ("program", ["dmocc.program", "dmocc.derivatives", "dmocc.compiled", "dmocc.polish"]),
    ("grasp analysis", ["quality.*", "synergies.santello", "synergies.closure"]),
    ("ocp", ["dmocc.schema", "dmocc.scenario", "dmocc.ocp.*", "dmocc.solution", "dmocc.audit",
             "dmocc.contact_audit", "dmocc.refine", "dmocc.synergy_ocp"]),
    ("studies", ["dmocc.study", "dmocc.runner", "dmocc.thumb_workspace", "synergies.sweep"]),
    ("views", ["dmocc.viewer", "dmocc.plots", "dmocc.report", "dmocc.meshcat_server"]),
    ("application", ["dmocc.cli", "dmocc.bench", "dmocc.__main__"]),
]


def _modules() -> dict[str, Path]:
    """Every module of the packages by dotted name (a package's ``__init__`` is the package
    itself; the package inits only re-export, and are left out of the layers)."""
    out = {}
    for package in PACKAGES:
        folder = ROOT / ("urdf" if package == "hand_models.urdf" else package)
        for path in folder.rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                continue
            out[".".join(parts)] = path
    return out


def _layer(module: str) -> int:
    for i, (_, patterns) in enumerate(LAYERS):
        if any(fnmatch.fnmatch(module, p) or module == p.rstrip(".*") for p in patterns):
            return i
    raise AssertionError(f"{module} is in no layer of tests/test_layers.py")


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules a file imports (``from a import b`` counts as ``a.b`` when that is
    a module, else as ``a``; imports of a package itself are of its ``__init__``, not counted)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                     for a in node.names]
        found |= {n for n in names if n in modules}
    return found


def test_every_module_has_a_layer():
    for module in _modules():
        _layer(module)


def test_no_module_imports_a_layer_above_its_own():
    modules = _modules()
    upward = []
    for module, path in modules.items():
        for imported in _imports(path, set(modules)):
            if _layer(imported) > _layer(module):
                upward.append(f"{module} ({LAYERS[_layer(module)][0]}) imports {imported} "
                              f"({LAYERS[_layer(imported)][0]})")
    assert not upward, "\n".join(sorted(upward))


def test_the_imports_have_no_cycle():
    modules = _modules()
    graph = {m: _imports(p, set(modules)) for m, p in modules.items()}
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                cycles.append(" -> ".join(stack[stack.index(n):] + [n]))
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(cycles)


def test_importing_the_packages_loads_no_viewer_plotting_or_cluster_package():
    """A library user's ``import dmocc, quality, synergies, hand_models`` stays light: meshcat,
    matplotlib, Dask, tornado and Pillow load only where a command uses them."""
    import subprocess
    import sys

    code = ("import sys; import dmocc, quality, synergies, hand_models; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'meshcat', 'matplotlib', 'dask', 'distributed', 'tornado', 'PIL', 'zmq', 'pyarrow'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_missing_optional_part_is_named_with_its_extra(tip_pinch_j0, tmp_path, capsys, monkeypatch):
    """Without meshcat (the 'viewer' extra) ``dmocc export-html`` exits 2 and names the extra
    that installs it, with no traceback; a study's catalogue is written without pyarrow."""
    import importlib

    import dmocc.extras as extras
    from dmocc.cli import main

    real = importlib.import_module

    def without(name, *args):
        if name.split(".")[0] in ("meshcat", "pyarrow"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *args)

    monkeypatch.setattr(extras.importlib, "import_module", without)
    _, sol = tip_pinch_j0
    sol.save(tmp_path / "J0")
    assert main(["export-html", str(tmp_path / "J0"), "-o", str(tmp_path / "j0.html")]) == 2
    err = capsys.readouterr().err
    assert "needs meshcat" in err and "pip install 'dmocc-hand[viewer]'" in err and "Traceback" not in err
    assert not extras.available("pyarrow") and extras.available("numpy")
