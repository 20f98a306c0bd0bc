"""The tables that the compiler, the C runtime and the Python wrapper must agree on, written
once here and emitted into every task's C header (``<task>.h``), so that they cannot drift:
row kinds, profile kinds, solvers, the status codes of a cycle and of the C API, the QP
solver's statuses, the name kinds of the look-up, and the run-time settings with their ids.

Nothing here imports casadi, jinja2 or osqp: the runtime and the controller read it too.
"""

from __future__ import annotations

from dataclasses import dataclass

ABI_VERSION = 1

# constraint row kinds (index = C value)
ROW_KINDS = ("none", "equal", "rate", "inequality")
# desired-value profiles
PROFILES = ("constant", "ramp", "sine", "table")
SOLVERS = ("pinv", "qp")

# what a cycle commanded (>= 0: qdot is defined)
CYCLE_STATUS = {0: "ok", 1: "solver failed: safe command", 2: "loops not closed: safe command"}
# errors of the C API (< 0: nothing was changed)
ERRORS = {-1: "bad argument", -2: "loops not closed", -3: "generated function failed",
          -4: "memory too small or misaligned", -5: "not supported by this task"}
# the dense QP solver of each level (itascc/csrc/qp_dense.h)
QP_STATUS = {0: "not run", 1: "solved", 2: "primal infeasible", 3: "max iterations",
             4: "non convex"}
# kinds of names that the C API looks up once, at set-up
NAME_KINDS = ("q", "y", "z", "chi_u", "group", "loop")
# the scalar settings, in the order of the "scalars" setting
SCALARS = ("lam_max", "eps_sigma", "limit_gain", "qp_reg", "safe_last", "estimation",
           "trail_ds", "regain_after")


@dataclass(frozen=True)
class Setting:
    """A run-time setting of the controller: an array set whole by ``<task>_set``.

    ``length`` names its C length (a macro of the task's config: NY, NQ, ...); ``bound``
    settings may hold +-inf (no bound); ``integer`` ones go through ``<task>_set_int``."""

    name: str
    length: str
    integer: bool = False
    bound: bool = False
    up_to: bool = False  # fewer values than the length are allowed (tables)
    c_name: str = ""  # the C constant's suffix, where the upper-cased name would clash

    @property
    def c_ident(self) -> str:
        return self.c_name or self.name


SETTINGS = (
    Setting("gain", "NY"), Setting("weight", "NY"), Setting("lower", "NY", bound=True),
    Setting("upper", "NY", bound=True), Setting("band", "NY"), Setting("max_rate", "NY"),
    Setting("prof_par", "4 * NY"), Setting("tab", "2 * TAB_MAX", up_to=True),
    Setting("wq", "NQ"), Setting("q_lo", "NQ", bound=True), Setting("q_hi", "NQ", bound=True),
    Setting("v_max", "NQ", bound=True), Setting("chi_u", "NU"), Setting("chi_u_dot", "NU"),
    Setting("p", "NP"), Setting("u_mean0", "NU"), Setting("u_sigma0", "NU"),
    Setting("u_qn", "NU"), Setting("reset_after", "NGROUPS"), Setting("z_sigma", "NZ"),
    Setting("z_gate", "NZ"), Setting("P", "NX * NX", c_name="P_COV"),
    Setting("scalars", "ITASCC_N_SCALARS"),
    Setting("restart", "1"), Setting("curvature", "2 * NCONT"),
    Setting("kind", "NY", integer=True), Setting("level", "NY", integer=True),
    Setting("prof", "NY", integer=True), Setting("tab_off", "NY", integer=True),
    Setting("tab_len", "NY", integer=True),
    # the acceleration scheme: PD gains of the rows, joint acceleration and torque limits
    Setting("kp", "NY"), Setting("kd", "NY"), Setting("a_max", "NQ", bound=True),
    Setting("tau_max", "NQ", bound=True),
    # the wrenches on the task's links (6 each, body frame), fed forward by the torques
    Setting("wrench", "NKL / 2"),
)
SETTING_ID = {s.name: i for i, s in enumerate(SETTINGS)}


def c_enum(prefix: str, names) -> list[tuple[str, int]]:
    """(C constant, value) pairs: ITASCC_<PREFIX>_<NAME>."""
    items = names.items() if isinstance(names, dict) else enumerate(names)
    out = []
    for value, name in items:
        ident = "".join(ch if ch.isalnum() else "_" for ch in str(name)).upper()
        out.append((f"ITASCC_{prefix}_{ident}", value))
    return out


def c_tables() -> dict[str, list[tuple[str, int]]]:
    """Every enum of the common section of ``<task>.h``."""
    return {
        "itascc_row_kind": c_enum("ROW", ROW_KINDS),
        "itascc_profile": c_enum("PROFILE", PROFILES),
        "itascc_solver": c_enum("SOLVER", SOLVERS),
        "itascc_cycle_status": c_enum("CYCLE", {0: "ok", 1: "solver_failed",
                                                2: "closure_failed"}),
        "itascc_error": c_enum("E", {-1: "argument", -2: "closure", -3: "function",
                                     -4: "memory", -5: "unsupported"}),
        "itascc_qp_status": c_enum("QPS", {0: "not_run", 1: "solved", 2: "infeasible",
                                           3: "max_iter", 4: "not_convex"}),
        "itascc_name_kind": c_enum("NAME", NAME_KINDS),
        "itascc_scalar": c_enum("SCALAR", SCALARS),
        "itascc_setting": c_enum("SET", [s.c_ident for s in SETTINGS]),
    }


def _check() -> None:
    assert set(CYCLE_STATUS) == {v for _, v in c_tables()["itascc_cycle_status"]}
    assert set(ERRORS) == {v for _, v in c_tables()["itascc_error"]}
    assert set(QP_STATUS) == {v for _, v in c_tables()["itascc_qp_status"]}


_check()


def defaults(manifest: dict) -> dict[str, list]:
    """The controller's settings at start-up, from the manifest: the values that
    ``<task>_task.c`` holds for the C runtime and that ``itascc.Controller`` mirrors (one
    function for both, so that they agree). Tables are packed in row order."""
    ny = manifest["dims"]["n_y"]
    nq = manifest["dims"]["n_q"]
    inf = float("inf")
    d: dict[str, list] = {
        "kind": [0] * ny, "level": [0] * ny, "prof": [0] * ny, "tab_off": [0] * ny,
        "tab_len": [0] * ny, "gain": [0.0] * ny, "weight": [0.0] * ny, "lower": [-inf] * ny,
        "upper": [inf] * ny, "band": [0.0] * ny, "max_rate": [0.0] * ny,
        "prof_par": [0.0] * (4 * ny), "tab": [], "kp": [0.0] * ny, "kd": [0.0] * ny,
    }
    tables = {}
    for c in manifest["constraints"]:
        i = c["row"]
        d["kind"][i] = ROW_KINDS.index(c["kind"])
        d["level"][i] = c["level_index"]
        d["gain"][i] = float(c["gain"])
        d["kp"][i] = float(c.get("kp", c["gain"] ** 2))
        d["kd"][i] = float(c.get("kd", 2.0 * c["gain"]))
        d["weight"][i] = float(c["weight"])
        d["band"][i] = float(c["band"])
        d["max_rate"][i] = float(c.get("max_rate") or 0.0)
        if c["lower"] is not None:
            d["lower"][i] = float(c["lower"])
        if c["upper"] is not None:
            d["upper"][i] = float(c["upper"])
        prof = c["profile"]
        if prof is not None:
            d["prof"][i] = PROFILES.index(prof["kind"])
            d["prof_par"][4 * i:4 * i + 4] = [float(v) for v in prof["params"]]
            if prof["kind"] == "table":
                tables[i] = prof["table"]
    off = 0
    for i in sorted(tables):
        d["tab_off"][i], d["tab_len"][i] = off, len(tables[i])
        d["tab"].extend(float(v) for pt in tables[i] for v in pt)
        off += len(tables[i])
    ctl = manifest["control"]
    lim = manifest["joint_limits"]
    d["wq"] = [float(v) for v in (ctl["joint_weights"] or [1.0] * nq)]
    d["q_lo"] = [float(j["lower"]) for j in lim]
    d["q_hi"] = [float(j["upper"]) for j in lim]
    d["v_max"] = [float(ctl["velocity_scale"]) * float(j["velocity"]) for j in lim]
    d["a_max"] = [float(ctl.get("acceleration_limit", inf))] * nq
    d["tau_max"] = [float(ctl.get("torque_scale", 1.0)) * float(j.get("effort", inf))
                    for j in lim]
    groups = manifest["uncertainty"]
    d["u_mean0"] = [float(v) for g in groups for v in g["mean0"]]
    d["u_sigma0"] = [float(v) for g in groups for v in g["sigma0"]]
    d["u_qn"] = [float(v) for g in groups for v in g["process_noise"]]
    # one entry a group (the C side keeps one even for a task without uncertainty)
    d["reset_after"] = [float(g["reset_after"] or 0.0) for g in groups] or [0.0]
    d["z_sigma"] = [float(z["sigma"]) for z in manifest["measurements"]]
    d["z_gate"] = [float(z["gate"]) for z in manifest["measurements"]]
    scalars = {"lam_max": ctl["damping"], "eps_sigma": ctl["sigma_threshold"],
               "limit_gain": ctl["limit_gain"], "qp_reg": ctl["qp_regularization"],
               "safe_last": 1.0 if ctl["safe_command"] == "last" else 0.0, "estimation": 1.0,
               "trail_ds": 1e-3, "regain_after": float(manifest["estimation"]["regain_after"])}
    d["scalars"] = [float(scalars[k]) for k in SCALARS]
    d["p"] = [float(v) for v in manifest["p0"]]
    return d
