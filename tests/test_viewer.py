"""The viewer and the HTML export in headless Chromium (Debian's package, driven by
Playwright without a browser download), and the figures of a stored result."""

import io
import os
import shutil
import tempfile
import time

import numpy as np
import pytest

from dmocc.viewer import export_html, motion_from_solution, motion_from_trajectory, view

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage"]
browser_needed = pytest.mark.skipif(not os.path.exists(CHROMIUM) and not os.environ.get("DMOCC_REQUIRE_BROWSER"),
                                    reason="needs Debian's chromium (apt-get install -y chromium; .ci/run does)")


@pytest.fixture(scope="module")
def solution_dir(tip_pinch_j0, tmp_path_factory):
    _, sol = tip_pinch_j0
    before = sol.info.get("quality")
    sol.info["quality"] = {"Q1": 0.004, "Q2": 0.05}
    try:
        return sol.save(tmp_path_factory.mktemp("solution") / "J0")
    finally:  # the shared solution stays as it was
        if before is None:
            sol.info.pop("quality")
        else:
            sol.info["quality"] = before


@pytest.fixture(scope="module")
def html(solution_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("html") / "grasp.html"
    size = export_html(motion_from_solution(solution_dir), path)
    print(f"exported HTML: {size / 1e6:.2f} MB")
    return path, size


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                   viewport={"width": 800, "height": 600})
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


def _foreground(png: bytes, top: int = 30, threshold: int = 40) -> float:
    """Fraction of pixels that differ from their row's median colour: meshcat's background
    is a vertical gradient (one colour per row), so these are drawn geometry."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)[top:]
    return float((np.abs(img - np.median(img, axis=1, keepdims=True)).sum(2) > threshold).mean())


def _open(ctx, url, offline=False):
    page = ctx.new_page()
    errors, requests = [], []
    page.on("pageerror", lambda e: errors.append(str(e)))
    # a failed request is logged without its URL; responses tell which (meshcat has no favicon)
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" and "Failed to load resource" not in m.text
            else None)
    page.on("response", lambda r: errors.append(f"{r.status} {r.url}") if r.status >= 400
            and not r.url.endswith("/favicon.ico") else None)
    if offline:
        def route(r):
            requests.append(r.request.url)
            if r.request.url.startswith(("file:", "data:")):
                r.continue_()
            else:
                r.abort()
        page.route("**/*", route)
    page.goto(url)
    page.wait_for_function("() => typeof viewer !== 'undefined' && viewer.animator && viewer.animator.duration > 0",
                           timeout=30000)
    return page, errors, requests


def _rendered(page, timeout=30.0) -> bytes:
    t0 = time.monotonic()
    while True:
        png = page.screenshot()
        if _foreground(png) > 0.01 or time.monotonic() - t0 > timeout:
            return png
        page.wait_for_timeout(300)


def _seek(page, fraction: float) -> np.ndarray:
    from PIL import Image

    page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration * {fraction}); }}")
    page.wait_for_timeout(400)
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def test_exported_html_is_self_contained_and_small(html):
    path, size = html
    text = path.read_text()
    assert size < 5e6, f"{size / 1e6:.2f} MB"
    assert "http://" not in text.replace("http://www.w3.org/1999/xhtml", "")
    assert "https://" not in text


@browser_needed
def test_exported_html_draws_and_animates_offline(html, browser):
    path, _ = html
    page, errors, requests = _open(browser, path.as_uri(), offline=True)
    assert _foreground(_rendered(page)) > 0.01, "only the background was drawn"
    start, middle, end = _seek(page, 0.0), _seek(page, 0.5), _seek(page, 1.0)
    assert (np.abs(start - end).sum(2) > 40).mean() > 0.005  # the hand moved
    assert (np.abs(start - middle).sum(2) > 40).mean() > 0.002
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    assert not errors, errors
    page.close()


@browser_needed
def test_exported_html_opens_on_the_grasp_with_named_views(html, browser):
    """The camera starts on the grasp (the contact digits and the object fill the view) and a
    button per named view moves it: the whole arm from further away, the thumb side from the
    radial side (+y of the hand's world, three.js -z)."""
    from dmocc.viewer import VIEWS

    path, _ = html
    page, errors, _ = _open(browser, path.as_uri(), offline=True)
    _rendered(page)
    assert page.locator("#dmocc-views button").all_inner_texts() == list(VIEWS)

    def camera():
        return np.array(page.evaluate("() => { const v = viewer.camera.position.clone(); "
                                      "viewer.camera.getWorldPosition(v); return [v.x, v.y, v.z]; }"))

    grasp = camera()
    assert 0.05 < np.linalg.norm(grasp) < 0.4  # m from the object
    page.click("text=whole arm")
    page.wait_for_timeout(300)
    assert np.linalg.norm(camera()) > 2 * np.linalg.norm(grasp)
    page.click("text=thumb side")
    page.wait_for_timeout(300)
    assert camera()[2] < 0 < grasp[2]
    assert not errors, errors
    page.close()


@browser_needed
def test_first_frame_shows_object_and_contact_digits_on_a_tenth_of_the_canvas(solution_dir, html, browser):
    """Issue 27: at the first frame of the tip pinch the object and both contact digits (every
    link of the index and the thumb, from the hand's description) cover >= 10 % of the
    800 x 600 canvas. Measured from the screenshot with every other drawing hidden."""
    from dmocc.solution import GraspSolution
    from hand_models import load_hand
    from hand_models.description import load_description

    sol = GraspSolution.load(solution_dir)
    digits = load_description(load_hand(sol.info["hand"])).digits
    keep = [link for chain in digits.values() if set(chain) & set(sol.info["contacts"]) for link in chain]
    assert {"index_distal", "thumb_distal", "index_proximal", "thumb_metacarpal"} <= set(keep)
    path, _ = html
    page, errors, _ = _open(browser, path.as_uri(), offline=True)
    _rendered(page)
    _seek(page, 0.0)
    hidden = page.evaluate("""(keep) => {
        const root = viewer.scene_tree.find(['meshcat', 'dmocc']);
        let hidden = 0;
        for (const name of ['contacts', 'labels']) { root.children[name].set_property('visible', false); hidden++; }
        for (const [name, node] of Object.entries(root.children['hand'].children['visuals'].children))
            if (!keep.some(link => name.startsWith(link + '_'))) { node.set_property('visible', false); hidden++; }
        viewer.set_dirty();
        return hidden; }""", keep)
    assert hidden == 2 + 2  # contacts, labels; forearm and palm
    page.wait_for_timeout(400)
    png = page.screenshot()
    covered = _foreground(png, top=0)
    print(f"object and contact digits cover {covered:.1%} of the first frame")
    assert covered >= 0.10, covered
    assert not errors, errors
    page.close()


@browser_needed
def test_live_viewer_draws_and_listens_on_loopback_only(solution_dir, browser):
    proc, url = view(solution_dir, block=False, echo=lambda s: None)
    try:
        port = int(url.split(":")[2].split("/")[0])
        listening = [line.split() for line in open("/proc/net/tcp").read().splitlines()[1:]]
        local = [row[1] for row in listening if row[3] == "0A" and int(row[1].split(":")[1], 16) == port]
        assert local == ["0100007F:%04X" % port], local  # 127.0.0.1 only
        page, errors, _ = _open(browser, url)
        assert _foreground(_rendered(page)) > 0.01
        assert (np.abs(_seek(page, 0.0) - _seek(page, 1.0)).sum(2) > 40).mean() > 0.005
        assert not errors, errors
        page.close()
    finally:
        proc.kill()
        proc.wait()


def _listening(port: int) -> bool:
    rows = [line.split() for line in open("/proc/net/tcp").read().splitlines()[1:]]
    return any(row[3] == "0A" and int(row[1].split(":")[1], 16) == port for row in rows)


def test_dmocc_view_stops_its_server_on_sigterm(solution_dir):
    """``dmocc view`` killed with SIGTERM (not only Ctrl-C) takes its meshcat server with it."""
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "dmocc", "view", str(solution_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while "open http" not in line:
            line = proc.stdout.readline()
            assert line, "dmocc view ended before serving"
        port = int(line.split("open http://127.0.0.1:")[1].split("/")[0])
        assert _listening(port)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        deadline = time.time() + 5
        while _listening(port) and time.time() < deadline:
            time.sleep(0.1)
        assert not _listening(port)
    finally:
        proc.kill()


def test_any_urdf_and_trajectory_can_be_exported(tmp_path, models, capsys):
    """A simulate()-style trajectory of the Allegro hand (URDF meshes) and of the full hand;
    the export does not advertise the URL of its temporary server."""
    for name in ("allegro", "full_hand"):
        model = models(name)
        hi = model.pin_model.upperPositionLimit
        q0 = model.theta_ref
        if name == "allegro":
            thetas = [q0 + s * 0.6 * (hi - q0) for s in np.linspace(0, 1, 10)]
        else:
            thetas = [model.integrate(q0, s * 0.3 * np.ones(model.nu)) for s in np.linspace(0, 1, 10)]
        size = export_html(motion_from_trajectory(model, np.linspace(0, 1, 10), thetas), tmp_path / f"{name}.html")
        assert 0 < size < 6e6
    printed = capsys.readouterr()
    assert "http://" not in printed.out + printed.err
    with pytest.raises(ValueError, match="times must increase"):
        motion_from_trajectory(models("full_hand"), [0.0, 0.0], [models("full_hand").theta_ref] * 2)


def test_plot_command_writes_every_figure(solution_dir, capsys):
    from dmocc.cli import main

    assert main(["plot", str(solution_dir)]) == 0
    for name in ("torques", "contact_forces", "contact_points", "quality", "snapshot"):
        for ext in ("png", "svg"):
            assert (solution_dir / f"{name}.{ext}").stat().st_size > 1000, name
    assert main(["plot", str(solution_dir / "nothing")]) == 2


def test_plot_draws_the_joints_asked_for(solution_dir, capsys):
    """Every joint's torque by default (13 panels), the ones named with --joints, and an
    unknown joint named in the error."""
    import matplotlib.image

    from dmocc.cli import main

    assert main(["plot", str(solution_dir)]) == 0
    every = matplotlib.image.imread(solution_dir / "torques.png").shape
    assert main(["plot", str(solution_dir), "--joints", "index_pip,thumb_ip"]) == 0
    two = matplotlib.image.imread(solution_dir / "torques.png").shape
    assert two[0] < every[0] and two[1] < every[1]
    capsys.readouterr()
    assert main(["plot", str(solution_dir), "--joints", "index_pipp"]) == 2
    assert "no joint 'index_pipp'" in capsys.readouterr().err


@browser_needed
def test_the_report_is_one_offline_page_with_tables_figures_and_animation(solution_dir, browser, tmp_path):
    """dmocc report on a study of two solutions: one file; opened from disk with every request
    outside it refused, it has a section per part and per solution, each drawn (a non-empty
    screenshot), every table filled and every figure of the study decoded, and each
    solution's embedded animation draws and seeks (start and end differ); no JavaScript error."""
    import shutil

    from dmocc.cli import main
    from dmocc.report import FIGURES

    study = tmp_path / "study"
    for name in ("J0", "J1"):
        shutil.copytree(solution_dir, study / name, ignore=shutil.ignore_patterns("*.png", "*.svg"))
    path = tmp_path / "report.html"
    assert main(["report", str(study), "-o", str(path)]) == 0
    page = browser.new_page()
    errors, outside = [], []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)

    def route(r):
        if r.request.url.startswith(("file:", "data:", "about:")):
            r.continue_()
        else:
            outside.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.goto(path.as_uri())
    sections = ("summary", "audit", "figures", "J0", "J1")
    assert page.locator("nav a").all_inner_texts() == ["summary", "audit", "figures", "J0", "J1"]
    for section in sections:
        assert page.locator(f"#{section}").count() == 1, section
    assert page.locator("#summary table").count() >= 3  # solutions, objectives, durations (and quality)
    for table in page.locator("table").all():
        assert table.locator("td").count() > 0
    assert page.locator("#audit table td").count() > 10
    drawn = [name for name, _ in FIGURES if (study / f"{name}.png").is_file()]
    assert len(drawn) >= 3 and page.locator("#figures img").count() == len(drawn)
    decoded = page.evaluate("() => Array.from(document.images).map(i => i.complete && i.naturalWidth > 0)")
    assert decoded and all(decoded), decoded
    for o in ("J0", "J1"):
        page.locator(f"#{o} iframe").scroll_into_view_if_needed()
        frame = page.locator(f"#{o} iframe").element_handle().content_frame()
        frame.wait_for_function("() => typeof viewer !== 'undefined' && viewer.animator && viewer.animator.duration > 0",
                                timeout=30000)
        shots = []
        for fraction in (0.0, 1.0):
            frame.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration * {fraction}); }}")
            page.wait_for_timeout(500)
            shots.append(page.locator(f"#{o} iframe").screenshot())
        assert _foreground(shots[0]) > 0.01, o
        from PIL import Image

        start, end = (np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int) for png in shots)
        assert (np.abs(start - end).sum(2) > 40).mean() > 0.005, f"{o}: the animation did not move"
    for section in sections:
        png = page.locator(f"#{section}").screenshot()
        assert _foreground(png, top=0) > 0.005, f"section {section} looks empty"
    assert not errors and not outside, (errors, outside)
    page.close()


def test_figures_show_every_solution_and_keep_legends_off_the_data(solution_dir, tmp_path, monkeypatch):
    """Two equal solutions (X0 and a copy as X1): in every torque and force panel both curves
    are drawn with different widths or dash patterns, so neither hides the other, and the
    torque figure says that they are equal; no legend's box overlaps an axes' box."""
    import shutil

    from dmocc import plots

    study = tmp_path / "study"
    for name in ("J0", "J1"):
        shutil.copytree(solution_dir, study / name, ignore=shutil.ignore_patterns("*.png", "*.svg"))
    figures, overlaps = {}, []
    save = plots._save_with_legend

    def keep(fig, path, rows):
        out = save(fig, path, rows)
        figures[path.name] = fig
        renderer = fig.canvas.get_renderer()  # the layout as saved
        for legend in fig.legends:
            box = legend.get_window_extent(renderer)
            overlaps.extend(path.name for ax in fig.axes
                            if ax.get_visible() and box.overlaps(ax.get_window_extent(renderer)))
        return out

    monkeypatch.setattr(plots, "_save_with_legend", keep)
    plots.plot_directory(study)
    assert {"torques", "contact_forces", "contact_points", "quality"} <= set(figures)
    assert "equal solutions (every torque within 1e-9 N m): X0 = X1" in figures["torques"].get_suptitle()
    for name in ("torques", "contact_forces"):
        for ax in figures[name].axes:
            if not ax.get_visible():
                continue
            lines = ax.get_lines()
            assert len(lines) == 2, name
            a, b = lines
            np.testing.assert_array_equal(a.get_ydata(), b.get_ydata())  # the same data ...
            assert (a.get_linewidth(), a.get_linestyle()) != (b.get_linewidth(), b.get_linestyle())  # ... drawn apart
    assert not overlaps, overlaps


def test_the_contact_point_figure_reads_a_box_face_from_the_saved_layout(solution_dir):
    """A box object's contact points are drawn in their face's coordinates, which the figures
    read from the solution's metadata (``dmocc plot`` on a palmar pinch study failed on this
    before 2026-12-24: the figures asked the problem's geometry for the faces)."""
    from dmocc.plots import _Layout, _object_coordinates
    from dmocc.solution import GraspSolution
    from hand_models.objects import Box

    layout = _Layout.of(GraspSolution.load(solution_dir))
    assert layout.nc == len(layout.faces) == len(layout.bodies) >= 2
    box = _Layout(layout.joint_names, ["a", "b"], Box((0.012, 0.012, 0.012), 0.02), ["left", "top"])
    assert _object_coordinates(box, 0, np.array([0.001, -0.012, 0.003])) == pytest.approx((1.0, 3.0))
    assert _object_coordinates(box, 1, np.array([0.001, 0.002, 0.012])) == pytest.approx((1.0, 2.0))
