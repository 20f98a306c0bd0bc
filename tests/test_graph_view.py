"""``itascc graph`` and ``itascc view`` on the task specs and on a spec of another shape: every
frame and loop named, nothing remote, the page rendered by headless Chromium without errors,
its kinematics equal to the compiler's, its sliders moving the frames, a log replayed."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from itascc.cli import main
from itascc.compiler import analyse
from itascc.graph import write_graph
from itascc.lower import solve_features
from itascc.model import _FrameTree
from itascc.spec.parse import WORLD, parse_spec
from itascc.viewer import write_view

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "task_specs/contour_following.yaml"
SPECS = [ROOT / f"task_specs/{n}.yaml" for n in ("contour_following", "laser_tracing",
                                                   "two_arm_carry", "panda_figure")]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

URDF = """<?xml version="1.0"?>
<robot name="slider">
  <material name="teal"><color rgba="0.1 0.6 0.6 1"/></material>
  <link name="base"><visual><geometry><box size="0.2 0.2 0.1"/></geometry>
    <material name="teal"/></visual></link>
  <joint name="turn" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0.3"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" velocity="1" effort="10"/></joint>
  <link name="arm"><visual><origin xyz="0.2 0 0" rpy="0 1.5708 0"/>
    <geometry><cylinder radius="0.03" length="0.4"/></geometry></visual></link>
  <joint name="push" type="prismatic"><parent link="arm"/><child link="hand"/>
    <origin xyz="0.4 0 0" rpy="0.2 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.3" velocity="0.5" effort="10"/></joint>
  <link name="hand"><visual><geometry><mesh filename="hand.obj" scale="0.5 0.5 0.5"/>
    </geometry></visual></link>
  <joint name="tip" type="fixed"><parent link="hand"/><child link="tool"/>
    <origin xyz="0.05 0 0"/></joint>
  <link name="tool"><visual><geometry><sphere radius="0.02"/></geometry></visual></link>
</robot>
"""
OBJ = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
SPEC = """task: own_shape
robots:
  slider:
    urdf: slider.urdf
    base: {xyz: [0.2, -0.3, 0.5], rpy: [0, 0.4, 1.0]}
    joints: [turn, push]
    q_nominal: [0.3, 0.1]
frames:
  shelf: {on: world, xyz: [0.8, 0.2, 0.3], motion: [{tz: h_u}, {rx: a_u}]}
  grip: {on: slider/tool, xyz: [0.01, 0, 0], rpy: [0, 0, 0.2]}
  mark: {on: shelf, xyz: [0.1, 0, 0]}
uncertainty:
  shelf_pose: {coords: [h_u, a_u], sigma0: [0.02, 0.05]}
loops:
  touch:
    o1: shelf
    o2: grip
    features: {px: 0.0, py: 0.0, pz: 0.0, ea: 0.0, eb: 0.0, ec: 0.0}
    o1_to_f1: [{xyz: [px, py, pz]}]
    f1_to_f2: [{euler_zyx: [ea, eb, ec]}]
    o2_to_f2: [{rz: pi/2}]
  look:
    o1: world
    f1: mark
    o2: grip
    features: {lx: 0.0, ly: 0.0, lz: 0.0, la: 0.0, lb: 0.0, lc: 0.0}
    f1_to_f2: [{xyz: [lx, ly, lz]}, {euler_xyz: [la, lb, lc]}]
    f2_to_o2: []
outputs:
  gap: pz
  side: px + 2 * slider.push
constraints:
  - {output: gap, equal: 0.0}
  - {output: side, at_most: 0.5, level: 2}
measurements:
  dist: {expr: pz + h_u, sigma: 0.001}
"""


@pytest.fixture(scope="module")
def own_spec(tmp_path_factory):
    d = tmp_path_factory.mktemp("own")
    (d / "slider.urdf").write_text(URDF)
    (d / "hand.obj").write_text(OBJ)
    (d / "spec.yaml").write_text(SPEC)
    return d / "spec.yaml"


def _all_specs(own_spec):
    return [*SPECS, own_spec]


def _frame_names(spec_path):
    """The frames a picture of the spec must name: world, the robots, the links frames hang
    on, the spec's frames, each loop's f1 and f2 that the spec does not name."""
    spec = parse_spec(spec_path)
    names = [WORLD, *(r.name for r in spec.robots),
             *sorted({f.parent for f in spec.frames if "/" in f.parent}),
             *(f.name for f in spec.frames)]
    for lp in spec.loops:
        names += [n for n, given in ((f"{lp.name}.f1", lp.f1), (f"{lp.name}.f2", lp.f2))
                  if given is None]
    return spec, names


# ------------------------------------------------------------------------------ graph


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed "
                    "(Debian: graphviz; make setup installs it)")
def test_graph_names_every_frame_and_loop(own_spec, tmp_path):
    for path in _all_specs(own_spec):
        spec, frames = _frame_names(path)
        svg = write_graph(path, tmp_path / f"{spec.name}.svg").read_text()
        texts = {html_unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg)}
        joined = " ".join(texts)
        for n in frames:
            assert n in texts or re.search(rf"(^|\s){re.escape(n)}(\s|$)", joined), \
                (spec.name, n)
        for lp in spec.loops:
            assert any(t.startswith(f"loop {lp.name}:") or t.startswith(f"{lp.name}:")
                       for t in texts), (spec.name, lp.name)
        for o in spec.outputs:
            assert o.joint is not None or o.name in texts, (spec.name, o.name)
        for z in spec.measurements:
            assert z.name in texts, (spec.name, z.name)
        assert "<!DOCTYPE" not in svg and "<image" not in svg
        assert not re.search(r"(href|src)=\"(https?:)?//", svg)


def html_unescape(s):
    import html

    return html.unescape(s).strip()


def test_graph_dot_text_and_bad_spec(tmp_path, capsys):
    out = tmp_path / "t.dot"
    assert main(["graph", str(PAPER), "-o", str(out)]) == 0
    assert out.read_text().startswith("digraph task {")
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER.read_text().replace("    o1: workpiece\n    o2: probe",
                                             "    o1: workpeice\n    o2: probe"))
    capsys.readouterr()
    for cmd in (["graph", str(bad), "-o", str(tmp_path / "b.svg")],
                ["view", str(bad), "-o", str(tmp_path / "b.html")]):
        assert main(cmd) == 1
        err = capsys.readouterr().err
        assert re.search(rf"{re.escape(str(bad))}:\d+:\d+: loops\.a\.o1: unknown frame "
                         "'workpeice'", err), err
    assert not (tmp_path / "b.svg").exists() and not (tmp_path / "b.html").exists()


# ------------------------------------------------------------------------------ the page


def _launch():
    pw = pytest.importorskip("playwright.sync_api")
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (Debian: chromium; make setup installs it)")
    p = pw.sync_playwright().start()
    browser = p.chromium.launch(executable_path=CHROMIUM, args=[
        "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
    return p, browser


@pytest.fixture(scope="module")
def browser():
    p, b = _launch()
    yield b
    b.close()
    p.stop()


def _open(browser, html: Path):
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    problems, requests = [], []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(html.resolve().as_uri())
    page.wait_for_function("window.itascc && window.itascc.ready", timeout=30000)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    return page, problems, requests


def test_pages_render_every_frame_and_loop(browser, own_spec, tmp_path):
    for path in _all_specs(own_spec):
        spec, frames = _frame_names(path)
        html = write_view(path, tmp_path / f"{spec.name}.html")
        text = html.read_text()
        assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)
        page, problems, requests = _open(browser, html)
        try:
            assert problems == [], (spec.name, problems)
            assert requests == [html.resolve().as_uri()], (spec.name, requests)
            info = page.evaluate("""() => ({frames: itascc.frames, loops: itascc.loops,
                webgl: itascc.webgl, renders: itascc.renders,
                labels: [...document.querySelectorAll('.frame-label[data-frame]')]
                    .map(e => e.textContent),
                status: itascc.state.status})""")
            assert info["webgl"] and info["renders"] > 0
            assert sorted(info["frames"]) == sorted(frames), spec.name
            assert sorted(info["labels"]) == sorted(frames), spec.name
            assert info["loops"] == [lp.name for lp in spec.loops]
            assert all(s["closed"] for s in info["status"].values()), info["status"]
            side = page.inner_text("#side")
            for lp in spec.loops:
                assert f"{lp.name}:" in side
            for c in spec.constraints:
                assert c.output in side
            assert "rank check at the nominal configuration" in side
        finally:
            page.close()


def _compiler_poses(path):
    """World poses of every frame of the tree (CasADi, the compiler's model) and of every link
    the compiler can place, as Functions of (q, chi_u)."""
    lw = analyse(path, strict=False)
    m = lw.model
    spec = m.spec
    env = dict(spec.constants)
    env.update({n: m.chi_u[i] for i, n in enumerate(m.u_names)})
    q_of, k = {}, 0
    for r in spec.robots:
        q_of[r.name] = m.q[k:k + len(r.joints)]
        k += len(r.joints)
    tree = _FrameTree(spec, {rk.name: rk for rk in m.robots}, q_of, env)
    names = [WORLD, *(r.name for r in spec.robots), *(f.name for f in spec.frames)]
    for rk, r in zip(m.robots, spec.robots):
        for link in rk.links:
            try:
                rk.link_pose(link, q_of[r.name])
            except Exception:  # beyond a joint the task does not list (the Panda's fingers)
                continue
            names.append(f"{r.name}/{link}")
    exprs = [tree.pose(WORLD, n) for n in names]
    subs_from = [ca.vertcat(L, e) for L, e, _ in tree.links.values()]
    subs_to = [ca.vertcat(ca.vec(T[:3, :4]), ca.SX.zeros(6)) for _, _, T in tree.links.values()]
    exprs = [ca.substitute([x], subs_from, subs_to)[0] for x in exprs]
    fn = ca.Function("poses", [m.q, m.chi_u], [ca.vertcat(*[ca.vec(x.T) for x in exprs])])
    return lw, names, fn


def test_page_kinematics_equal_the_compilers(browser, own_spec, tmp_path):
    rng = np.random.default_rng(3)
    for path in (PAPER, ROOT / "task_specs/panda_figure.yaml", own_spec):
        lw, names, fn = _compiler_poses(path)
        m = lw.model
        html = write_view(path, tmp_path / f"{m.spec.name}.html")
        page, problems, _ = _open(browser, html)
        try:
            for trial in range(3):
                q = m.q_nominal + (0.0 if trial == 0 else rng.uniform(-0.05, 0.05, m.q.numel()))
                u = m.chi_u0 + (0.0 if trial == 0 else rng.uniform(-0.01, 0.01, m.chi_u.numel()))
                ref = np.asarray(fn(q, u)).reshape(len(names), 16)
                got = page.evaluate("([q, u]) => itascc.treePoses(q, u)", [q.tolist(),
                                                                            u.tolist()])
                for n, r in zip(names, ref):
                    assert np.max(np.abs(np.array(got[n]) - r)) < 1e-9, (m.spec.name, n)
                # the loops closed in the page: the compiler's chi_f
                f_ref, res, _ = solve_features(lw.functions["gn"], q, lw.chi_f_nominal, u,
                                               m.p0, max_iter=60)
                f_page = page.evaluate("([q, u, f]) => itascc.closeLoops(q, u, f).chiF",
                                       [q.tolist(), u.tolist(), lw.chi_f_nominal.tolist()])
                assert res < 1e-8  # converged (its residual before the last Newton step)
                assert np.max(np.abs(np.array(f_page) - f_ref)) < 1e-9, m.spec.name
            assert problems == []
        finally:
            page.close()


def test_sliders_move_the_frames_and_hover_names_them(browser, tmp_path):
    html = write_view(PAPER, tmp_path / "paper.html")
    page, problems, _ = _open(browser, html)
    try:
        before = page.evaluate("() => JSON.parse(JSON.stringify(itascc.poses))")
        box0 = page.locator('.frame-label[data-frame="workpiece"]').bounding_box()
        page.locator("#q1").fill("-1.1")  # robot1's shoulder lift
        page.wait_for_function("itascc.state.q[1] === -1.1")
        after = page.evaluate("() => itascc.poses")
        box1 = page.locator('.frame-label[data-frame="workpiece"]').bounding_box()
        moved = {n for n in before if np.max(np.abs(np.subtract(before[n], after[n]))) > 1e-6}
        assert {"robot1/tool0", "workpiece", "camera1", "a.f1", "b.f1", "d.f1"} <= moved
        assert not moved & {"world", "robot1", "robot2", "robot2/tool0", "probe", "person"}
        assert abs(box1["x"] - box0["x"]) + abs(box1["y"] - box0["y"]) > 2
        status = page.evaluate("() => itascc.state.status")
        assert all(s["closed"] for s in status.values())
        page.locator("#u6").fill("-3.0")  # x_p: the person walks
        page.wait_for_function("itascc.state.u[6] === -3.0")
        assert abs(page.evaluate("() => itascc.poses.person[3]") + 3.0) < 1e-12
        page.locator('.frame-label[data-frame="person_head"]').hover(timeout=5000)
        tip = page.inner_text("#tip")
        assert tip.startswith("person_head\nxyz -3.0000 0.0000 1.7000 m") and "rpy" in tip
        shot = os.environ.get("ITASCC_SCREENSHOT")
        page.locator("#q1").fill("-1.3328")
        page.wait_for_function("itascc.state.q[1] === -1.3328")
        page.mouse.move(5, 5)
        if shot:  # the README's picture: ITASCC_SCREENSHOT=tests/golden/view_contour_following.png
            page.screenshot(path=shot)
        assert problems == []
    finally:
        page.close()


def test_replay_of_a_log(browser, tmp_path):
    lw = analyse(PAPER, strict=False)
    m = lw.model
    n = 50
    t = np.linspace(0, 1, n)
    q = m.q_nominal + np.outer(np.sin(t), np.r_[0.0, 0.05, 0, 0, 0, 0, 0.1, 0, 0, 0, 0, 0])
    u = np.tile(m.chi_u0, (n, 1))
    u[:, m.u_names.index("x_p")] = -3.6 + t
    cols = ["t", *m.q_names, *[f"qdot.{x}" for x in m.q_names], *[f"chi_u.{x}" for x in m.u_names],
            "true.force_N", "true.contact_x", "true.contact_y", "true.walker.x", "true.walker.y"]
    table = np.c_[t, q, np.zeros_like(q), u, np.full(n, 30.0), 0.1 * np.cos(t), 0.1 * np.sin(t),
                  -4 + t, 0.5 * t]
    log = tmp_path / "log.csv"
    np.savetxt(log, table, delimiter=",", header=",".join(cols) + "\n# person_source: test",
               comments="", fmt="%.9g")
    html = tmp_path / "run.html"
    assert main(["view", str(PAPER), "--log", str(log), "-o", str(html)]) == 0
    page, problems, requests = _open(browser, html)
    try:
        page.wait_for_function("itascc.state.q[1] !== itascc.data.q_nominal[1] || true")
        assert page.evaluate("() => itascc.persons") == ["walker"]
        assert page.evaluate("() => itascc.data.log.t.length") == n
        page.evaluate(f"() => itascc.seek({n - 1})")
        got = page.evaluate("() => [itascc.state.q, itascc.state.u, itascc.poses.person]")
        assert np.allclose(got[0], q[-1], atol=1e-8) and np.allclose(got[1], u[-1], atol=1e-8)
        assert abs(got[2][3] - u[-1, m.u_names.index("x_p")]) < 1e-8
        assert "Replay: log.csv" in page.inner_text("#side")
        assert problems == [] and len(requests) == 1
    finally:
        page.close()
    bad = tmp_path / "other.csv"
    bad.write_text("t,arm.joint\n0,1\n")
    assert main(["view", str(PAPER), "--log", str(bad), "-o", str(tmp_path / "x.html")]) == 1
