"""The controller of a compiled task: configuration from the manifest, run-time settings by
name, and diagnostics. ``step`` itself is the generated C (bound directly, no Python layer):

    ctrl = task.controller("pinv")          # or "qp"
    ctrl.reset(q0)
    qdot = ctrl.step(q, z, t)               # z: measurements, NaN where absent this cycle

Per constraint row the setpoint is ``ydot_d + K (y_d - y_hat) + (B chi_u_dot)`` (rate rows:
feed-forward only); the levels are solved in priority order, each in the null space of the
ones above (pinv) or as a QP that keeps the levels above (qp). See ``itascc/csrc``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from itascc import contract
from itascc.errors import InputError
from itascc.spec.yamlsrc import MAX_NUMBER

SOLVERS = {name: i for i, name in enumerate(contract.SOLVERS)}
_KIND = {name: i for i, name in enumerate(contract.ROW_KINDS) if name != "none"}
_PROFILE = {name: i for i, name in enumerate(contract.PROFILES)}
STATUS = contract.CYCLE_STATUS
QP_STATUS = contract.QP_STATUS
_SCALAR = {name: i for i, name in enumerate(contract.SCALARS)}


def _number(what: str, value: Any, lo: float = 0.0, *, lo_open: bool = False,
            hi: float = MAX_NUMBER) -> float:
    """``value`` as a float in [lo, hi] (or (lo, hi]), else an InputError naming ``what``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi):
        raise InputError(f"{what}: expected a finite number {'>' if lo_open else '>='} {lo:g} "
                         f"and at most {hi:g}, got {value!r}", value=value)
    return x


def _array(what: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float array (of ``shape``, broadcasting a number), else an InputError."""
    try:
        a = np.asarray(value, dtype=float)
        return a if shape is None else np.broadcast_to(a, shape).copy()
    except (TypeError, ValueError):
        got = np.shape(value) if isinstance(value, (list, tuple, np.ndarray)) else type(value)
        raise InputError(f"{what}: expected {'numbers' if shape is None else f'shape {shape}'}"
                         f", got {got}", value=value) from None


class Controller:
    """The generated iTASC controller of one task (one instance per running control loop)."""

    UNMET_TOL = 1e-9  # an inequality row this far outside its bound is unmet
    LEVEL_TOL = 1e-6  # a level whose weighted residual exceeds this (relative) is not met

    def __init__(self, task: Any, solver: str = "pinv") -> None:
        if solver not in SOLVERS:
            raise InputError(f"unknown solver {solver!r}", value=solver, choices=list(SOLVERS))
        self.task = task
        self.solver = solver
        self._impl = task.module.Controller(SOLVERS[solver])
        mf = task.manifest
        # "velocity": step(q, z, t[, out]) -> qdot; "acceleration": step_acc(q, qdot, z, t[, out])
        # -> tau (straight into the C; the other one raises)
        self.scheme: str = mf["control"].get("scheme", "velocity")
        self.step = self._impl.step
        self.step_acc = self._impl.step_acc
        self.y_names: list[str] = task.names["y"]
        self._cons = {c["output"]: c for c in mf["constraints"]}
        # mirrors of the C side's settings, which start from the same defaults (compiled into
        # the task's tables by contract.defaults)
        d = contract.defaults(mf)
        self._a = {k: np.array(d[k], dtype=np.int32 if contract.SETTINGS[
            contract.SETTING_ID[k]].integer else float)
            for k in ("kind", "level", "prof", "tab_off", "tab_len", "gain", "weight", "lower",
                      "upper", "band", "max_rate", "prof_par")}
        # the outputs that are angles: their bounds read the value within pi of them (the C's
        # bound_view)
        self._y_angle = np.array(mf.get("angles", {}).get("y", [False] * len(self.y_names)),
                                 dtype=bool)
        self._tables: dict[int, np.ndarray] = {}  # row -> its (t, v) points
        self._capacity = int(mf["control"]["table_capacity"])
        for c in mf["constraints"]:
            if c["profile"] is not None and c["profile"]["kind"] == "table":
                self._tables[c["row"]] = np.array(c["profile"]["table"], dtype=float)
        self.joint_weights = np.array(d["wq"], dtype=float)
        self.q_lower = np.array(d["q_lo"], dtype=float)
        self.q_upper = np.array(d["q_hi"], dtype=float)
        self.v_max = np.array(d["v_max"], dtype=float)
        self.a_max = np.array(d["a_max"], dtype=float)
        self.tau_max = np.array(d["tau_max"], dtype=float)
        self.links: list[str] = list(mf.get("links", []))
        self._wrench = np.zeros(6 * len(self.links))
        self._scalars = np.array(d["scalars"], dtype=float)
        self.z_names: list[str] = task.names["z"]
        self.z_sigma = np.array(d["z_sigma"], dtype=float)
        self.reset(task.q_nominal)  # the estimator on its prior, the loops closed

    # -------------------------------------------------------------- configuration

    def _put_profile(self, i: int, prof: dict[str, Any]) -> None:
        kind = prof.get("kind") if isinstance(prof, dict) else None
        if kind not in _PROFILE:
            raise InputError(f"unknown profile {kind!r}", value=kind, choices=list(_PROFILE))
        params = _array("profile params", prof.get("params", [0.0] * 4))
        if params.shape != (4,) or not np.all(np.abs(params) <= MAX_NUMBER):
            raise InputError(f"profile params: 4 finite numbers at most {MAX_NUMBER:g} in "
                             "magnitude")
        if kind == "table":
            pts = _array("profile table", prof.get("table", []))
            if (pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2
                    or np.any(np.diff(pts[:, 0]) <= 0) or not np.all(np.abs(pts) <= MAX_NUMBER)):
                raise InputError("a table is [[t, value], ...] with increasing t, 2 points or more")
            used = sum(len(v) for r, v in self._tables.items() if r != i)
            if used + len(pts) > self._capacity:
                raise InputError(f"tables hold at most {self._capacity} points in all "
                                 f"(this one {len(pts)}, others {used})")
            self._tables[i] = pts
        else:
            self._tables.pop(i, None)
        self._a["prof"][i] = _PROFILE[kind]
        self._a["prof_par"][4 * i:4 * i + 4] = params

    def _send_tables(self) -> None:
        """Pack every row's table into the controller's buffer, before the offsets that
        point into it (the C side never reads past its capacity either)."""
        flat, off = [], 0
        for i in sorted(self._tables):
            pts = self._tables[i]
            self._a["tab_off"][i], self._a["tab_len"][i] = off, len(pts)
            flat.extend(pts.ravel().tolist())
            off += len(pts)
        for i in range(len(self._a["tab_len"])):
            if i not in self._tables:
                self._a["tab_off"][i] = self._a["tab_len"][i] = 0
        self._impl._set("tab", np.array(flat or [0.0]))

    def rows(self, name: str) -> list[int]:
        """Rows of an output name, of ``q`` (every joint row), of ``q.ROBOT`` (that robot's
        joint rows) or of a level ("level:2")."""
        if not isinstance(name, str):
            raise InputError(f"expected an output name (a str), got {name!r}", value=name)
        if name == "q" or (name.startswith("q.") and name not in self._cons):
            rows = [i for i, n in enumerate(self.y_names) if n.startswith(name + ".")]
            if rows:
                return rows
        if name.startswith("level:") and name[6:].isdigit():
            rows = [c["row"] for c in self._cons.values() if c["level"] == int(name[6:])]
            if rows:
                return rows
        if name in self._cons:
            return [self._cons[name]["row"]]
        raise InputError(f"no constrained output named {name!r}", value=name,
                         choices=[*self._cons, "q", "q.ROBOT", "level:N"])

    def _update(self, key: str, name: str, value: Any) -> None:
        value = _number(f"{key} of {name}", value)
        for i in self.rows(name):
            self._a[key][i] = value
        self._impl._set(key, self._a[key])

    def set_weight(self, name: str, w: float) -> None:
        """Constraint weight (0 switches the constraint off, as the paper's experiment 2)."""
        self._update("weight", name, w)

    def set_gain(self, name: str, k: float) -> None:
        """Feedback gain K_p (1/s) of a constraint."""
        self._update("gain", name, k)

    def set_max_rate(self, name: str, rate: float) -> None:
        """Bound on a constraint's feedback term |K (y_d - y)| (0: unbounded)."""
        self._update("max_rate", name, rate)

    def set_target(self, name: str, value: float | dict[str, Any]) -> None:
        """Desired value: a number, or a profile {"kind": "ramp"|"sine"|"table", ...}."""
        prof = value if isinstance(value, dict) else {
            "kind": "constant", "params": [_number(f"target of {name}", value, -MAX_NUMBER), 0, 0,
                                           0]}
        rows = self.rows(name)
        if any(self._a["kind"][i] == _KIND["inequality"] for i in rows):
            raise InputError(f"{name} is an inequality: use set_bounds")
        for i in rows:
            self._put_profile(i, prof)
        self._send_tables()
        for k in ("prof", "prof_par", "tab_off", "tab_len"):
            self._impl._set(k, self._a[k])

    def set_bounds(self, name: str, lower: float | None = None, upper: float | None = None) -> None:
        lo = -np.inf if lower is None else _number(f"lower of {name}", lower, -MAX_NUMBER)
        hi = np.inf if upper is None else _number(f"upper of {name}", upper, -MAX_NUMBER)
        if lo > hi:
            raise InputError(f"bounds of {name}: lower {lo:g} is above upper {hi:g}")
        for i in self.rows(name):
            if self._a["kind"][i] != _KIND["inequality"]:
                raise InputError(f"{name} is not an inequality constraint")
            self._a["lower"][i], self._a["upper"][i] = lo, hi
        self._impl._set("lower", self._a["lower"])
        self._impl._set("upper", self._a["upper"])

    def set_damping(self, lam_max: float | None = None,
                    sigma_threshold: float | None = None) -> None:
        if lam_max is not None:
            self._scalars[_SCALAR["lam_max"]] = _number("damping lam_max", lam_max)
        if sigma_threshold is not None:
            self._scalars[_SCALAR["eps_sigma"]] = _number("damping sigma_threshold",
                                                          sigma_threshold)
        self._impl._set("scalars", self._scalars)

    def set_joint_limits(self, lower: Any = None, upper: Any = None,
                         velocity: Any = None) -> None:
        """Joint position limits (rad or m; +-inf: none) and velocity limits (> 0; inf: none),
        one number for every joint or one a joint."""
        n = (self.task.dims["n_q"],)
        lo = self.q_lower if lower is None else _array("joint limits lower", lower, n)
        hi = self.q_upper if upper is None else _array("joint limits upper", upper, n)
        v = self.v_max if velocity is None else _array("joint limits velocity", velocity, n)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise InputError("joint limits: lower and upper must be numbers with lower <= upper")
        if not np.all(v > 0):  # 0 or less would mean "no limit" to the C: never silently
            raise InputError(f"joint limits velocity: expected numbers > 0 (inf: no limit), got "
                             f"{v.tolist()}")
        for arr, key, attr in ((lo, "q_lo", "q_lower"), (hi, "q_hi", "q_upper"),
                               (v, "v_max", "v_max")):
            setattr(self, attr, arr)
            self._impl._set(key, arr)

    def set_joint_weights(self, w: Any) -> None:
        w = _array("joint weights", w)
        if w.shape != (self.task.dims["n_q"],) or not np.all((w >= 1 / MAX_NUMBER)
                                                             & (w <= MAX_NUMBER)):
            raise InputError(f"joint weights: expected {self.task.dims['n_q']} positive numbers "
                             f"from {1 / MAX_NUMBER:g} to {MAX_NUMBER:g}")
        self.joint_weights = w
        self._impl._set("wq", w)

    def set_uncertainty(self, chi_u: Any, chi_u_dot: Any = None) -> None:
        """chi_u and its rate as used by the control law (the prior until the estimator)."""
        u = _array("chi_u", chi_u)
        ud = None if chi_u_dot is None else _array("chi_u_dot", chi_u_dot)
        if ud is not None:  # both checked before either is set
            bad = np.flatnonzero(~(np.abs(ud) <= MAX_NUMBER))
            if bad.size:
                raise InputError(f"chi_u_dot[{bad[0]}] is out of range (finite, at most "
                                 f"{MAX_NUMBER:g} in magnitude)", value=ud[bad[0]])
        self._impl._set("chi_u", u)
        if ud is not None:
            self._impl._set("chi_u_dot", ud)

    def restart_uncertainty(self, group: str, mean: Any = None) -> None:
        """The estimate of one uncertainty group starts again, at ``mean`` (default: where it
        is) with zero rates and its prior covariance: for an external estimator that knows the
        quantity jumped (the people tracker's closest person is now another track), so that
        the next measurement is taken as it is instead of being gated as an outlier."""
        groups = [g["name"] for g in self.task.manifest["uncertainty"]]
        if group not in groups:
            raise InputError(f"no uncertainty group named {group!r}", value=group,
                             choices=groups)
        g = self.task.manifest["uncertainty"][groups.index(group)]
        if mean is not None:
            m = np.atleast_1d(_array(f"restart_uncertainty({group!r})", mean))
            if m.shape != (len(g["coords"]),) or not np.all(np.isfinite(m)):
                raise InputError(f"restart_uncertainty({group!r}): expected {len(g['coords'])} "
                                 f"finite numbers for {', '.join(g['coords'])}, got {mean!r}")
            chi = np.array(self._impl._estimate()["chi_u"], dtype=float)
            for name, v in zip(g["coords"], m):
                chi[self.task.index("chi_u", name)] = v
            self._impl._set("chi_u", chi)
        self._impl._set("restart", np.array([groups.index(group)], dtype=float))

    def set_curvature(self, kappa: Any) -> None:
        """The estimated curvature (1/m, d angle / d arc length in o1's plane) of each contour
        whose spec asks for ``feedforward: curvature`` (a number for a single contour). The
        contour's rotation coordinate then turns at kappa * s_dot: the estimator predicts it
        and B carries it into the tangent-angle output's setpoint. NaN or None: no
        feed-forward (the default). Held until set again."""
        n = len(self.task.manifest["contours"])
        k = np.full(n, np.nan) if kappa is None else np.atleast_1d(_array("set_curvature", kappa))
        if k.shape != (n,):
            raise InputError(f"set_curvature: expected {n} value(s), one a contour, got shape "
                             f"{k.shape}")
        on = np.isfinite(k)
        ff = np.array([c.get("feedforward") == "curvature" for c in self.task.manifest["contours"]],
                      dtype=bool)
        if np.any(on & ~ff):
            raise InputError("set_curvature: the spec asks for no curvature feed-forward on "
                             "contour(s) " + ", ".join(c["loop"] for c, o, f in zip(
                                 self.task.manifest["contours"], on, ff) if o and not f)
                             + " (add feedforward: curvature to the contour motion)")
        self._impl._set("curvature", np.r_[np.where(on, k, 0.0), on.astype(float)])

    def set_frame_state(self, p: Any) -> None:
        """Parameters of the velocity-level feature frames (the contour state); reset()
        restores the spec's start, so call this after it."""
        self._impl._set("p", _array("p", p))

    def set_measurement_sigma(self, name: str, sigma: float) -> None:
        """Noise level of one measurement from now on (an external estimator such as the
        people tracker gives its own covariance each cycle)."""
        if name not in self.z_names:
            raise InputError(f"no measurement named {name!r}", value=name, choices=self.z_names)
        sigma = _number(f"sigma of {name}", sigma, lo_open=True)
        if sigma * sigma == 0.0:
            raise InputError(f"sigma of {name}: too small ({sigma:g}): its variance is 0")
        self.z_sigma[self.z_names.index(name)] = sigma
        self._impl._set("z_sigma", self.z_sigma)

    def set_wrench(self, link: str, wrench: Any) -> None:
        """The acceleration scheme: the wrench (force, then torque about the link's origin;
        in the link's body frame) that the environment applies to one of the task's links,
        as measured (a force/torque sensor, a contact model), fed forward by the torques:
        tau = M qdd + h - J_b' wrench. Held until set again (zeros: none)."""
        if link not in self.links:
            raise InputError(f"unknown link {link!r}", value=link, choices=self.links)
        w = _array("wrench", wrench, (6,))
        if not np.all(np.abs(w) <= MAX_NUMBER):
            raise InputError("wrench: expected 6 finite numbers")
        k = self.links.index(link)
        self._wrench[6 * k:6 * k + 6] = w
        self._impl._set("wrench", self._wrench)

    def set_estimation(self, enabled: bool) -> None:
        """Switch the estimator off (chi_u then stays where set_uncertainty puts it)."""
        self._scalars[_SCALAR["estimation"]] = 1.0 if enabled else 0.0
        self._impl._set("scalars", self._scalars)

    # -------------------------------------------------------------- running

    def reset(self, q0: Any = None) -> None:
        self._impl.reset(self.task.q_nominal if q0 is None else q0)

    def estimate(self) -> dict[str, Any]:
        """The estimator after the last cycle: mean ``chi_u`` and rates ``chi_u_dot``, their
        covariance ``P`` (state: chi_u, then the rates of the constant-velocity coordinates),
        the innovation of every measurement (NaN where absent) and, for the rows used, its
        covariance ``S`` and ``nis`` = nu' S^-1 nu (chi-square with ``n_used`` dof), which
        rows were ``used`` (1), ``gated`` (2) or absent (0), and the contour state."""
        e = self._impl._estimate()
        e["used_names"] = [n for n, u in zip(self.z_names, e["used"]) if u == 1]
        e["gated_names"] = [n for n, u in zip(self.z_names, e["used"]) if u == 2]
        return e

    def contour(self, window: float = 0.01) -> dict[str, np.ndarray]:
        """The trail of the velocity-level feature frame in o1's plane (the estimated
        contour): arc length ``s``, ``x``, ``y``, tangent ``angle``, and ``curvature`` as the
        change of angle over arc length across a window of ``window`` metres."""
        tr = self._impl._trail()
        s, x, y, a = (tr[:, k] for k in range(4)) if len(tr) else (np.zeros(0),) * 4
        curv = np.full(len(s), np.nan)
        if len(s) > 2:
            # path length along the trail: monotonic even where the frame went back
            ell = np.r_[0.0, np.cumsum(np.abs(np.diff(s)))]
            lo = np.searchsorted(ell, ell - window / 2)
            hi = np.minimum(np.searchsorted(ell, ell + window / 2), len(s) - 1)
            ok = ell[hi] - ell[lo] > 0.5 * window
            curv[ok] = (a[hi] - a[lo])[ok] / (s[hi] - s[lo])[ok]
        return {"s": s, "x": x, "y": y, "angle": a, "curvature": curv}

    def _bound_view(self, y: np.ndarray) -> np.ndarray:
        """The outputs as their bounds read them: an angle's representative within pi of its
        bound (of its band's middle, with two), as the C's setpoints take it."""
        y = np.array(y, dtype=float)
        lo, hi = self._a["lower"], self._a["upper"]
        for i in np.flatnonzero(self._y_angle):
            ref = (0.5 * (lo[i] + hi[i]) if np.isfinite(lo[i]) and np.isfinite(hi[i])
                   else lo[i] if np.isfinite(lo[i]) else hi[i] if np.isfinite(hi[i]) else y[i])
            if math.isfinite(y[i]) and abs(y[i] - ref) > math.pi:  # inf, NaN: as they are
                y[i] = ref + math.remainder(y[i] - ref, 2 * math.pi)
        return y

    def diagnostics(self) -> dict[str, Any]:
        """The last cycle: y_hat, y_d, ydot_d, the active inequality rows and those still
        outside their bounds (``unmet_inequalities``), each level's residual, whether it was
        met (``level_met``), rank, smallest singular value and damping, the solver status and
        iterations, whether the command was scaled to the joint velocity limits."""
        d = self._impl._diagnostics()
        kind = self._a["kind"]
        # pinv: the rows switched on (hysteresis); qp: the rows binding at the solution
        d["active_inequalities"] = [self.y_names[i] for i in range(len(kind))
                                    if kind[i] == _KIND["inequality"] and d["active"][i] != 0]
        # infeasibility, stated: inequality rows outside their bounds after this cycle's
        # command, and per level whether its rows were met (residual within a tolerance of
        # the size of its right-hand sides)
        y, lo, hi = self._bound_view(d["y"]), self._a["lower"], self._a["upper"]
        d["unmet_inequalities"] = [
            self.y_names[i] for i in range(len(kind)) if kind[i] == _KIND["inequality"]
            and self._a["weight"][i] > 0 and not lo[i] - self.UNMET_TOL <= y[i]
            <= hi[i] + self.UNMET_TOL]
        b, lev, w = d["b"], np.asarray(self._a["level"]), d["weight_used"]
        d["level_met"] = [bool(r <= self.LEVEL_TOL * (1.0 + float(np.sqrt(np.sum(
            w[lev == k] * b[lev == k] ** 2))))) for k, r in enumerate(d["level_residual"])]
        d["status_text"] = STATUS.get(d["status"], str(d["status"]))
        d["qp_status_text"] = [QP_STATUS.get(s, str(s)) for s in d["qp_status"]]
        d["solver"] = self.solver
        return d
