"""Angles as angles (issue 18, item 3): outputs and measurements that are angles, inferred
from the coordinates they read, get errors and innovations wrapped to [-pi, pi]."""

from __future__ import annotations

import numpy as np
from conftest import SPECS

import itascc
from itascc.model import build_model


def test_angles_are_inferred_from_the_coordinates_kinds():
    m = build_model(itascc.parse_spec(SPECS / "contour_following.yaml"))
    angles_y = {n for n, a in zip(m.y_names, m.y_angle) if a}
    assert angles_y == {"y4", "y5", "y6", "y10"}  # the probe's and camera 1's angles
    assert {n for n, a in zip(m.z_names, m.z_angle) if a} == {"z3"}  # camera 2's tangent
    # joint outputs are not angles (a joint's limits make its angle no modular quantity)
    assert not any(a for n, a in zip(m.y_names, m.y_angle) if n.startswith("q."))


def test_an_angle_error_is_taken_the_short_way(tmp_path):
    """heading (a rotation's coordinate) asked 2 pi - 0.1 away from where it is: the row's
    feedback is K times -0.1, not K times 6.18."""
    base = itascc.parse_spec(SPECS / "laser_tracing.yaml")
    task = itascc.load(itascc.compile(SPECS / "laser_tracing.yaml", tmp_path / "a").path)
    theta = float(task.manifest["chi_f_nominal"][base.loops[0].features.index(
        next(f for f in base.loops[0].features if f[0] == "theta_s"))])
    spec = tmp_path / "heading.yaml"
    target = theta + 2 * np.pi - 0.1
    spec.write_text(
        f"task: heading\nextends: {SPECS}/laser_tracing.yaml\noutputs:\n  heading: theta_s\n"
        "constraints:\n  - {output: spot_x, equal: 0.0}\n  - {output: spot_y, equal: 0.0}\n"
        "  - {output: distance, equal: 0.38}\n  - {output: tilt_x, equal: 0.0}\n"
        f"  - {{output: heading, equal: {target!r}, gain: 2.0}}\n")
    task = itascc.load(itascc.compile(spec, tmp_path / "b").path)
    assert task.manifest["angles"]["y"][task.index("y", "heading")]
    c = task.controller("pinv")
    c.step(task.q_nominal, [np.nan], 0.0)
    d = c.diagnostics()
    i = task.index("y", "heading")
    assert abs(d["y"][i] - theta) < 1e-9
    assert abs(d["b"][i] - 2.0 * -0.1) < 1e-9


def test_an_angle_innovation_is_wrapped(tasks):
    task = tasks["contour_following"]
    c = task.controller("pinv")
    q = task.q_nominal
    z = np.full(6, np.nan)
    c.step(q, z, 0.0)
    zhat = task.measurements(q, c.estimate()["chi_u"])
    iz = task.index("z", "z3")
    z[iz] = zhat[iz] + 2 * np.pi + 0.01  # a tangent one turn and 0.01 rad away
    c.step(q, z, 0.002)
    assert abs(c.estimate()["innovation"][iz] - 0.01) < 1e-3


def _heading_bounded(tmp_path, bound: str):
    """laser_tracing with its heading (theta_s, a rotation's coordinate) as an output under
    ``bound``; the task and the heading's nominal value."""
    base = itascc.parse_spec(SPECS / "laser_tracing.yaml")
    task = itascc.load(itascc.compile(SPECS / "laser_tracing.yaml", tmp_path / "a").path)
    theta = float(task.manifest["chi_f_nominal"][base.loops[0].features.index(
        next(f for f in base.loops[0].features if f[0] == "theta_s"))])
    spec = tmp_path / "bounded.yaml"
    spec.write_text(
        f"task: bounded\nextends: {SPECS}/laser_tracing.yaml\noutputs:\n  heading: theta_s\n"
        "constraints:\n  - {output: spot_x, equal: 0.0}\n  - {output: spot_y, equal: 0.0}\n"
        "  - {output: distance, equal: 0.38}\n  - {output: tilt_x, equal: 0.0}\n"
        f"  - {{output: heading, {bound.format(theta=theta)}, gain: 2.0, level: 2}}\n")
    return itascc.load(itascc.compile(spec, tmp_path / "b").path), theta


def test_an_angle_bound_reads_the_angle_within_pi_of_it(tmp_path):
    """heading bounded above one turn less 0.1 rad ahead of where it is: as an angle it is 0.1
    past the bound (the value turns away is the same angle), so the row is on, pulling back by
    K 0.1 the short way, and the heading is reported unmet; the qp holds its rate to the same
    bound. (Read as a number the bound was 6.18 away and the row off.)"""
    task, theta = _heading_bounded(tmp_path, "at_most: {theta!r} + 6.283185307179586 - 0.1")
    i = task.index("y", "heading")
    assert task.manifest["angles"]["y"][i]
    c = task.controller("pinv")
    c.step(task.q_nominal, [np.nan], 0.0)
    d = c.diagnostics()
    assert d["active"][i] == 1 and "heading" in d["active_inequalities"]
    assert abs(d["b"][i] - 2.0 * -0.1) < 1e-9
    assert "heading" in d["unmet_inequalities"]
    y = d["y"].copy()
    y[i] = np.inf  # not finite: read as it is (no angle to take within pi)
    assert c._bound_view(y)[i] == np.inf
    qp = task.controller("qp")
    qd = qp.step(task.q_nominal, [np.nan], 0.0)
    A, _ = task.jacobians(task.q_nominal, task.chi_u0)
    assert A[i] @ qd <= 2.0 * -0.1 + 1e-6
    # within the band's middle's pi: a band around the heading's own value is met, and off
    task, theta = _heading_bounded(tmp_path / "c", "at_least: {theta!r} - 6.383185307179586, "
                                   "at_most: {theta!r} - 6.183185307179586")
    c = task.controller("pinv")
    c.step(task.q_nominal, [np.nan], 0.0)
    d = c.diagnostics()
    assert d["active"][task.index("y", "heading")] == 0 and not d["unmet_inequalities"]
