"""Seeing motions: a meshcat viewer on loopback and self-contained HTML animations.

A :class:`Motion` is what is drawn: a hand model and its joint trajectory, and
optionally an object, contact points on digits and object, contact forces and the
phase of a grasp. ``motion_from_solution`` builds one from a saved OCP solution,
``motion_from_trajectory`` from any URDF model and joint trajectory (a ``simulate``
result, a synergy posture sweep). ``view`` serves it in the browser (meshcat's own
controls play, pause and scrub the animation); ``export_html`` writes one HTML file
that opens from ``file://`` with no network.

Drawn: the hand's collision geometry (cylinders and boxes of the generated hands,
the URDF's meshes where it has them), the object, contact points (red on the digit,
blue on the object), contact force arrows (force of digit on object, ending at the
contact point; 3 cm for the largest force of the motion) and friction cones of
half-angle atan(mu) on the digit side, and a label with the phase, node and time.
Between OCP nodes the motion is interpolated (joint angles with ``pin.interpolate``,
the object on SE(3)); the animation runs in slow motion, its factor in the label.
"""

from __future__ import annotations

import contextlib
import io
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dmocc.extras import require
from dmocc.scenario import load, object_from_spec
from dmocc.solution import GraspSolution
from hand_models import load_hand
from hand_models.description import load_description
from hand_models.model import HandModel
from hand_models.rotations import director_rotation, exp_so3, log_so3, rotation_taking_z_to

SKIN = [0.93, 0.78, 0.67, 1.0]
# Named camera views: a direction from the orbit centre (the middle of the grasp) in the hand's world frame
# (x distal, y radial, z dorsal) and what the view frames ("grasp": the contact digits and the
# object; "arm": every body). The default is the first.
VIEWS = {"grasp": ((1.0, -0.5, 0.5), "grasp"), "thumb side": ((0.25, 1.0, 0.45), "grasp"),
         "palm side": ((0.35, -0.25, -1.0), "grasp"), "whole arm": ((1.0, -1.0, 0.57), "arm")}
_MARGIN = {"grasp": 1.05, "arm": 1.05}  # the camera this much further than what it frames needs
_FOV = np.radians(75.0)  # meshcat's default vertical field of view
_ASPECT = 4 / 3  # the narrowest window the views are framed for (width / height)
ARROW_LENGTH = 0.03  # m, the largest contact force of a motion
CONE_HEIGHT = 0.012  # m


@dataclass
class Motion:
    """A motion to draw. Arrays are node-first: ``times`` (n,), ``thetas`` (n, nq) Pinocchio
    configurations; with an object, ``q_obj`` (n, 12) director configurations; with
    contacts, ``contact_bodies`` (n_c names), their coefficients on the digit ``rho`` and on
    the object ``rho_obj`` (n_c, 3), ``forces`` (n, n_c, 3, N, zero where open) and
    ``closed`` (n, bool). ``phases`` names each node's phase."""

    model: HandModel
    times: np.ndarray
    thetas: np.ndarray
    title: str = ""
    phases: list[str] | None = None
    obj: object | None = None
    q_obj: np.ndarray | None = None
    contact_bodies: list[str] | None = None
    rho: np.ndarray | None = None
    rho_obj: np.ndarray | None = None
    forces: np.ndarray | None = None
    closed: np.ndarray | None = None
    mu: float = 0.0

    def __post_init__(self):
        self.times = np.asarray(self.times, float)
        self.thetas = np.atleast_2d(np.asarray(self.thetas, float))
        n = len(self.times)
        if self.thetas.shape != (n, self.model.pin_model.nq):
            raise ValueError(f"thetas must be ({n}, {self.model.pin_model.nq}) for {self.model.name}, "
                             f"got {self.thetas.shape}")
        if not (np.all(np.isfinite(self.times)) and np.all(np.isfinite(self.thetas))):
            raise ValueError("the motion contains NaN or inf")
        if n > 1 and np.any(np.diff(self.times) <= 0):
            raise ValueError("times must increase")
        if self.phases is None:
            self.phases = ["motion"] * n


def motion_from_trajectory(model: HandModel, times, thetas, title: str = "") -> Motion:
    """A hand-only motion: any model and joint trajectory (e.g. ``simulate(...).theta``)."""
    return Motion(model, times, thetas, title=title or model.name)


def motion_from_solution(solution) -> Motion:
    """The motion of a grasp solution (a :class:`GraspSolution` or its directory)."""

    sol = solution if isinstance(solution, GraspSolution) else GraspSolution.load(solution)
    info = sol.info
    spec = info.get("object") or load(sol.scenario).object
    model = load_hand(info.get("hand") or load(sol.scenario).hand, mounted=True)
    nk, nm = info["N_k"], info["N_m"]
    n = nk + nm + 1
    forces = np.zeros((n, info["n_c"], 3))
    forces[nk:] = sol.derived["contact_force"]
    closed = np.arange(n) >= nk
    phases = ["reaching"] * nk + ["closure"] + ["manipulation"] * nm
    mu = info.get("friction")
    if mu is None:
        mu = load(sol.scenario).friction
    return Motion(model, sol.derived["t"], sol.variables["theta"],
                  title=f"{sol.scenario} {sol.objective} ({'solved' if sol.success else 'FAILED: ' + sol.status})",
                  phases=phases, obj=object_from_spec(spec), q_obj=sol.derived["q_obj"],
                  contact_bodies=list(info["contacts"]), rho=np.asarray(sol.variables["rho"]).reshape(-1, 3),
                  rho_obj=np.asarray(sol.variables["rho_obj"]).reshape(-1, 3), forces=forces, closed=closed,
                  mu=float(mu))


# ---------------------------------------------------------------------- sampling
def _frames(motion: Motion, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform frame times over the motion and, per frame, the index of the node before it."""
    t = motion.times
    if len(t) == 1:
        return t.copy(), np.zeros(1, int)
    ft = np.linspace(t[0], t[-1], n_frames)
    return ft, np.clip(np.searchsorted(t, ft, side="right") - 1, 0, len(t) - 2)


def _interp_theta(model: HandModel, motion: Motion, ft: np.ndarray, k: np.ndarray) -> np.ndarray:
    t, th = motion.times, motion.thetas
    if len(t) == 1:
        return th.copy()
    s = (ft - t[k]) / (t[k + 1] - t[k])
    return np.array([pin.interpolate(model.pin_model, th[i], th[i + 1], si) for i, si in zip(k, s)])


def _se3(q_obj: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = q_obj[:3]
    D = director_rotation(q_obj)
    u, _, vt = np.linalg.svd(D)
    T[:3, :3] = u @ vt
    return T


def _interp_object(motion: Motion, ft: np.ndarray, k: np.ndarray) -> np.ndarray:
    t, q = motion.times, motion.q_obj
    if len(t) == 1:
        return np.array([_se3(q[0])])
    out = []
    for i, f in zip(k, ft):
        s = (f - t[i]) / (t[i + 1] - t[i])
        a, b = _se3(q[i]), _se3(q[i + 1])
        T = np.eye(4)
        T[:3, :3] = a[:3, :3] @ exp_so3(s * log_so3(a[:3, :3].T @ b[:3, :3]))
        T[:3, 3] = (1 - s) * a[:3, 3] + s * b[:3, 3]
        out.append(T)
    return np.array(out)


def _body_frames(model: HandModel, theta: np.ndarray, names: list[str]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(phi, D) of the named bodies: centre of mass and directors (thesis eq. 2.1)."""
    data = model.pin_model.createData()
    pin.forwardKinematics(model.pin_model, data, theta)
    out = []
    for name in names:
        b = model.body(name)
        oMi = data.oMi[b.pin_joint]
        out.append((oMi.rotation @ b.com + oMi.translation, oMi.rotation @ b.principal_axes))
    return out


# meshcat's cylinder axis y onto z: the columns z, x, y (a right-handed permutation)
_Y_ONTO_Z = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _rotation_y_to(v: np.ndarray) -> np.ndarray:
    """A rotation taking the y axis (meshcat's cylinder axis) to ``v`` (the identity for a
    zero ``v``)."""
    v = np.asarray(v, float)
    if np.linalg.norm(v) < 1e-15:
        return np.eye(3)
    return rotation_taking_z_to(v) @ _Y_ONTO_Z


def _tf(R=np.eye(3), p=np.zeros(3)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _scale(node, value) -> None:
    """Scale a node in an animation frame (meshcat animates the ``scale`` property)."""
    if hasattr(node, "current_frame"):
        node.set_property("scale", "vector3", list(map(float, value)))


def _label_png(text: str) -> bytes:
    Image = require("PIL.Image", "the viewer's labels")
    ImageDraw = require("PIL.ImageDraw", "the viewer's labels")
    ImageFont = require("PIL.ImageFont", "the viewer's labels")

    font = ImageFont.load_default(size=28) if hasattr(ImageFont, "load_default") else None
    img = Image.new("RGBA", (1200, 48), (255, 255, 255, 225))
    ImageDraw.Draw(img).text((10, 8), text, fill=(20, 20, 40, 255), font=font)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


# ---------------------------------------------------------------------- scene
def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _framed_links(motion: Motion) -> list[str] | None:
    """The links the grasp views frame: every link of each digit that carries a contact
    (the digits of the hand's description), or the contact links themselves for a hand
    without a description; ``None`` (the whole hand) for a motion without contacts."""
    if not motion.contact_bodies:
        return None

    try:
        digits = load_description(motion.model).digits.values()
    except (OSError, ValueError):
        return list(motion.contact_bodies)
    return [link for chain in digits if set(chain) & set(motion.contact_bodies) for link in chain] \
        or list(motion.contact_bodies)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _extent_points(motion: Motion, links: list[str] | None) -> np.ndarray:
    """World corners of the local bounding boxes of the hand's collision geometries (of
    ``links``, or all) and of the object, at every node: what a view must hold."""
    model = motion.model
    geom = model.pin_geometry
    data, gdata = model.pin_model.createData(), geom.createData()
    chosen = [go for go in geom.geometryObjects
              if links is None or model.pin_model.frames[go.parentFrame].name in links]
    local = []
    for go in chosen:
        go.geometry.computeLocalAABB()
        box = go.geometry.aabb_local
        local.append(_box_corners(np.asarray(box.min_), np.asarray(box.max_)))
    index = [geom.getGeometryId(go.name) for go in chosen]
    out = []
    for theta in motion.thetas:
        pin.updateGeometryPlacements(model.pin_model, data, geom, gdata, theta)
        for i, corners in zip(index, local):
            M = gdata.oMg[i]
            out.append(corners @ M.rotation.T + M.translation)
    if motion.obj is not None and motion.q_obj is not None:
        o = motion.obj
        half = (np.asarray(o.half_extents) if hasattr(o, "half_extents") else
                np.array([o.radius, o.radius, o.half_length]) if hasattr(o, "half_length") else np.full(3, o.radius))
        corners = _box_corners(-half, half)
        out += [corners @ T[:3, :3].T + T[:3, 3] for T in map(_se3, motion.q_obj)]
    return np.concatenate(out)


def _screen_axes(direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(back, right, up) of a camera at ``direction`` from its target, world z up."""
    back = _unit(direction)
    right = np.cross([0.0, 0.0, 1.0], back)
    right = _unit(right) if np.linalg.norm(right) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return back, right, np.cross(back, right)


def _fit(points: np.ndarray, direction) -> tuple[float, np.ndarray]:
    """The camera distance along ``direction`` and the shift of its target across the line of
    sight (world, m) at which ``points`` (relative to the unshifted target) just fill the field
    of view of a window of aspect ``_ASPECT`` or wider. Per screen axis with half-angle
    tangent T, a point at depth offset b and screen coordinate x needs a distance of at
    least b + |x - c| / T; the target shift c and the distance are the minimax of that."""
    back, right, up = _screen_axes(direction)
    depth = points @ back
    distance, shift = 0.0, np.zeros(3)
    for axis, tan in ((right, _ASPECT * np.tan(_FOV / 2)), (up, np.tan(_FOV / 2))):
        x = points @ axis
        upper, lower = np.max(depth + x / tan), np.max(depth - x / tan)
        distance = max(distance, 0.5 * (upper + lower))
        shift += 0.5 * tan * (upper - lower) * axis
    return float(distance), shift


def camera_views(motion: Motion) -> tuple[np.ndarray, dict[str, list[float]]]:
    """The orbit centre (world, m) and the camera position of each of ``VIEWS`` relative to
    it, in meshcat's camera coordinates (three.js, y up: the world's (x, y, z) is
    (x, z, -y)). The default view frames what it frames over the whole motion as tightly
    as its margin allows, with the centre placed for that; the others keep the centre."""
    grasp = _extent_points(motion, _framed_links(motion))
    middle = 0.5 * (grasp.min(axis=0) + grasp.max(axis=0))
    first = next(iter(VIEWS))
    centre = middle + _fit(grasp - middle, VIEWS[first][0])[1]
    framed = {"grasp": grasp - centre, "arm": _extent_points(motion, None) - centre}
    out = {}
    for name, (direction, frames) in VIEWS.items():
        points = framed[frames]
        distance = _fit(points, direction)[0] if name == first else \
            _fit(np.concatenate([points, -points]), direction)[0]  # symmetric about the centre: no shift
        x, y, z = _unit(direction) * _MARGIN[frames] * distance
        out[name] = [float(x), float(z), float(-y)]
    return centre, out


def build_scene(vis, motion: Motion, duration: float = 6.0, fps: int = 30) -> dict:
    """Draw ``motion`` into the meshcat visualizer ``vis`` and attach its animation
    (``duration`` s of playback). Returns counts of what was drawn."""
    animation = require("meshcat.animation", "an animation")
    g = require("meshcat.geometry", "an animation")
    from pinocchio.visualize import MeshcatVisualizer

    model = motion.model
    geom = model.pin_geometry
    has_meshes = any(go.meshPath for go in geom.geometryObjects)
    n_frames = max(2, int(round(duration * fps))) if len(motion.times) > 1 else 1
    ft, k = _frames(motion, n_frames)
    thetas = _interp_theta(model, motion, ft, k)
    # the scene is centred on the grasp so that meshcat's orbit target is on it
    centre, views = camera_views(motion)
    root = vis["dmocc"]
    root.delete()
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Cameras/default/rotated/<object>"].set_property("position", views[next(iter(VIEWS))])
    root.set_transform(_tf(p=-centre))
    viz = MeshcatVisualizer(model.pin_model, None, geom)
    viz.initViewer(viewer=root)
    viz.loadViewerModel(rootNodeName="hand", visual_color=None if has_meshes else SKIN)
    counts = {"hand_geometries": len(geom.geometryObjects), "frames": n_frames, "views": views}

    obj_T = _interp_object(motion, ft, k) if motion.q_obj is not None else None
    if motion.obj is not None:
        o = motion.obj
        material = g.MeshLambertMaterial(color=0x3a7bd5, opacity=0.85, transparent=True)
        if hasattr(o, "half_extents"):
            shape, inner = g.Box(2 * np.asarray(o.half_extents)), np.eye(4)
        elif hasattr(o, "half_length"):
            shape = g.Cylinder(2 * o.half_length, o.radius)
            inner = _tf(R=np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))  # meshcat's y axis onto d3
        else:
            shape, inner = g.Sphere(o.radius), np.eye(4)
        root["object/shape"].set_object(shape, material)
        root["object/shape"].set_transform(inner)
        root["object"].set_transform(obj_T[0])
    nc = len(motion.contact_bodies or [])
    scale = 0.0
    if nc:
        fmax = float(np.max(np.linalg.norm(motion.forces, axis=2))) if motion.forces is not None else 0.0
        scale = ARROW_LENGTH / fmax if fmax > 0 else 0.0
        half_angle = np.arctan(motion.mu) if motion.mu > 0 else 0.0
        for c in range(nc):
            root[f"contacts/digit_{c}"].set_object(g.Sphere(0.002), g.MeshLambertMaterial(color=0xd62728))
            root[f"contacts/object_{c}"].set_object(g.Sphere(0.0016), g.MeshLambertMaterial(color=0x1f3fbf))
            shaft = root[f"contacts/force_{c}/arrow/shaft"]
            shaft.set_object(g.Cylinder(1.0, 0.0006), g.MeshLambertMaterial(color=0xffb000))
            shaft.set_transform(_tf(p=[0, 0.5, 0]))
            if half_angle > 0:
                r = CONE_HEIGHT * np.tan(half_angle)
                cone = root[f"contacts/force_{c}/cone"]
                cone.set_object(g.Cylinder(CONE_HEIGHT, radiusTop=r, radiusBottom=0.0),
                                g.MeshLambertMaterial(color=0x2ca02c, opacity=0.25, transparent=True))
                cone.set_transform(_tf(p=[0, CONE_HEIGHT / 2, 0]))
        counts["contacts"] = nc
    # labels: one textured plate per node, shown while the animation is nearest to it, facing
    # the default view above the grasp
    toward, across, up = _screen_axes(VIEWS[next(iter(VIEWS))][0])
    half_view = np.linalg.norm(views[next(iter(VIEWS))]) * np.tan(_FOV / 2)  # half the height seen at the centre
    width = 0.8 * half_view
    label = _tf(R=np.column_stack([across, toward, np.cross(across, toward)]), p=centre + 0.7 * half_view * up)
    slow = (duration / (motion.times[-1] - motion.times[0])) if len(motion.times) > 1 else 1.0
    nearest = np.array([int(np.argmin(np.abs(motion.times - f))) for f in ft])
    for i, (phase, t) in enumerate(zip(motion.phases, motion.times)):
        text = f"{motion.title}: {phase}, node {i}/{len(motion.times) - 1}, t = {t:.3f} s"
        if len(motion.times) > 1:
            text += f" ({slow:.0f}x slower)"
        tex = g.ImageTexture(image=g.PngImage(_label_png(text)))
        root[f"labels/node_{i}"].set_object(g.Box([width, 1e-5, 0.04 * width]), g.MeshBasicMaterial(map=tex))
        root[f"labels/node_{i}"].set_transform(label)
    counts["labels"] = len(motion.times)

    def place(frame_vis, f):
        viz.viewer = frame_vis
        viz.display(thetas[f])
        if obj_T is not None:
            frame_vis["object"].set_transform(obj_T[f])
        if nc:
            i = k[f]
            s = (ft[f] - motion.times[i]) / (motion.times[i + 1] - motion.times[i]) if len(motion.times) > 1 else 0
            digit = _body_frames(model, thetas[f], motion.contact_bodies)
            force = (1 - s) * motion.forces[i] + s * motion.forces[min(i + 1, len(motion.times) - 1)]
            closed = bool(motion.closed[i] and motion.closed[min(i + 1, len(motion.times) - 1)])
            for c, (phi, D) in enumerate(digit):
                x = phi + D @ motion.rho[c]
                xo = obj_T[f][:3, :3] @ motion.rho_obj[c] + obj_T[f][:3, 3]
                frame_vis[f"contacts/digit_{c}"].set_transform(_tf(p=x))
                frame_vis[f"contacts/object_{c}"].set_transform(_tf(p=xo))
                length = scale * np.linalg.norm(force[c]) if closed else 0.0
                frame_vis[f"contacts/force_{c}"].set_transform(_tf(R=_rotation_y_to(-force[c]), p=xo))
                _scale(frame_vis[f"contacts/force_{c}/arrow"], [1.0, max(length, 1e-6), 1.0])
                _scale(frame_vis[f"contacts/force_{c}/cone"], [1.0] * 3 if closed else [1e-6] * 3)
        for i in range(len(motion.times)):
            _scale(frame_vis[f"labels/node_{i}"], [1.0] * 3 if i == nearest[f] else [1e-6] * 3)

    live = viz.viewer
    place(live, 0)
    if n_frames > 1:
        anim = animation.Animation(default_framerate=fps)
        for f in range(n_frames):
            with anim.at_frame(live, f) as frame:
                place(frame, f)
        viz.viewer = live
        live.set_animation(anim, play=True, repetitions=0)
    viz.viewer = live
    counts["meshes"] = counts["hand_geometries"] + (1 if motion.obj is not None else 0) + 4 * nc + counts["labels"]
    return counts


def export_html(motion: Motion, path: str | Path, duration: float = 6.0) -> int:
    """Write ``motion`` as one self-contained HTML file (three.js and meshcat inlined, no
    network needed to open it); returns its size in bytes. Starts a loopback meshcat
    server for the export only."""
    meshcat = require("meshcat", "the viewer")

    from dmocc.meshcat_server import start

    proc, zmq_url, _ = start()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat's "open http://..." for a server about to go
            vis = meshcat.Visualizer(zmq_url=zmq_url)
        views = build_scene(vis, motion, duration=duration)["views"]
        html = _with_view_buttons(vis.static_html(), views)
    finally:
        proc.kill()
        proc.wait()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html)
    return path.stat().st_size


def _with_view_buttons(page: str, views: dict[str, list[float]]) -> str:
    """The exported page with a button per named view (``VIEWS``) that moves the camera."""
    import html as markup
    import json

    buttons = "".join(f'<button onclick="dmoccView({markup.escape(json.dumps(name))})" style="margin:2px">'
                      f'{markup.escape(name)}</button>' for name in views)
    script = ("<script>const DMOCC_VIEWS = " + json.dumps(views) + ";\n"
              "function dmoccView(name) { viewer.set_property(['Cameras', 'default', 'rotated', '<object>'], "
              "'position', DMOCC_VIEWS[name]); viewer.controls.update(); viewer.set_dirty(); }</script>")
    panel = (f'<div id="dmocc-views" style="position:absolute;top:6px;left:6px;z-index:10;'
             f'font:12px sans-serif">views: {buttons}</div>')
    return page.replace("</body>", panel + script + "</body>", 1)


def view(motion, duration: float = 6.0, block: bool = True, echo=print):
    """Serve ``motion`` (a :class:`Motion`, a :class:`GraspSolution` or a solution
    directory) in a meshcat viewer on 127.0.0.1; prints the URL and, with ``block``,
    serves until interrupted. Returns ``(process, web_url)`` when not blocking."""
    meshcat = require("meshcat", "the viewer")

    from dmocc.meshcat_server import start

    if not isinstance(motion, Motion):
        motion = motion_from_solution(motion)
    proc, zmq_url, web_url = start()
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    counts = build_scene(vis, motion, duration=duration)
    if not block:
        echo(f"{motion.title}: {counts['frames']} frames; open {web_url}")
        return proc, web_url
    # SIGTERM (a closed terminal, `kill`, a CI timeout) stops the server as Ctrl-C does: the
    # server runs in its own session, so it would outlive us otherwise. The handler is in
    # place before the URL is printed (a SIGTERM right after it killed us before, server left)
    on_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if on_main else None
    try:
        echo(f"{motion.title}: {counts['frames']} frames; open {web_url} (Ctrl-C to stop)")
        while proc.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        proc.kill()
        proc.wait()
        if on_main:
            signal.signal(signal.SIGTERM, previous)
    return None


def _interrupt(signum, frame):
    raise KeyboardInterrupt
