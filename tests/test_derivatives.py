"""Structured derivatives (dmocc.derivatives): the assembled Hessian of the Lagrangian and
constraint Jacobian against CasADi's own on the inlined graph and against finite
differences on the tip pinch; compiled kernels against the virtual machine."""

import os
import shutil
import time

import casadi as ca
import numpy as np
import pytest

from dmocc.program import MathematicalProgram

N = 12


def _pendulum(keep_calls: bool) -> MathematicalProgram:
    """A swing-up of a pendulum in DEL form: the node residual is one function called at
    every node on slices of the variables and the time step T / N (affine)."""
    prog = MathematicalProgram("pendulum")
    th = prog.new_variables("theta", (N + 1,), -4.0, 4.0, np.linspace(0, np.pi, N + 1))
    u = prog.new_variables("u", (N,), -3.0, 3.0, 0.1)
    T = prog.new_variables("T", (1,), 0.5, 3.0, 1.5)
    a, b, c = ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("c")
    ua, ub, h = ca.SX.sym("ua"), ca.SX.sym("ub"), ca.SX.sym("h")
    # midpoint rule, pendulum of unit length and mass: L = 1/2 thdot^2 + cos(th) (g = 1)
    res = ((b - a) - (c - b)) / h - h / 2 * (ca.sin((a + b) / 2) + ca.sin((b + c) / 2)) + h / 2 * (ua + ub)
    fn = ca.Function("pendulum_del", [a, b, c, ua, ub, h], [res])
    dt = T[0] / N
    prog.add_constraint(th[0], group="start")
    prog.add_constraint(th[1] - th[0], group="start")
    prog.add_constraint(th[N] - np.pi, group="end")
    for n in range(1, N):
        args = (th[n - 1], th[n], th[n + 1], u[n - 1], u[n], dt)
        if keep_calls:
            prog.add_constraint(fn, args=args, group="DEL", label=f"node {n}")
        else:
            prog.add_constraint(fn(*args), group="DEL", label=f"node {n}")
    prog.add_constraint(ca.sumsqr(th[1:] - th[:-1]) - 4.0, -np.inf, 0.0, group="path")
    prog.add_cost(ca.sumsqr(u) * dt + 0.1 * T[0], "effort")
    return prog


def _reference_derivatives(prog):
    x, p, f, g, _, _ = prog._functions()
    lf, lg = ca.SX.sym("lf"), ca.SX.sym("lg", g.shape[0])
    hess = ca.Function("h", [x, p, lf, lg], [ca.triu(ca.hessian(lf * f + ca.dot(lg, g), x)[0])])
    jac = ca.Function("j", [x, p], [ca.jacobian(g, x)])
    return hess, jac


def test_assembled_derivatives_equal_casadi_on_the_inlined_graph():
    prog = _pendulum(keep_calls=True)
    d = prog._derivative_options()
    hess_ref, jac_ref = _reference_derivatives(_pendulum(keep_calls=False))
    rng = np.random.default_rng(3)
    for _ in range(3):
        x, lf, lg = rng.normal(size=prog.num_vars), rng.normal(), rng.normal(size=prog.num_constraints)
        x[-1] = 1.0 + rng.random()  # a positive duration
        np.testing.assert_allclose(np.array(d["hess_lag"](x, [], lf, lg)), np.array(hess_ref(x, [], lf, lg)),
                                   atol=1e-12, rtol=1e-12)
        g_val, jac = d["jac_g"](x, [])
        np.testing.assert_allclose(np.array(jac), np.array(jac_ref(x, [])), atol=1e-12, rtol=1e-12)
        # the assembled constraints are the one SX graph's to the last digit (IPOPT's path
        # depends on them): the calls' arguments as written, T / N, not T * (1 / N)
        g_ref = np.array(prog._functions()[5](x, [])).ravel()
        np.testing.assert_array_equal(np.array(g_val).ravel(), g_ref)
        np.testing.assert_array_equal(np.array(prog._solvers["derivatives"]["g"](x, [])).ravel(), g_ref)


@pytest.mark.parametrize("solver", ["ipopt", pytest.param("sqp", marks=pytest.mark.slow)])  # SQP: 4 minutes
def test_kept_calls_solve_like_the_inlined_program(solver):
    kept, inlined = _pendulum(True).solve(solver), _pendulum(False).solve(solver)
    assert kept.success and inlined.success
    assert abs(kept.cost - inlined.cost) < 1e-8 * max(1.0, abs(inlined.cost))
    np.testing.assert_allclose(kept.value("theta"), inlined.value("theta"), atol=1e-6)


def test_sqp_gets_the_whole_hessian_and_the_objective_gradient():
    prog = _pendulum(keep_calls=True)
    d = prog._derivative_options("sqpmethod")
    x_, p_, f_, g_, _, _ = _pendulum(keep_calls=False)._functions()
    lf_, lg_ = ca.SX.sym("lf"), ca.SX.sym("lg", g_.shape[0])
    hess_ref = ca.Function("h", [x_, p_, lf_, lg_], [ca.hessian(lf_ * f_ + ca.dot(lg_, g_), x_)[0]])
    grad_ref = ca.Function("gr", [x_, p_], [f_, ca.gradient(f_, x_)])
    rng = np.random.default_rng(4)
    x, lf, lg = rng.normal(size=prog.num_vars), rng.normal(), rng.normal(size=prog.num_constraints)
    x[-1] = 1.0 + rng.random()
    np.testing.assert_allclose(np.array(d["hess_lag"](x, [], lf, lg)), np.array(hess_ref(x, [], lf, lg)),
                               atol=1e-12, rtol=1e-12)
    f_val, grad, _, _ = d["jac_fg"](x, [])
    f_ref, grad_r = grad_ref(x, [])
    assert float(f_val) == pytest.approx(float(f_ref), rel=1e-12)
    np.testing.assert_allclose(np.array(grad), np.array(grad_r), atol=1e-12, rtol=1e-12)
    prog.prepare("sqp")  # sqpmethod accepts them (it rejects IPOPT's jac_g)


def test_arguments_must_be_affine():
    prog = MathematicalProgram("bad")
    x = prog.new_variables("x", (2,))
    a = ca.SX.sym("a")
    fn = ca.Function("square_me", [a], [a**2])
    prog.add_constraint(fn, args=(x[0] * x[1],), group="bad")
    with pytest.raises(ValueError, match="square_me.*affine"):
        prog._derivative_options()
    with pytest.raises(ValueError, match="one output"):
        prog.add_constraint(fn, args=(x[0], x[1]))


def test_tip_pinch_derivatives_against_finite_differences(tip_pinch_j0):
    """The OCP's kept calls (hand DEL, contact and gap rows): H v and J v against central
    differences of the Lagrangian's gradient and of g, at the J0 solution."""
    problem, solution = tip_pinch_j0
    prog = problem.program
    d = prog._derivative_options()
    _, _, _, _, _, g_fn = prog._functions()
    x0 = prog.pack(solution.variables)
    p = prog.parameter_values()
    rng = np.random.default_rng(0)
    lg = rng.normal(size=prog.num_constraints)
    v = rng.normal(size=prog.num_vars) * 1e-2
    x_sym = prog.decision_symbols()
    grad_f = ca.Function("gf", [x_sym, prog.parameter_symbols()], [ca.gradient(prog._functions()[2], x_sym)])

    def grad_lagrangian(x):
        jac = np.array(d["jac_g"](x, p)[1])
        return np.array(grad_f(x, p)).ravel() + jac.T @ lg

    eps = 1e-6
    h_upper = np.array(d["hess_lag"](x0, p, 1.0, lg))
    hess = h_upper + np.triu(h_upper, 1).T
    fd_h = (grad_lagrangian(x0 + eps * v) - grad_lagrangian(x0 - eps * v)) / (2 * eps)
    assert np.linalg.norm(hess @ v - fd_h) < 1e-5 * max(1.0, np.linalg.norm(fd_h))
    jac = np.array(d["jac_g"](x0, p)[1])
    fd_j = (np.array(g_fn(x0 + eps * v, p)).ravel() - np.array(g_fn(x0 - eps * v, p)).ravel()) / (2 * eps)
    assert np.linalg.norm(jac @ v - fd_j) < 1e-6 * max(1.0, np.linalg.norm(fd_j))


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_compiled_kernels_equal_the_virtual_machine_and_are_cached(tmp_path, monkeypatch, capsys):
    rng = np.random.default_rng(5)
    x, lf, lg = rng.normal(size=2 * N + 2), 0.7, rng.normal(size=N + 3)
    x[-1] = 1.2
    monkeypatch.setenv("DMOCC_COMPILE", "0")
    prog_vm = _pendulum(True)
    vm = prog_vm._derivative_options()
    monkeypatch.setenv("DMOCC_COMPILE", "1")
    monkeypatch.setenv("DMOCC_COMPILE_WAIT", "1")  # compiled before solving (the background: below)
    monkeypatch.setenv("DMOCC_CACHE", str(tmp_path))
    vm_g = prog_vm._solvers["derivatives"]["g"]
    prog = _pendulum(True)
    compiled = prog._derivative_options()
    # value, Jacobian and Hessian of the DEL function and of the rest of the program
    err = capsys.readouterr().err
    assert "compiling 6 kernels" in err
    kernels = [line for line in err.splitlines() if line.strip().startswith("kernel ")]  # one line per kernel
    assert [line.split()[1] for line in kernels] == [f"{k}/6" for k in range(1, 7)]
    assert all("ETA" in line for line in kernels) and kernels[-1].endswith("ETA 0 s")
    assert len(list((tmp_path / "kernels").glob("*.so"))) == 6
    np.testing.assert_array_equal(np.array(prog._solvers["derivatives"]["g"](x, [])), np.array(vm_g(x, [])))
    np.testing.assert_allclose(np.array(compiled["hess_lag"](x, [], lf, lg)), np.array(vm["hess_lag"](x, [], lf, lg)),
                               atol=1e-13)
    np.testing.assert_allclose(np.array(compiled["jac_g"](x, [])[1]), np.array(vm["jac_g"](x, [])[1]), atol=1e-13)
    _pendulum(True)._derivative_options()  # a second build loads the libraries
    assert "compiling" not in capsys.readouterr().err
    monkeypatch.setattr("dmocc.compiled._compiler_identity", lambda cc: "another compiler 1.0")
    _pendulum(True)._derivative_options()  # another compiler builds its own libraries
    assert "compiling 6 kernels" in capsys.readouterr().err
    assert len(list((tmp_path / "kernels").glob("*.so"))) == 12


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_kernels_compile_in_the_background_while_the_program_solves_on_the_virtual_machine(tmp_path, monkeypatch):
    """dmocc.compiled: the first solve does not wait for the compiler; the quick (-O0)
    libraries, then the optimised ones (built by processes detached from this one) replace
    the virtual machine's functions at the next solves, with the same solution."""
    import threading

    import dmocc.compiled as compiled

    monkeypatch.setenv("DMOCC_COMPILE", "1")
    monkeypatch.delenv("DMOCC_COMPILE_WAIT", raising=False)
    monkeypatch.setenv("DMOCC_CACHE", str(tmp_path))
    # a compiler that takes 3 s longer for the optimised libraries: this process must not wait for them
    slow = tmp_path / "cc"
    slow.write_text(f'#!/bin/sh\ncase " $* " in *" -O1 "*) sleep 3;; esac\nexec {shutil.which("cc") or shutil.which("gcc")} "$@"\n')
    slow.chmod(0o755)
    monkeypatch.setenv("CC", str(slow))
    release, real = threading.Event(), compiled._compile

    def held_compile(*args):  # the quick builds held back until the first solve is done
        release.wait(60)
        real(*args)

    monkeypatch.setattr(compiled, "_compile", held_compile)
    prog = _pendulum(True)
    solutions = [prog.solve()]
    kernels = prog._solvers["derivatives"]["kernels"]
    assert kernels.pending and not kernels.ready() and not list((tmp_path / "kernels").glob("*.so"))
    release.set()
    for stage in ("quick", "optimised"):
        deadline = time.time() + 180
        while not kernels.ready() and time.time() < deadline:
            time.sleep(0.2)
        assert kernels.ready(), stage
        if stage == "quick":  # the compiling thread is done while the optimised builds go on
            for thread in [t for t in threading.enumerate() if t.name == "dmocc-compile"]:
                thread.join(timeout=2)
                assert not thread.is_alive()
            assert len(list((tmp_path / "kernels").glob("*.so"))) < 12
        solutions.append(prog.solve())
        kernels = prog._solvers["derivatives"]["kernels"]  # built again, on the new libraries
    assert not kernels.pending and len(list((tmp_path / "kernels").glob("*.so"))) == 12
    assert not list((tmp_path / "kernels").glob(".build-*"))  # the detached builds cleaned up
    for sol in solutions[1:]:
        assert sol.success and sol.iterations == solutions[0].iterations
        np.testing.assert_allclose(sol.x, solutions[0].x, rtol=0, atol=1e-12)


def test_a_compiler_without_march_native_builds_without_it(tmp_path):
    """dmocc.compiled: the kernels are built for the processor (-march=native) by compilers
    that take the flag, and without it by one that refuses it."""
    from dmocc.compiled import FLAGS, _flags

    refuses = tmp_path / "cc"
    refuses.write_text('#!/bin/sh\nfor a in "$@"; do [ "$a" = -march=native ] && exit 1; done\nexit 0\n')
    refuses.chmod(0o755)
    assert _flags(str(refuses)) == tuple(f for f in FLAGS if f != "-march=native")
    takes = tmp_path / "cc_native"
    takes.write_text("#!/bin/sh\nexit 0\n")
    takes.chmod(0o755)
    assert "-march=native" in _flags(str(takes))


@pytest.mark.skipif(shutil.which("nice") is None or shutil.which("flock") is None, reason="no nice or flock")
def test_background_builds_run_at_the_lowest_priority_one_batch_at_a_time(tmp_path):
    """dmocc.compiled: the detached optimised builds take only the time the solves leave
    (nice 19, and their session's scheduling group too) and wait for a batch already running
    on the machine (the cache's build lock)."""
    import fcntl

    from dmocc.compiled import _launch_best

    record = tmp_path / "niceness"
    cc = tmp_path / "cc"  # a "compiler" that notes its niceness and writes the library
    cc.write_text('#!/bin/sh\ncase " $* " in *" -o "*) ;; *) exit 1;; esac\n'  # (not -march=native's probe)
                  f'{{ awk \'{{print $19}}\' /proc/$$/stat; cat /proc/self/autogroup 2>/dev/null; }} > "{record}"\n'
                  'while [ "$1" != -o ]; do shift; done; echo built > "$2"\n')
    cc.chmod(0o755)
    src = tmp_path / ".build-k" / "k.c"
    src.parent.mkdir()
    src.write_text("int k;\n")
    lib = tmp_path / "k.so"
    with open(tmp_path / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another batch running
        _launch_best(str(cc), [(lib, src)], tmp_path, lambda text: None)
        time.sleep(1.5)
        assert not lib.exists()  # waits for it
    deadline = time.time() + 30
    while (not lib.exists() or src.parent.exists()) and time.time() < deadline:  # built, then cleaned up
        time.sleep(0.1)
    assert lib.read_text() == "built\n" and not src.parent.exists()
    niceness, *group = record.read_text().split("\n")
    assert niceness == "19"
    if group[0] and os.access("/proc/self/autogroup", os.W_OK):  # Linux's autogroup scheduling: niced too
        assert group[0].endswith("nice 19"), group
