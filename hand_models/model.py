"""The director-coordinate hand model: bodies, joints and the model object.

A hand with ``nb`` bodies has the redundant configuration ``q`` of
``nq = 12 nb`` numbers (thesis eq. 2.1, 2.4): for each body the centre of mass
``phi`` followed by the three directors ``d1, d2, d3`` (the principal axes of
inertia, matched to the axes of the URDF link frame). Its ``nu`` degrees of
freedom are those of the Pinocchio model, in Pinocchio's velocity order.

The model is frozen after loading (:func:`hand_models.load_hand`); all
functions are built once as CasADi ``SX`` functions and can be evaluated on
numbers or called on symbols.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pinocchio as pin

from hand_models.rotations import exp_so3

JOINT_KINDS = ("fixed", "revolute", "prismatic", "cardan", "oblique_cardan", "nino", "free")


@dataclass(frozen=True)
class CollisionDistance:
    """One collision geometry's signed distance to a shape (m, negative inside), its link,
    and the witness point on the geometry (world frame)."""

    name: str
    link: str
    distance: float
    point: np.ndarray


@dataclass(frozen=True)
class Body:
    """A rigid body of the director model.

    ``index``: position in the configuration (``q[12*index : 12*index + 12]``);
    ``link``: URDF link name; ``pin_joint``: index of the Pinocchio joint that
    moves it; ``mass`` (kg); ``euler``: diagonal of the Euler tensor
    ``E_II = integral rho x_I^2 dV`` in the director frame (kg m^2);
    ``principal_axes``: the directors in the link frame (columns), so that
    ``[d1 d2 d3] = R_link @ principal_axes``; ``com``: centre of mass in the
    link frame (m); ``cylinder``: ``(radius, half_length)`` when the body's
    collision geometry is one cylinder along ``d3`` centred at the centre of
    mass (the digit surface of thesis eq. 3.31-3.32), else ``None``.
    """

    index: int
    link: str
    pin_joint: int
    mass: float
    euler: tuple[float, float, float]
    principal_axes: np.ndarray
    com: np.ndarray
    cylinder: tuple[float, float] | None

    @property
    def name(self) -> str:
        return self.link


@dataclass(frozen=True)
class Joint:
    """A joint of the hand: what connects body ``child`` to body ``parent``.

    ``kind`` is one of :data:`JOINT_KINDS`: ``revolute`` and ``prismatic`` (one
    URDF joint), ``cardan`` (two revolute URDF joints through a massless link,
    axes intersecting and orthogonal), ``oblique_cardan`` (intersecting, not
    orthogonal), ``nino`` (non-intersecting, non-parallel: thesis eq. 2.6),
    ``free`` (a floating root), and ``fixed`` (a URDF fixed joint, merged by
    Pinocchio: it adds no body and no constraint). ``pin_joints``: the
    Pinocchio joint indices; ``dofs``: the slice of ``u`` (and of Pinocchio's
    velocity) it moves. ``axes`` and ``points``: world axis directions and
    points on them at the reference posture. ``n_constraints``: rows in ``g``.
    """

    name: str
    kind: str
    parent: str
    child: str
    pin_joints: tuple[int, ...] = ()
    urdf_joints: tuple[str, ...] = ()
    dofs: slice = field(default_factory=lambda: slice(0, 0))
    axes: tuple[np.ndarray, ...] = ()
    points: tuple[np.ndarray, ...] = ()
    n_constraints: int = 0


@dataclass(frozen=True, eq=False)
class HandModel:
    """A hand in director coordinates, built from a Pinocchio model.

    Attributes:
        name: model name (the URDF robot name).
        source: the URDF path.
        pin_model, pin_geometry: Pinocchio model and coal collision geometry.
        bodies: the moving bodies, in configuration order (parents first).
        joints: the joints, one per body, then the merged fixed joints.
        ground: name of the URDF root link (the fixed world).
        nb, nq, nu, m: number of bodies, of redundant coordinates (``12 nb``),
            of degrees of freedom and of constraints.
        floating_base: whether the root body is free.
        M: the constant mass matrix in director coordinates (``nq x nq``,
            thesis eq. 4.13): ``diag(m I, E11 I, E22 I, E33 I)`` per body.
        gravity: gravity vector (m/s^2).
        theta_ref: the reference Pinocchio configuration (``pin.neutral``) at
            which joint constants were taken.
        Fd: ``q_next = Fd(u, q)``, the nodal reparameterisation (eq. 2.3, 2.7).
        Fd_increment: ``Fd(u, q) - q`` without cancellation.
        P: ``P(q)``, the null-space matrix ``dFd/du`` at ``u = 0`` (eq. 4.9).
        Bt: ``Bt(q)``, the actuation matrix: redundant forces ``f = Bt(q) tau``.
        g, G: internal and joint constraints (eq. 2.2, 2.6, ...) and Jacobian.
        V: gravity potential energy ``V(q)`` (J).
        joint_angles: ``joint_angles(q)``, Cardan angles (eq. 4.36) of each
            non-free joint, 3 per joint, relative to the reference posture.
        Phi: ``q = Phi(theta)``, the director configuration of a Pinocchio
            configuration as a CasADi function (forward kinematics).
    """

    name: str
    source: str
    pin_model: pin.Model
    pin_geometry: pin.GeometryModel
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    ground: str
    nu: int
    m: int
    floating_base: bool
    M: np.ndarray
    gravity: np.ndarray
    theta_ref: np.ndarray
    Fd: ca.Function
    Fd_increment: ca.Function
    P: ca.Function
    Bt: ca.Function
    g: ca.Function
    G: ca.Function
    V: ca.Function
    joint_angles: ca.Function
    Phi: ca.Function

    @property
    def nb(self) -> int:
        return len(self.bodies)

    @property
    def nq(self) -> int:
        return 12 * len(self.bodies)

    @property
    def moving_joints(self) -> tuple[Joint, ...]:
        """The joints that carry degrees of freedom, in ``u`` order."""
        return tuple(j for j in self.joints if j.kind != "fixed")

    def body(self, name: str) -> Body:
        """The body whose URDF link is ``name``, or that carries the link ``name`` through
        fixed joints (a fingertip link of a robot hand)."""
        for b in self.bodies:
            if b.link == name:
                return b
        if self.pin_model.existFrame(name):
            joint = self.pin_model.frames[self.pin_model.getFrameId(name)].parentJoint
            for b in self.bodies:
                if b.pin_joint == joint:
                    return b
        raise KeyError(f"model {self.name!r} has no body {name!r}; bodies: {[b.link for b in self.bodies]}")

    def joint(self, name: str) -> Joint:
        """The joint called ``name`` (a two-axis joint is named after its first URDF joint)."""
        for j in self.joints:
            if j.name == name or name in j.urdf_joints:
                return j
        raise KeyError(f"model {self.name!r} has no joint {name!r}")

    def body_slice(self, name: str) -> slice:
        """The slice of ``q`` holding body ``name``."""
        i = self.body(name).index
        return slice(12 * i, 12 * i + 12)

    # ------------------------------------------------------------------ numeric helpers
    def random_theta(self, rng: np.random.Generator) -> np.ndarray:
        """A Pinocchio configuration drawn uniformly within the joint limits
        (a free root gets a random pose within 0.2 m of the origin)."""
        model = self.pin_model
        lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
        finite = np.isfinite(lo) & np.isfinite(hi) & (np.abs(lo) < 1e3) & (np.abs(hi) < 1e3)
        lo[~finite], hi[~finite] = -np.pi, np.pi
        theta = pin.neutral(model)
        for jm in model.joints[1:]:
            iq, nq = jm.idx_q, jm.nq
            name = jm.shortname()
            if name == "JointModelFreeFlyer":
                theta[iq:iq + 3] = rng.uniform(-0.2, 0.2, 3)
                quat = rng.normal(size=4)
                theta[iq + 3:iq + 7] = quat / np.linalg.norm(quat)
            elif nq == 2:  # unbounded revolute: (cos, sin)
                a = rng.uniform(-np.pi, np.pi)
                theta[iq:iq + 2] = np.cos(a), np.sin(a)
            else:
                theta[iq:iq + nq] = rng.uniform(lo[iq:iq + nq], hi[iq:iq + nq])
        return theta

    def director_q(self, theta: np.ndarray) -> np.ndarray:
        """Director configuration ``q`` (``nq``) for the Pinocchio configuration ``theta``,
        from Pinocchio's forward kinematics: each body's centre of mass and its
        principal axes of inertia as directors."""
        data = self.pin_model.createData()
        pin.forwardKinematics(self.pin_model, data, np.asarray(theta, float))
        q = np.empty(self.nq)
        for b in self.bodies:
            oMi = data.oMi[b.pin_joint]
            d = oMi.rotation @ b.principal_axes
            q[12 * b.index:12 * b.index + 12] = np.concatenate(
                [oMi.rotation @ b.com + oMi.translation, d[:, 0], d[:, 1], d[:, 2]]
            )
        return q

    def integrate(self, theta: np.ndarray, du: np.ndarray) -> np.ndarray:
        """The Pinocchio configuration reached from ``theta`` by the increment ``du``,
        in the convention of :attr:`Fd`: ``Fd(du, director_q(theta)) ==
        director_q(integrate(theta, du))``.

        For joints other than a free root this is ``pin.integrate`` (``theta + du``
        for revolute and prismatic joints). A free root's increment is
        ``(du_phi, du_rot)``: the world translation of its centre of mass and a
        world rotation vector about it (thesis eq. 2.3); a mount's six coordinates
        (``load_hand(mounted=True)``) are found for that placement by Newton's method.
        """
        model = self.pin_model
        du = np.asarray(du, float)
        if not self.floating_base:
            return pin.integrate(model, np.asarray(theta, float), du)
        root, dofs = self.bodies[0], self.joints[0].dofs
        rest = du.copy()
        rest[dofs] = 0.0
        out = pin.integrate(model, np.asarray(theta, float), rest)
        data = model.createData()
        pin.forwardKinematics(model, data, out)
        placement = data.oMi[root.pin_joint]
        com = placement.rotation @ root.com + placement.translation
        rot = exp_so3(du[dofs][3:6]) @ placement.rotation
        target = pin.SE3(rot, com + du[dofs][:3] - rot @ root.com)
        if model.joints[root.pin_joint].shortname() == "JointModelFreeFlyer":
            iq = model.joints[root.pin_joint].idx_q
            out[iq:iq + 7] = pin.SE3ToXYZQUAT(model.jointPlacements[root.pin_joint].inverse() * target)
            return out
        iq = [model.joints[j].idx_q for j in self.joints[0].pin_joints]
        for _ in range(30):
            pin.computeJointJacobians(model, data, out)
            err = pin.log6(data.oMi[root.pin_joint].inverse() * target).vector
            if np.max(np.abs(err)) < 1e-14:
                break
            jac = pin.getJointJacobian(model, data, root.pin_joint, pin.ReferenceFrame.LOCAL)[:, dofs]
            out[iq] += np.linalg.solve(jac, err)
        return out

    def velocity_from_pinocchio(self, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Generalised velocity ``nu`` (with ``dq/dt = P(q) nu``) for Pinocchio's ``v``.

        Identity for a fixed base. For a free root, ``nu`` holds the world velocity of the
        root's centre of mass and its world angular velocity where Pinocchio's ``v`` has the
        root joint's coordinates' rates (a free-flyer's body-frame twist, a mount's six rates).
        """
        v = np.asarray(v, float).copy()
        if not self.floating_base:
            return v
        root, dofs = self.bodies[0], self.joints[0].dofs
        data = self.pin_model.createData()
        pin.forwardKinematics(self.pin_model, data, np.asarray(theta, float), v)
        rot, twist = data.oMi[root.pin_joint].rotation, data.v[root.pin_joint]
        lin, ang = np.asarray(twist.linear), np.asarray(twist.angular)
        v[dofs] = np.concatenate([rot @ (lin + np.cross(ang, root.com)), rot @ ang])
        return v

    def signed_distances(self, theta: np.ndarray, shape, rotation: np.ndarray, translation: np.ndarray,
                         kind=None) -> dict[str, float]:
        """Signed distance (m, negative inside) from each collision geometry of the hand at
        Pinocchio configuration ``theta`` to the coal ``shape`` placed at ``rotation``,
        ``translation``, by coal; ``kind`` (a coal class) keeps only geometries of that type."""
        return {c.name: c.distance for c in self.collision_distances(theta, shape, rotation, translation, kind)}

    def collision_distances(self, theta: np.ndarray, shape, rotation: np.ndarray, translation: np.ndarray,
                            kind=None) -> list["CollisionDistance"]:
        """Like :meth:`signed_distances`, with each geometry's link and coal's witness point
        on the hand geometry (the deepest point when it is inside the shape)."""
        import coal

        data, gdata = self.pin_model.createData(), self.pin_geometry.createData()
        pin.updateGeometryPlacements(self.pin_model, data, self.pin_geometry, gdata, np.asarray(theta, float))
        shape_tf = coal.Transform3s(np.asarray(rotation, float), np.asarray(translation, float))
        out = []
        for go, m in zip(self.pin_geometry.geometryObjects, gdata.oMg):
            if kind is not None and not isinstance(go.geometry, kind):
                continue
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            req.enable_signed_distance = True
            req.gjk_tolerance = 1e-9
            d = float(coal.distance(go.geometry, coal.Transform3s(m.rotation, m.translation), shape, shape_tf, req, res))
            out.append(CollisionDistance(go.name, self.pin_model.frames[go.parentFrame].name, d,
                                         np.array(res.getNearestPoint1(), float)))
        return out

    def theta_from_director_q(self, q: np.ndarray) -> np.ndarray:
        """A Pinocchio configuration whose director configuration is ``q`` (the
        inverse of :meth:`director_q` for revolute and free joints), found by
        Gauss-Newton on the link frames."""
        theta = self.theta_ref.copy()
        target = np.asarray(q, float)
        for _ in range(50):
            r = target - self.director_q(theta)
            if np.max(np.abs(r)) < 1e-13:
                break
            p = np.asarray(self.P(self.director_q(theta)))
            du = np.linalg.lstsq(p, r, rcond=None)[0]
            theta = self.integrate(theta, du)
        return theta

    def body_frames(self, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(phi, D)`` of every body for a numeric configuration ``q``: centre of
        mass and the director matrix ``[d1 d2 d3]``."""
        q = np.asarray(q, float).ravel()
        return [(q[12 * i:12 * i + 3], q[12 * i + 3:12 * i + 12].reshape(3, 3).T) for i in range(self.nb)]

    def summary(self) -> str:
        """A readable description of bodies, joints and counts."""
        lines = [
            f"hand model {self.name!r} from {self.source}",
            f"  {self.nb} bodies, l = nq = {self.nq} redundant coordinates, m = {self.m} constraints "
            f"({6 * self.nb} internal + {self.m - 6 * self.nb} joint), {self.nu} degrees of freedom"
            f" (l - m = {self.nq - self.m})",
            f"  base: {'free-floating' if self.floating_base else 'fixed to ' + repr(self.ground)}",
            f"  total mass {sum(b.mass for b in self.bodies):.4f} kg",
            "  joints:",
        ]
        for j in self.joints:
            dofs = f"u[{j.dofs.start}:{j.dofs.stop}]" if j.kind != "fixed" else "merged"
            lines.append(f"    {j.name:28s} {j.kind:15s} {j.parent:>28s} -> {j.child:28s} {dofs}")
        return "\n".join(lines)

