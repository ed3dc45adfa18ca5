"""The variational integrator: convergence to Pinocchio's ABA, structure preservation,
contacts, exact derivatives (issue 3 acceptance)."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from dmocc.contacts import contact_constraints, make_contact
from dmocc.lagrangian import hand_mechanics, midpoint_gradients
from dmocc.ocp.node_terms import potential_gradient
from dmocc.simulate import HeldObject, StepConvergenceError, simulate
from hand_models import Cylinder, load_hand
from hand_models.loading import example_robot_data_dir


def _aba_reference(model, theta0, v0, t_end):
    data = model.pin_model.createData()
    n = model.nu

    def rhs(_, y):
        return np.concatenate([y[n:], pin.aba(model.pin_model, data, y[:n], y[n:], np.zeros(n))])

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([theta0, v0]), method="DOP853", rtol=1e-11, atol=1e-12)
    return sol.y[:n, -1]


def _double_pendulum():
    share = example_robot_data_dir()
    if share is None:
        pytest.skip("example-robot-data is not installed")
    return load_hand(share / "example-robot-data/robots/double_pendulum_description/urdf/double_pendulum.urdf")


@pytest.mark.parametrize("name, dt", [("double_pendulum", 2e-3), ("two_finger", 1e-3)])
def test_second_order_convergence_to_aba(models, name, dt):
    model = _double_pendulum() if name == "double_pendulum" else models(name)
    rng = np.random.default_rng(1)
    theta0, v0 = model.random_theta(rng), 0.5 * rng.standard_normal(model.nu)
    reference = _aba_reference(model, theta0, v0, 0.5)
    errors = []
    for h in (dt, dt / 2):
        traj = simulate(model, theta0, v0, h, int(round(0.5 / h)))
        errors.append(np.max(np.abs(traj.theta[-1] - reference)))
    assert 3.5 < errors[0] / errors[1] < 4.5, errors


@pytest.mark.parametrize("steps", [2_000, pytest.param(10_000, marks=pytest.mark.slow)])
def test_free_floating_hand_conserves_momenta(models, steps):
    """Full hand, free wrist, no gravity or torques, random velocity: linear and angular
    momentum conserved to 1e-10 relative over 10 000 steps (2 000 in the default run; discrete
    Noether theorem)."""
    model = models("full_hand")
    rng = np.random.default_rng(3)
    traj = simulate(model, model.random_theta(rng), rng.standard_normal(model.nu), 1e-3, steps,
                    gravity=(0.0, 0.0, 0.0))
    for mom in (traj.linear_momentum, traj.angular_momentum):
        assert np.max(np.abs(mom - mom[0])) <= 1e-10 * np.max(np.abs(mom[0]))
    # it did move: the momenta are not trivially constant
    assert np.linalg.norm(traj.q[-1] - traj.q[0]) > 0.1


@pytest.mark.parametrize("steps", [3_000, pytest.param(10_000, marks=pytest.mark.slow)])
def test_energy_error_stays_bounded_under_gravity(models, steps):
    """Two-finger hand swinging under gravity: the energy error oscillates without drift (the
    mean over the last tenth is within the oscillation's amplitude of the first tenth's)."""
    model = models("two_finger")
    rng = np.random.default_rng(5)
    traj = simulate(model, model.random_theta(rng), np.zeros(model.nu), 1e-3, steps)
    err = traj.energy - traj.energy[0]
    tenth = len(err) // 10
    amplitude = err.max() - err.min()
    assert amplitude > 0
    assert abs(err[-tenth:].mean() - err[:tenth].mean()) < amplitude
    assert amplitude < 1e-2 * (traj.kinetic.max() + 1e-12)


def test_work_of_torques_equals_energy_change_to_second_order(models):
    model = models("two_finger")
    rng = np.random.default_rng(7)
    theta0 = model.random_theta(rng)
    inertia = np.diag(pin.crba(model.pin_model, model.pin_model.createData(), theta0))
    amp = 20.0 * inertia * rng.standard_normal(model.nu)  # about 20 rad/s^2 of angular acceleration
    gaps = []
    for dt in (2e-3, 1e-3):
        n = int(round(0.2 / dt))
        t_mid = dt * (np.arange(n) + 0.5)
        tau = amp[None, :] * np.sin(20 * t_mid)[:, None]
        traj = simulate(model, theta0, np.zeros(model.nu), dt, n, tau)
        work = np.sum(tau * np.diff(traj.theta, axis=0))  # revolute joints: increments are angle changes
        gaps.append(abs(traj.energy[-1] - traj.energy[0] - work))
    assert gaps[1] < gaps[0] / 3.0, gaps


def _held_cylinder(model, kind):
    theta = model.theta_ref.copy()
    theta[model.joint("index_mcp").dofs] = [0.6, 0.0]
    theta[model.joint("index_pip").dofs] = 0.6
    theta[model.joint("index_dip").dofs] = 0.3
    theta[model.joint("thumb_mcp").dofs] = [0.3, 0.0]
    theta[model.joint("thumb_ip").dofs] = 0.3
    q = model.director_q(theta)

    def pad(name):
        body = model.body(name)
        s = q[model.body_slice(name)]
        rho = np.array([0.0, -body.cylinder[0], 0.3 * body.cylinder[1]])  # palmar side (d2 is dorsal)
        return rho, s[:3] + s[3:].reshape(3, 3).T @ rho

    rho_i, x_i = pad("index_distal")
    rho_t, x_t = pad("thumb_distal")
    radius = np.linalg.norm(x_t - x_i) / 2
    e = (x_t - x_i) / (2 * radius)
    axis = np.cross(e, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    obj = Cylinder.from_density(radius, 0.02, 500.0)
    q_obj = obj.director_q((x_i + x_t) / 2, np.column_stack([e, np.cross(axis, e), axis]))
    contacts = [make_contact(model, obj, q, q_obj, "index_distal", rho_i, kind),
                make_contact(model, obj, q, q_obj, "thumb_distal", rho_t, kind)]
    return theta, obj, q_obj, contacts


@pytest.mark.parametrize("kind", ["hard", "soft"])
def test_held_cylinder_moves_with_the_hand_and_forces_balance(models, kind):
    model = models("two_finger")
    theta, obj, q_obj, contacts = _held_cylinder(model, kind)
    data = model.pin_model.createData()

    def tau(t, th):
        g = pin.computeGeneralizedGravity(model.pin_model, data, th).copy()
        g[0] -= 0.5 * np.sin(10 * t)  # swing the forearm
        return g

    dt = 1e-3
    traj = simulate(model, theta, np.zeros(model.nu), dt, 300, tau, held=HeldObject(obj, q_obj, contacts))
    assert np.linalg.norm(traj.q_obj[-1, :3] - traj.q_obj[0, :3]) > 0.01  # it moved
    g_c = contact_constraints(model, obj, contacts)
    worst = max(float(np.max(np.abs(np.asarray(g_c(traj.q[k], traj.q_obj[k]))))) for k in range(len(traj.t)))
    assert worst < 1e-10
    # Newton's second law for the object: m a = sum of contact forces + weight
    force = sum(traj.contact_forces())
    phi = traj.q_obj[:, :3]
    accel = (phi[2:] - 2 * phi[1:-1] + phi[:-2]) / dt**2
    imbalance = obj.mass * accel - (force[1:] + obj.mass * model.gravity)
    assert np.max(np.abs(imbalance)) < 1e-9 * np.max(np.abs(force))
    assert np.max(np.abs(force)) > obj.mass * 9.81 * 0.5  # the contacts carry the weight


def test_del_residual_is_the_derivative_of_the_discrete_action(models, rng):
    """Central finite differences of the discrete action sum along Fd match the reduced DEL residual."""
    model = models("two_finger")
    mech = hand_mechanics(model)
    dt = 1e-3
    theta = model.random_theta(rng)
    du1, du2 = 0.01 * rng.standard_normal(model.nu), 0.01 * rng.standard_normal(model.nu)
    q1 = model.director_q(theta)
    q0 = np.asarray(model.Fd(-du1, q1)).ravel()
    q2 = np.asarray(model.Fd(du2, q1)).ravel()

    def action(qmid):
        return float(mech.Ld(q0, qmid, dt)) + float(mech.Ld(qmid, q2, dt))

    residual = np.asarray(mech.del_residual(q0, q1, q2, np.zeros(model.nu), np.zeros(model.nu), dt, dt)).ravel()
    h = 1e-6
    fd = np.array([(action(np.asarray(model.Fd(h * e, q1)).ravel()) - action(np.asarray(model.Fd(-h * e, q1)).ravel()))
                   / (2 * h) for e in np.eye(model.nu)])
    np.testing.assert_allclose(residual, fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd)))
    inc = np.asarray(mech.del_residual_increments(q1 - q0, q1, q2 - q1, np.zeros(model.nu), np.zeros(model.nu),
                                                  dt, dt)).ravel()
    np.testing.assert_allclose(inc, residual, rtol=1e-9, atol=1e-14)
    # and D1 Ld, D2 Ld against finite differences in the redundant coordinates
    d1 = np.asarray(mech.D1Ld(q0, q1, dt)).ravel()
    k = int(rng.integers(model.nq))
    e = np.zeros(model.nq)
    e[k] = 1e-7
    assert d1[k] == pytest.approx((float(mech.Ld(q0 + e, q1, dt)) - float(mech.Ld(q0 - e, q1, dt))) / 2e-7, rel=1e-5)
    # the written-out gradients (the OCP's DEL rows) are CasADi's gradients of Ld
    d2_out, d1_out = midpoint_gradients(model.M, q1 - q0, dt, potential_gradient(model))
    np.testing.assert_allclose(np.asarray(d1_out, float).ravel(), d1, rtol=1e-12, atol=1e-12 * np.max(np.abs(d1)))
    np.testing.assert_allclose(np.asarray(d2_out, float).ravel(), np.asarray(mech.D2Ld(q0, q1, dt), float).ravel(), rtol=1e-12, atol=1e-12 * np.max(np.abs(d1)))


def test_torques_enter_as_discrete_forces(models, rng):
    """Symmetric split: the reduced force is dt/2 (tau_prev + tau); left point: dt tau."""
    model = models("two_finger")
    q = model.director_q(model.random_theta(rng))
    tau_a, tau_b = rng.standard_normal(model.nu), rng.standard_normal(model.nu)
    for split, expected in (("symmetric", 1e-3 / 2 * (tau_a + tau_b)), ("left", 1e-3 * tau_b)):
        mech = hand_mechanics(model, split)
        free = np.asarray(mech.del_residual(q, q, q, np.zeros(model.nu), np.zeros(model.nu), 1e-3, 1e-3)).ravel()
        forced = np.asarray(mech.del_residual(q, q, q, tau_a, tau_b, 1e-3, 1e-3)).ravel()
        np.testing.assert_allclose(forced - free, expected, atol=1e-15)
    with pytest.raises(ValueError, match="force_split"):
        hand_mechanics(model, "midpoint")


def test_a_failing_step_keeps_the_trajectory(models):
    model = models("two_finger")
    with pytest.raises(StepConvergenceError) as err:
        simulate(model, model.theta_ref, 200 * np.ones(model.nu), 0.05, 20, max_iter=3)
    assert err.value.step >= 0
    assert len(err.value.trajectory.t) == err.value.step + 1
    assert f"step {err.value.step}" in str(err.value)


def test_bad_inputs_are_named(models):
    model = models("two_finger")
    with pytest.raises(ValueError, match="NaN"):
        simulate(model, np.full(model.pin_model.nq, np.nan), np.zeros(model.nu), 1e-3, 2)
    with pytest.raises(ValueError, match="v0 must have 13"):
        simulate(model, model.theta_ref, np.zeros(3), 1e-3, 2)
    theta, obj, q_obj, contacts = _held_cylinder(model, "hard")
    with pytest.raises(ValueError, match="violated"):
        simulate(model, theta, np.zeros(model.nu), 1e-3, 2, held=HeldObject(obj, q_obj + 0.01, contacts))


def test_frictionless_contacts_keep_the_digit_points_on_the_surface(models):
    """PwoF (eq. 3.11 as a signed distance): the digit points stay on the cylinder surface
    while the object slides between the pads (no gravity, the fingers squeeze)."""
    model = models("two_finger")
    theta, obj, q_obj, _ = _held_cylinder(model, "hard")
    q = model.director_q(theta)
    contacts = []
    for name in ("index_distal", "thumb_distal"):
        body = model.body(name)
        contacts.append(make_contact(model, obj, q, q_obj, name, [0.0, -body.cylinder[0], 0.3 * body.cylinder[1]],
                                     "pwof"))
    squeeze = np.zeros(model.nu)
    squeeze[model.joint("index_mcp").dofs.start] = 1e-3
    traj = simulate(model, theta, np.zeros(model.nu), 1e-3, 100, squeeze, held=HeldObject(obj, q_obj, contacts),
                    gravity=(0.0, 0.0, 0.0))
    g_c = contact_constraints(model, obj, contacts)
    worst = max(float(np.max(np.abs(np.asarray(g_c(traj.q[k], traj.q_obj[k]))))) for k in range(len(traj.t)))
    assert worst < 1e-10
    assert np.linalg.norm(traj.q_obj[-1, :3] - traj.q_obj[0, :3]) > 1e-6  # the object was pushed


def test_integrator_benchmark_writes_energy_and_momentum_figures(tmp_path):
    """The benchmark's figures exist, and its momentum run shows the discrete Noether
    theorem against RK4: DEL momenta stay at round-off, far below RK4's drift."""
    from dmocc import bench

    report = bench.integrator(tmp_path, n_steps=200, momentum_steps=100)
    for name in ("integrator_energy.png", "integrator_momentum.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert "del_angular_momentum_deviation_max" in (tmp_path / "integrator_benchmark.json").read_text()
    for kind in ("linear", "angular"):
        scale = report[f"initial_{kind}_momentum_norm"]
        assert report[f"del_{kind}_momentum_deviation_max"] < 1e-12 * scale
        assert report[f"del_{kind}_momentum_deviation_max"] < report[f"rk4_{kind}_momentum_deviation_max"]


def test_a_step_of_alpha_and_of_pi_minus_alpha_carry_the_same_momentum():
    """The midpoint discrete Lagrangian on directors (eq. 4.15, constant M): a free box
    turned by alpha about d3 in one step of h has the discrete angular momentum
    (E1 + E2) sin(alpha) / h about d3 (analytic, E the Euler tensor), so alpha and
    pi - alpha are the same motion to the discrete equations: dmocc.solution.ALIASING_ROTATION
    = pi / 2 is where steps stop resolving the motion."""
    from dmocc.lagrangian import momentum_maps, object_mechanics
    from dmocc.solution import ALIASING_ROTATION, step_rotations
    from hand_models import Box
    from hand_models.rotations import rotation_about

    box = Box((0.012, 0.0015, 0.025), 0.008)
    mech = object_mechanics(box, gravity=(0.0, 0.0, 0.0))
    ang = momentum_maps(1)
    h = 0.02

    def momentum(alpha):
        q0 = box.director_q(np.zeros(3), np.eye(3))
        q1 = box.director_q(np.zeros(3), rotation_about(np.array([0.0, 0.0, 1.0]), alpha))
        p = mech.momentum(q0, q1, ca.DM.zeros(0), h)
        return np.asarray(ang(q1, p)[1]).ravel(), q0, q1

    e = box.euler
    for alpha in (0.3, 1.2):
        near, q0, q1 = momentum(alpha)
        far, _, q1_far = momentum(np.pi - alpha)
        np.testing.assert_allclose(near, [0.0, 0.0, (e[0] + e[1]) * np.sin(alpha) / h], rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(far, near, rtol=1e-12, atol=1e-18)
        obj_step, _ = step_rotations(np.array([q0, q1_far]), np.zeros((2, 1)))
        assert obj_step[0] == pytest.approx(np.pi - alpha) and obj_step[0] > ALIASING_ROTATION
