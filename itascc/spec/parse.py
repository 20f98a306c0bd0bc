"""YAML task file -> validated ``TaskSpec``. Every error names file:line:column.

Validation happens here, before any symbolic or C work: names are identifiers, unique in their
namespace; every name used in an expression is declared; frames form a tree; every loop has its
six feature coordinates; constraints refer to outputs. Nothing from the file reaches generated C
except the task name, and that only as a checked C identifier.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from itascc.errors import Location, SpecError
from itascc.spec import expr as ex
from itascc.spec.schema import (
    ELEMENTARY,
    EULER_ORDERS,
    LEVELS,
    PROFILE_KINDS,
    UNCERTAINTY_MODELS,
    Constraint,
    ControlSpec,
    Expr,
    Frame,
    Loop,
    Measurement,
    Motion,
    Output,
    Pose,
    Profile,
    Robot,
    SubMotion,
    TaskSpec,
    UncertaintyGroup,
)
from itascc.spec.yamlsrc import YMap, YNode, YScalar, load_yaml

IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}\Z")
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic "
    "_Generic _Noreturn _Static_assert _Thread_local casadi PyInit NULL".split())
RESERVED = frozenset(set(ex.FUNCTIONS) | set(ex.BUILTIN_CONSTANTS) | {"q", "world", "nominal"})
TOP_KEYS = ("task", "description", "robots", "constants", "frames", "uncertainty", "loops",
            "outputs", "constraints", "measurements", "control", "estimation", "package_path",
            "extends")
# the keys each section allows, as module constants: the JSON Schema's test
# (tests/test_schema.py) checks that itascc/spec/jsonschema.py names the same
POSE_KEYS = ("xyz", "rpy")
ROBOT_KEYS = ("urdf", "base", "joints", "q_nominal")
FRAME_KEYS = ("on", "xyz", "rpy", "motion")
UNCERTAINTY_KEYS = ("coords", "model", "mean0", "sigma0", "process_noise", "external",
                    "reset_after")
SUB_KEYS = (("o1_to_f1", "f1_to_o1"), ("f1_to_f2", "f2_to_f1"), ("f2_to_o2", "o2_to_f2"))
LOOP_KEYS = ("o1", "o2", "f1", "f2", "features", *(k for p in SUB_KEYS for k in p))
CONTOUR_KEYS = ("contour", "start", "feedforward")
RAMP_KEYS = ("start", "rate")
SINE_KEYS = ("offset", "amplitude", "frequency", "phase")
CONTROL_KEYS = ("joint_weights", "damping", "sigma_threshold", "limit_gain", "velocity_scale",
                "qp_regularization", "qp_eps", "qp_max_iter", "safe_command", "scheme",
                "acceleration_limit", "torque_scale", "bandwidth", "rotor_inertia")
CONSTRAINT_KEYS = ("output", "equal", "at_least", "at_most", "rate", "gain", "weight", "level",
                   "band", "max_rate",
                   "kp", "kd", "bandwidth", "damping_ratio")
MEASUREMENT_KEYS = ("expr", "sigma", "gate", "regain_after")
ESTIMATION_KEYS = ("regain_after",)
REGAIN_MAX = 1_000_000_000  # cycles
WORLD = "world"
CONTOUR_FEEDFORWARD = ("curvature",)


def _ident(node: YNode, what: str, *, text: str | None = None) -> str:
    name = node.as_str() if text is None else text
    if not IDENT.match(name):
        raise node.error(f"{what} '{name}' is not a valid name: use letters, digits and '_', "
                         "starting with a letter or '_', at most 64 characters", value=name)
    if name in RESERVED:
        raise node.error(f"{what} '{name}' is a reserved word", value=name,
                         choices=sorted(RESERVED))
    return name


def _key_ident(m: YMap, key: str, what: str) -> str:
    return _ident(m.key_node(key), what, text=key)


def _expr(node: YNode, what: str) -> Expr:
    s = node.as_scalar()
    text = s.text
    if s.plain and text in ("", "~", "null"):
        raise s.error(f"{s.path}: expected an expression for {what}, got nothing")
    try:
        ast = ex.parse(text)
    except ex.ExprSyntaxError as e:
        raise SpecError(f"{s.path}: bad expression {text!r}: {e.message}",
                        location=s.loc_at(e.offset), value=text) from None
    locs = tuple(s.loc_at(i) for i in range(len(text))) if "\n" not in text else ()
    return Expr(text, ast, s.loc, locs)


def _pose(node: YNode | None) -> Pose:
    if node is None:
        return Pose()
    m = node.as_map()
    m.check_keys(POSE_KEYS)
    xyz = tuple(m.req("xyz").as_floats(3)) if "xyz" in m else (0.0, 0.0, 0.0)
    rpy = tuple(_const_floats(m.req("rpy"), 3)) if "rpy" in m else (0.0, 0.0, 0.0)
    return Pose(xyz, rpy)  # type: ignore[arg-type]


def _const_float(node: YNode) -> float:
    """A number, or a constant expression such as ``pi/2``."""
    s = node.as_scalar()
    if s.is_number():
        return s.as_float()
    e = _expr(s, "a constant")
    names = ex.names(e.ast)
    if names:
        raise SpecError(f"{s.path}: expected a constant, got a name '{names[0].name}'",
                        location=e.loc_at(names[0].offset), value=names[0].name,
                        choices=sorted(ex.BUILTIN_CONSTANTS))
    try:
        x = complex(ex.evaluate(e.ast, {}))  # (-1) ^ 0.5 is complex in Python arithmetic
    except (ArithmeticError, ValueError, TypeError) as err:  # 1/0, 10^400, 0^-1
        raise SpecError(f"{s.path}: {s.text!r} has no value: {err}", location=s.loc,
                        value=s.text) from None
    if x.imag != 0 or not math.isfinite(x.real):
        raise SpecError(f"{s.path}: {s.text!r} is not a finite real number", location=s.loc,
                        value=s.text)
    return s.in_range(x.real)


def _const_floats(node: YNode, n: int) -> list[float]:
    seq = node.as_seq()
    if len(seq) != n:
        raise seq.error(f"{node.path}: expected a list of {n} numbers, got {len(seq)}")
    return [_const_float(x) for x in seq]


def _positive(node: YNode, what: str, *, allow_zero: bool = False) -> float:
    x = node.as_float()
    if x < 0 or (x == 0 and not allow_zero):
        raise node.error(f"{node.path}: {what} must be {'>= 0' if allow_zero else '> 0'}, got {x}",
                         value=x)
    return x


# --------------------------------------------------------------------------- motions


def _motion(node: YNode) -> list[Motion]:
    """One chain item: ``{tz: z_a}``, ``{euler_zxy: [a, b, c]}``, ``{xyz: [..]}``,
    ``{rpy: [..]}`` or ``{contour: s_a, start: [x, y, angle], feedforward: curvature}``."""
    m = node.as_map()
    keys = m.keys()
    if "contour" in m:
        m.check_keys(CONTOUR_KEYS, required=("contour",))
        start = (0.0, 0.0, 0.0)
        if "start" in m:
            start = tuple(_const_floats(m.req("start"), 3))  # type: ignore[assignment]
        ff = None
        if "feedforward" in m:
            ff = m.req("feedforward").as_str()
            if ff not in CONTOUR_FEEDFORWARD:
                raise m.req("feedforward").error(f"unknown contour feedforward '{ff}'",
                                                 value=ff, choices=CONTOUR_FEEDFORWARD)
        return [Motion("contour", _expr(m.req("contour"), "the contour arc length"), m.loc,
                       start, ff)]  # type: ignore[arg-type]
    if len(keys) != 1:
        raise m.error(f"{m.path}: a chain item is one motion, like {{tz: z_a}}; got keys "
                      f"{', '.join(keys) or '(none)'}", choices=_motion_kinds())
    kind = keys[0]
    val = m.req(kind)
    if kind in ELEMENTARY:
        return [Motion(kind, _expr(val, f"motion {kind}"), val.loc)]
    if kind.startswith("euler_") and kind[6:] in EULER_ORDERS:
        seq = val.as_seq()
        if len(seq) != 3:
            raise seq.error(f"{val.path}: {kind} takes 3 angles, got {len(seq)}")
        return [Motion("r" + axis, _expr(a, kind), a.loc) for axis, a in zip(kind[6:], seq)]
    if kind == "xyz":
        seq = val.as_seq()
        if len(seq) != 3:
            raise seq.error(f"{val.path}: xyz takes 3 lengths, got {len(seq)}")
        return [Motion("t" + axis, _expr(a, "xyz"), a.loc) for axis, a in zip("xyz", seq)]
    if kind == "rpy":  # fixed-axis roll, pitch, yaw = rotations about z, then y, then x
        seq = val.as_seq()
        if len(seq) != 3:
            raise seq.error(f"{val.path}: rpy takes 3 angles, got {len(seq)}")
        return [Motion("r" + axis, _expr(a, "rpy"), a.loc)
                for axis, a in zip("zyx", reversed(seq.items))]
    raise m.key_node(kind).error(f"{m.path}: unknown motion '{kind}'", value=kind,
                                 choices=_motion_kinds())


def _motion_kinds() -> list[str]:
    return [*ELEMENTARY, *(f"euler_{o}" for o in EULER_ORDERS), "xyz", "rpy", "contour"]


def _chain(node: YNode | None) -> tuple[Motion, ...]:
    if node is None:
        return ()
    s = node
    if isinstance(s, YScalar) and s.plain and s.text in ("", "~", "null"):
        return ()
    return tuple(mo for item in node.as_seq() for mo in _motion(item))


# --------------------------------------------------------------------------- sections


def _robots(node: YNode) -> list[Robot]:
    m = node.as_map()
    if not m.keys():
        raise m.error("robots: at least one robot is needed")
    out = []
    for name, rn in m.items():
        _key_ident(m, name, "robot name")
        r = rn.as_map()
        r.check_keys(ROBOT_KEYS, required=("urdf", "joints"))
        urdf_node = r.req("urdf")
        urdf = urdf_node.as_str()
        joints_node = r.req("joints")
        joints = tuple(_ident(j, "joint name") for j in joints_node.as_seq())
        if not joints:
            raise joints_node.error(f"{joints_node.path}: a robot needs at least one joint")
        seen: dict[str, YNode] = {}
        for j, jn in zip(joints, joints_node.as_seq()):
            if j in seen:
                raise jn.error(f"{jn.path}: joint '{j}' listed twice", value=j)
            seen[j] = jn
        qn = None
        if "q_nominal" in r:
            qn_node = r.req("q_nominal")
            qn = tuple(_const_floats(qn_node, len(joints)))
        out.append(Robot(name, urdf, _pose(r.get("base")), joints, qn, r.loc))
    return out


def _constants(node: YNode | None) -> dict[str, float]:
    if node is None:
        return {}
    m = node.as_map()
    out = {}
    for name, v in m.items():
        _key_ident(m, name, "constant")
        out[name] = _const_float(v)
    return out


def _frames(node: YNode | None) -> list[Frame]:
    if node is None:
        return []
    m = node.as_map()
    out = []
    for name, fn in m.items():
        _key_ident(m, name, "frame name")
        f = fn.as_map()
        f.check_keys(FRAME_KEYS, required=("on",))
        on = f.req("on")
        parent = on.as_str()
        pose = Pose(tuple(f.req("xyz").as_floats(3)) if "xyz" in f else (0.0, 0.0, 0.0),
                    tuple(_const_floats(f.req("rpy"), 3)) if "rpy" in f else (0.0, 0.0, 0.0))
        for mo in _chain(f.get("motion")):
            if mo.kind == "contour":
                raise SpecError(f"frames.{name}.motion: a contour frame belongs in a loop "
                                "(it is kept at velocity level)", location=mo.loc)
        out.append(Frame(name, parent, pose, _chain(f.get("motion")), f.loc, on.loc))
    return out


def _uncertainty(node: YNode | None) -> list[UncertaintyGroup]:
    if node is None:
        return []
    m = node.as_map()
    out = []
    for name, gn in m.items():
        _key_ident(m, name, "uncertainty group")
        g = gn.as_map()
        g.check_keys(UNCERTAINTY_KEYS, required=("coords",))
        cn = g.req("coords")
        coords = tuple(_ident(c, "uncertainty coordinate") for c in cn.as_seq())
        if not coords:
            raise cn.error(f"{cn.path}: a group needs at least one coordinate")
        n = len(coords)
        model = "constant"
        if "model" in g:
            mn = g.req("model")
            model = mn.as_str()
            if model not in UNCERTAINTY_MODELS:
                raise mn.error(f"{mn.path}: unknown motion model '{model}'", value=model,
                               choices=UNCERTAINTY_MODELS)

        def vec(key: str, default: float, *, nonneg: bool, _n: int = n,
                _g: YMap = g) -> tuple[float, ...]:
            if key not in _g:
                return (default,) * _n
            vals = _g.req(key).as_floats(_n)
            if nonneg:
                for v, vn in zip(vals, _g.req(key).as_seq()):
                    if v < 0:
                        raise vn.error(f"{vn.path}: must be >= 0, got {v}", value=v)
            return tuple(vals)

        ext = g.req("external").as_bool() if "external" in g else False
        reset = _positive(g.req("reset_after"), "reset_after") if "reset_after" in g else None
        out.append(UncertaintyGroup(name, coords, model, vec("mean0", 0.0, nonneg=False),
                                    vec("sigma0", 1.0, nonneg=True),
                                    vec("process_noise", 0.0, nonneg=True), ext, g.loc, reset))
    return out


def _loops(node: YNode) -> list[Loop]:
    m = node.as_map()
    if not m.keys():
        raise m.error("loops: at least one kinematic loop is needed")
    out = []
    for name, ln in m.items():
        _key_ident(m, name, "loop name")
        lp = ln.as_map()
        lp.check_keys(LOOP_KEYS, required=("o1", "o2", "features"))
        fnode = lp.req("features")
        feats: list[tuple[str, float]] = []
        if isinstance(fnode, YMap):
            for fname, fv in fnode.items():
                feats.append((_key_ident(fnode, fname, "feature coordinate"), fv.as_float()))
        else:
            for fv in fnode.as_seq():
                feats.append((_ident(fv, "feature coordinate"), 0.0))
        subs = []
        for fwd, rev in SUB_KEYS:
            if fwd in lp and rev in lp:
                raise lp.key_node(rev).error(f"loops.{name}: give '{fwd}' or '{rev}', not both")
            key = fwd if fwd in lp else rev if rev in lp else None
            if key is None:
                subs.append(SubMotion())
            else:
                subs.append(SubMotion(_chain(lp.req(key)), key == rev, lp.req(key).loc))
        f1 = lp.req("f1").as_str() if "f1" in lp else None
        f2 = lp.req("f2").as_str() if "f2" in lp else None
        if f1 is not None and subs[0].loc is not None:
            raise lp.key_node("f1").error(f"loops.{name}: f1 is given as a frame, so the "
                                          "sub-motion o1 -> f1 follows from the frame tree; "
                                          "drop o1_to_f1")
        if f2 is not None and subs[2].loc is not None:
            raise lp.key_node("f2").error(f"loops.{name}: f2 is given as a frame, so the "
                                          "sub-motion f2 -> o2 follows from the frame tree; "
                                          "drop f2_to_o2")
        locs = {k: lp.req(k).loc for k in ("o1", "o2", "f1", "f2", "features") if k in lp}
        out.append(Loop(name, lp.req("o1").as_str(), lp.req("o2").as_str(), f1, f2,
                        tuple(feats), tuple(subs), m.key_node(name).loc, locs))  # type: ignore[arg-type]
    return out


def _outputs(node: YNode) -> list[Output]:
    m = node.as_map()
    out = []
    for name, on in m.items():
        _key_ident(m, name, "output name")
        out.append(Output(name, _expr(on, f"output {name}"), on.loc))
    return out


def _profile(node: YNode) -> Profile:
    """A number, or one of {ramp: {start, rate}}, {sine: {offset, amplitude, frequency,
    phase}}, {table: [[t, v], ...]}."""
    if isinstance(node, YScalar):
        return Profile("constant", (_const_float(node), 0.0, 0.0, 0.0))
    m = node.as_map()
    kinds = [k for k in m.keys() if k in PROFILE_KINDS]
    if len(m.keys()) != 1 or not kinds:
        raise m.error(f"{m.path}: a desired value is a number or one of "
                      "{ramp: ...}, {sine: ...}, {table: ...}", choices=PROFILE_KINDS[1:])
    kind = kinds[0]
    body = m.req(kind)
    if kind == "constant":
        return Profile("constant", (_const_float(body), 0.0, 0.0, 0.0))
    if kind == "ramp":
        b = body.as_map()
        b.check_keys(RAMP_KEYS, required=("rate",))
        start = _const_float(b.req("start")) if "start" in b else 0.0
        return Profile("ramp", (start, _const_float(b.req("rate")), 0.0, 0.0))
    if kind == "sine":
        b = body.as_map()
        b.check_keys(SINE_KEYS, required=("amplitude", "frequency"))
        vals = [_const_float(b.req(k)) if k in b else 0.0
                for k in ("offset", "amplitude", "frequency", "phase")]
        return Profile("sine", tuple(vals))  # type: ignore[arg-type]
    seq = body.as_seq()
    if len(seq) < 2:
        raise seq.error(f"{body.path}: a table needs at least two [t, value] points")
    pts = []
    for item in seq:
        t, v = _const_floats(item, 2)
        if pts and t <= pts[-1][0]:
            raise item.error(f"{item.path}: table times must increase ({t} after {pts[-1][0]})",
                             value=t)
        pts.append((t, v))
    return Profile("table", (0.0, 0.0, 0.0, 0.0), tuple(pts))


def _control(node: YNode | None) -> ControlSpec:
    if node is None:
        return ControlSpec()
    m = node.as_map()
    m.check_keys(CONTROL_KEYS)
    kw: dict[str, object] = {}
    if "joint_weights" in m:
        jw = m.req("joint_weights")
        kw["joint_weights"] = tuple(_positive(x, "a joint weight") for x in jw.as_seq())
    for k in ("damping", "sigma_threshold", "limit_gain", "qp_eps"):
        if k in m:
            kw[k] = _positive(m.req(k), k, allow_zero=(k != "qp_eps"))
    if "velocity_scale" in m:
        kw["velocity_scale"] = _fraction(m, "velocity_scale", "the URDF velocity limits")
    if "qp_regularization" in m:
        kw["qp_regularization"] = _positive(m.req("qp_regularization"), "qp_regularization")
    if "qp_max_iter" in m:
        kw["qp_max_iter"] = m.req("qp_max_iter").as_scalar().as_int_in(1, 1_000_000)
    if "safe_command" in m:
        kw["safe_command"] = _choice(m, "safe_command", ("zero", "last"))
    if "scheme" in m:
        kw["scheme"] = _choice(m, "scheme", SCHEMES)
    if "acceleration_limit" in m:
        kw["acceleration_limit"] = _positive(m.req("acceleration_limit"), "acceleration_limit")
    if "bandwidth" in m:
        kw["bandwidth"] = _positive(m.req("bandwidth"), "bandwidth")
    if "rotor_inertia" in m:
        kw["rotor_inertia"] = _positive(m.req("rotor_inertia"), "rotor_inertia", allow_zero=True)
    if "torque_scale" in m:
        kw["torque_scale"] = _fraction(m, "torque_scale", "the URDF effort limits")
    return ControlSpec(**kw)  # type: ignore[arg-type]


def _fraction(m: YMap, key: str, of: str) -> float:
    """control.<key>: a number in (0, 1], a fraction of ``of``."""
    v = _positive(m.req(key), key)
    if v > 1.0:
        raise m.req(key).error(f"control.{key}: at most 1 (a fraction of {of})", value=v)
    return v


def _choice(m: YMap, key: str, choices: tuple[str, ...]) -> str:
    """control.<key>: one of ``choices``."""
    n = m.req(key)
    if n.as_str() not in choices:
        raise n.error(f"control.{key}: unknown '{n.as_str()}'", value=n.as_str(),
                      choices=choices)
    return n.as_str()


SCHEMES = ("velocity", "acceleration")


def _pd_gains(c: YMap, gain: float) -> tuple[float | None, float | None]:
    """The acceleration scheme's (kp, kd) as a constraint writes them: kp and kd, or a
    bandwidth (rad/s) and damping ratio (default 1): kp = w^2, kd = 2 zeta w; None: unset."""
    has = [k for k in ("kp", "kd", "bandwidth", "damping_ratio") if k in c]
    if not has:
        return None, None
    if ("kp" in c or "kd" in c) and ("bandwidth" in c or "damping_ratio" in c):
        raise c.key_node(has[-1]).error(f"{c.path}: give kp and kd, or bandwidth (and "
                                        "damping_ratio), not both")
    if "bandwidth" in c or "damping_ratio" in c:
        w = _positive(c.req("bandwidth"), "a bandwidth") if "bandwidth" in c else gain
        zeta = (_positive(c.req("damping_ratio"), "a damping ratio")
                if "damping_ratio" in c else 1.0)
        return w * w, 2.0 * zeta * w
    kp = _positive(c.req("kp"), "kp", allow_zero=True) if "kp" in c else gain * gain
    kd = _positive(c.req("kd"), "kd", allow_zero=True) if "kd" in c else 2.0 * math.sqrt(kp)
    return kp, kd


def _constraints(node: YNode) -> list[tuple[Constraint, YMap]]:
    out = []
    for cn in node.as_seq():
        c = cn.as_map()
        c.check_keys(CONSTRAINT_KEYS, required=("output",))
        kinds = [k for k in ("equal", "rate") if k in c]
        ineq = "at_least" in c or "at_most" in c
        if len(kinds) + ineq != 1:
            raise c.error(f"{c.path}: a constraint is one of: equal: VALUE, rate: VALUE "
                          "(velocity level only), or at_least / at_most bounds",
                          choices=("equal", "rate", "at_least", "at_most"))
        target: float | str | Profile | None = None
        lower = upper = None
        if "equal" in c:
            kind = "equal"
            en = c.req("equal")
            if isinstance(en, YScalar) and en.plain and en.text == "nominal":
                target = "nominal"
            elif isinstance(en, YScalar):
                target = _const_float(en)
            else:
                target = _profile(en)
        elif "rate" in c:
            kind = "rate"
            rn = c.req("rate")
            target = _const_float(rn) if isinstance(rn, YScalar) else _profile(rn)
        else:
            kind = "inequality"
            lower = _const_float(c.req("at_least")) if "at_least" in c else None
            upper = _const_float(c.req("at_most")) if "at_most" in c else None
            if lower is not None and upper is not None and lower > upper:
                raise c.req("at_most").error(f"{c.path}: at_most ({upper}) is below at_least "
                                             f"({lower})", value=upper)
        level = 1
        if "level" in c:
            ln = c.req("level").as_scalar()
            if ln.plain and ln.text in LEVELS:
                level = LEVELS[ln.text]
            else:
                if not ln.is_number():
                    raise ln.error(f"{ln.path}: unknown level '{ln.text}'", value=ln.text,
                                   choices=(*LEVELS, "1", "2", "..."))
                level = ln.as_int()
                if level < 1:
                    raise ln.error(f"{ln.path}: levels count from 1 (primary)", value=level)
        gain = _positive(c.req("gain"), "a gain", allow_zero=True) if "gain" in c else 1.0
        weight = _positive(c.req("weight"), "a weight", allow_zero=True) if "weight" in c else 1.0
        if kind == "rate" and "gain" in c:
            raise c.key_node("gain").error(f"{c.path}: a rate constraint is velocity level "
                                           "only: it has a feed-forward and no feedback gain")
        band = 0.02
        if "band" in c:
            if kind != "inequality":
                raise c.key_node("band").error(f"{c.path}: a hysteresis band belongs to an "
                                               "inequality (at_least / at_most)")
            band = _positive(c.req("band"), "a hysteresis band", allow_zero=True)
        max_rate = _positive(c.req("max_rate"), "max_rate") if "max_rate" in c else None
        kp, kd = _pd_gains(c, gain)
        out.append((Constraint(c.req("output").as_str(), kind, target, lower, upper, gain,
                               weight, level, c.loc, band, max_rate, kp, kd), c))
    return out


def _measurements(node: YNode | None) -> list[Measurement]:
    if node is None:
        return []
    m = node.as_map()
    out = []
    for name, mn in m.items():
        _key_ident(m, name, "measurement name")
        mm = mn.as_map()
        mm.check_keys(MEASUREMENT_KEYS, required=("expr", "sigma"))
        gate = _positive(mm.req("gate"), "a gate") if "gate" in mm else 3.5
        sigma = _positive(mm.req("sigma"), "a noise level")
        if sigma * sigma < 1e-300:  # its variance would be 0: a singular innovation covariance
            raise mm.req("sigma").error(f"{mm.path}.sigma: too small ({sigma:g})", value=sigma)
        # cycles gated before a re-acquisition (0: gated for ever); absent: the task's
        regain = (mm.req("regain_after").as_scalar().as_int_in(0, REGAIN_MAX)
                  if "regain_after" in mm else None)
        out.append(Measurement(name, _expr(mm.req("expr"), f"measurement {name}"),
                               sigma, mm.loc, gate, regain))
    return out


# --------------------------------------------------------------------------- cross-checks


def _unique(kind_by_name: dict[str, tuple[str, Location]], name: str, kind: str,
            loc: Location) -> None:
    if name in kind_by_name:
        k0, l0 = kind_by_name[name]
        raise SpecError(f"'{name}' is declared as a {kind} but is already a {k0} "
                        f"(line {l0.line})", location=loc, value=name)
    kind_by_name[name] = (kind, loc)


def _check_names(e: Expr, allowed: set[str], what: str) -> None:
    for n in ex.names(e.ast):
        if n.name not in allowed:
            raise SpecError(f"{what}: undeclared name '{n.name}'", location=e.loc_at(n.offset),
                            value=n.name, choices=sorted(allowed))


def _frame_tree(spec_frames: list[Frame], robots: list[Robot]) -> None:
    names = {f.name: f for f in spec_frames}
    robot_names = {r.name for r in robots}
    for f in spec_frames:
        if f.parent == WORLD or f.parent in names:
            continue
        if "/" in f.parent:
            rname = f.parent.split("/", 1)[0]
            if rname not in robot_names:
                raise SpecError(f"frames.{f.name}: unknown robot '{rname}' in '{f.parent}'",
                                location=f.parent_loc, value=rname, choices=sorted(robot_names))
            continue
        choices = [WORLD, *names, *(f"{r}/LINK" for r in sorted(robot_names))]
        raise SpecError(f"frames.{f.name}: unknown frame '{f.parent}'", location=f.parent_loc,
                        value=f.parent, choices=choices)
    # cycles: follow parents among declared frames
    for f in spec_frames:
        seen = [f.name]
        p = f.parent
        while p in names:
            if p in seen:
                cycle = " -> ".join([*seen[seen.index(p):], p])
                raise SpecError(f"frames.{f.name}: the frames form a cycle: {cycle}",
                                location=f.parent_loc, value=cycle)
            seen.append(p)
            p = names[p].parent


def _package_path(spec_path: Path, node: YNode | None) -> tuple[Path, ...]:
    """Where ``package://NAME/...`` resolves: the spec's ``package_path`` (folders relative to
    the spec), then $ITASCC_PACKAGE_PATH and $ROS_PACKAGE_PATH (colon-separated), then the
    ``share`` folders of Python packages that ship robot descriptions (cmeel's prefix, as
    example-robot-data installs it)."""
    dirs: list[Path] = []
    if node is not None:
        for item in node.as_seq():
            d = (Path(item.loc.file).parent / item.as_str()).resolve()
            if not d.is_dir():
                raise item.error(f"{item.path}: no such folder: {d}", value=item.as_str())
            dirs.append(d)
    return tuple(dirs) + package_search_path()


def package_search_path() -> tuple[Path, ...]:
    """The search path for ``package://`` beyond the spec's own folders."""
    import os
    import sysconfig

    dirs = []
    for var in ("ITASCC_PACKAGE_PATH", "ROS_PACKAGE_PATH"):
        dirs += [Path(d) for d in os.environ.get(var, "").split(os.pathsep) if d]
    share = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"
    if share.is_dir():
        dirs.append(share)
    return tuple(dirs)


def resolve_package(uri: str, search: tuple[Path, ...]) -> Path | None:
    """The file of a ``package://NAME/rest`` URI on the search path (None if not found)."""
    rest = uri[len("package://"):]
    for d in search:
        if (d / rest).exists():
            return (d / rest).resolve()
    return None


def _urdf_path(spec_path: Path, urdf: str, node: YNode, search: tuple[Path, ...]) -> Path:
    """The URDF file, relative to the spec or a ``package://`` URI on the search path; an
    error at the urdf key if it is no file."""
    if urdf.startswith("package://"):
        found = resolve_package(urdf, search)
        if found is None:
            raise node.error(f"{node.path}: {urdf} not found on the package path "
                             f"({', '.join(map(str, search)) or 'empty'}; set package_path in "
                             "the spec or $ITASCC_PACKAGE_PATH)", value=urdf)
        urdf = str(found)
    try:  # relative to the file that names it (a spec it extends may sit elsewhere)
        p = (Path(node.loc.file).parent / urdf).resolve()
        ok = p.is_file()
    except (OSError, ValueError) as e:  # a NUL byte, a name too long, a loop of links
        raise node.error(f"{node.path}: not a usable file name: {e}", value=str(urdf)) from None
    if not ok:
        raise node.error(f"{node.path}: URDF file not found: {p}", value=str(urdf))
    return p


def _load_root(path: Path, seen: frozenset[Path]) -> tuple[YMap, list[Path]]:
    """The spec's top-level mapping, with ``extends: OTHER.yaml`` resolved: the other spec's
    sections with this file's merged in (mappings key by key, at every depth; a list or a
    value replaces the other's), every node keeping the file and line it came from. And the
    files read."""
    root = load_yaml(path).as_map()
    files = [path.resolve()]
    if "extends" not in root:
        return root, files
    en = root.req("extends")
    parent_path = (path.parent / en.as_str()).resolve()
    if not parent_path.is_file():
        raise en.error(f"extends: no spec file {parent_path}", value=en.as_str())
    if parent_path in seen or parent_path == path.resolve():
        raise en.error("extends: the specs extend each other", value=en.as_str())
    parent, parent_files = _load_root(parent_path, seen | {path.resolve()})
    merged = _merge(parent, YMap(root.loc, root.path,
                                 {k: e for k, e in root.entries.items() if k != "extends"}))
    return merged, files + parent_files


def _merge(base: YMap, over: YMap) -> YMap:
    """base with over's entries: mappings merged key by key, anything else replaced."""
    entries = dict(base.entries)
    for k, (kn, vn) in over.entries.items():
        old = entries.get(k)
        if old is not None and isinstance(vn, YMap) and isinstance(old[1], YMap):
            vn = _merge(old[1], vn)
        entries[k] = (kn, vn)
    return YMap(over.loc, over.path, entries)


def parse_spec(path: Path | str) -> TaskSpec:
    """Read and validate a task file."""
    path = Path(path)
    root, spec_files = _load_root(path, frozenset())
    root.check_keys(TOP_KEYS, required=("task", "robots", "loops", "outputs", "constraints"))
    tn = root.req("task")
    task = tn.as_str()
    if not IDENT.match(task) or task in C_KEYWORDS or len(task) > 40 or task.startswith("_"):
        raise tn.error(f"task: '{task}' is not usable as a C identifier prefix: use letters, "
                       "digits and '_', starting with a letter, at most 40 characters, not a "
                       "C keyword", value=task)

    robots = _robots(root.req("robots"))
    constants = _constants(root.get("constants"))
    frames = _frames(root.get("frames"))
    groups = _uncertainty(root.get("uncertainty"))
    loops = _loops(root.req("loops"))
    outputs = _outputs(root.req("outputs"))
    cons = _constraints(root.req("constraints"))
    meas = _measurements(root.get("measurements"))

    # one namespace for everything an expression can name
    symbols: dict[str, tuple[str, Location]] = {}
    frame_ns: dict[str, tuple[str, Location]] = {}
    for r in robots:
        for j in r.joints or ():
            _unique(symbols, f"{r.name}.{j}", "joint coordinate", r.loc)
        _unique(frame_ns, r.name, "robot", r.loc)
    cn = root.get("constants")
    for k in constants:
        assert isinstance(cn, YMap)
        _unique(symbols, k, "constant", cn.key_node(k).loc)
    for g in groups:
        for c in g.coords:
            _unique(symbols, c, "uncertainty coordinate", g.loc)
    for lp in loops:
        for fname, _ in lp.features:
            _unique(symbols, fname, f"feature coordinate of loop {lp.name}", lp.loc)
    for f in frames:
        _unique(frame_ns, f.name, "frame", f.loc)
    _frame_tree(frames, robots)

    frame_names = {f.name for f in frames}
    unc = {c for g in groups for c in g.coords}
    consts = set(constants)
    for f in frames:
        for mo in f.motions:
            _check_names(mo.amount, unc | consts, f"frames.{f.name}.motion")
    absorbed: dict[str, tuple[str, Motion]] = {}  # coordinate -> (loop, motion) absorbing it
    for lp in loops:
        own = {n for n, _ in lp.features}
        for key in ("o1", "o2", "f1", "f2"):
            v = getattr(lp, key)
            if v is None:
                continue
            if v != WORLD and v not in frame_names:
                raise SpecError(f"loops.{lp.name}.{key}: unknown frame '{v}'",
                                location=lp.frame_locs[key], value=v,
                                choices=[WORLD, *sorted(frame_names)])
        used: set[str] = set()
        ncontour = 0
        for i, sub in enumerate(lp.sub):
            for mo in sub.motions:
                _check_names(mo.amount, own | unc | consts, f"loops.{lp.name}")
                used |= {n.name for n in ex.names(mo.amount.ast)}
                if mo.kind == "contour":
                    ncontour += 1
                    if i != 0 or sub.inverse:
                        raise SpecError(f"loops.{lp.name}: a contour motion belongs in o1_to_f1 "
                                        "(the feature frame on the object)", location=mo.loc)
        if ncontour > 1:
            raise SpecError(f"loops.{lp.name}: at most one contour motion per loop",
                            location=lp.loc)
        if ncontour:
            chain = lp.sub[0].motions
            k = next(i for i, mo in enumerate(chain) if mo.kind == "contour")
            amount = chain[k].amount.ast
            if not (isinstance(amount, ex.Name) and amount.name in own):
                raise SpecError(f"loops.{lp.name}: the contour's amount is the arc length, one "
                                "of the loop's feature coordinates", location=chain[k].loc,
                                choices=sorted(own))
            if chain[k].contour_feedforward and not any(
                    mo.kind == "rz" for mo in chain[k + 1:]):
                raise SpecError(f"loops.{lp.name}: a contour with feedforward needs an rz by "
                                "an uncertainty coordinate after it (the rotation that the "
                                "curvature turns)", location=chain[k].loc)
            for mo in chain[k + 1:]:  # absorbed into the contour state each cycle
                a = mo.amount.ast
                if mo.kind not in ("tx", "ty", "rz") or not (isinstance(a, ex.Name)
                                                              and a.name in unc):
                    raise SpecError(f"loops.{lp.name}: after a contour motion only tx, ty or rz "
                                    "by an uncertainty coordinate may follow (the estimated "
                                    "contour error is absorbed into the contour state)",
                                    location=mo.loc, value=mo.kind, choices=("tx", "ty", "rz"))
                absorbed[a.name] = (lp.name, mo)
        if len(lp.features) != 6:
            raise SpecError(f"loops.{lp.name}: a loop needs exactly 6 feature coordinates "
                            f"(minimal: they parametrise the relative pose o1 -> o2); got "
                            f"{len(lp.features)}: {', '.join(n for n, _ in lp.features)}",
                            location=lp.frame_locs["features"], value=len(lp.features))
        for fname, _ in lp.features:
            if fname not in used:
                raise SpecError(f"loops.{lp.name}: feature coordinate '{fname}' is declared "
                                "but not used in any of the loop's motions", location=lp.loc,
                                value=fname)

    # an absorbed coordinate restarts from zero each cycle: nothing else may depend on it
    for name, (lname, mo0) in absorbed.items():
        uses = [(f"frames.{f.name}", m) for f in frames for m in f.motions]
        uses += [(f"loops.{lp.name}", m) for lp in loops for sub in lp.sub for m in sub.motions]
        for where, m in uses:
            if m is not mo0 and name in {n.name for n in ex.names(m.amount.ast)}:
                raise SpecError(f"{where}: '{name}' is absorbed into the contour state of loop "
                                f"{lname} each cycle and cannot be used elsewhere",
                                location=m.loc, value=name)
        for what, e in [(f"outputs.{o.name}", o.expr) for o in outputs] + \
                       [(f"measurements.{z.name}", z.expr) for z in meas]:
            for n in ex.names(e.ast):
                if n.name == name:
                    raise SpecError(f"{what}: '{name}' is absorbed into the contour state of "
                                    f"loop {lname} each cycle and cannot be used elsewhere",
                                    location=e.loc_at(n.offset), value=name)
    feats = {n for lp in loops for n, _ in lp.features}
    joints = {f"{r.name}.{j}" for r in robots for j in r.joints or ()}
    expr_names = feats | unc | consts | joints
    for o in outputs:
        _check_names(o.expr, expr_names, f"outputs.{o.name}")
    for m in meas:
        _check_names(m.expr, expr_names, f"measurements.{m.name}")
    seen_out: set[str] = set()
    names_out = [o.name for o in outputs]  # outputs live in a namespace of their own
    # expand the "q" group: one output y_si = q_i per joint
    expanded = list(outputs)
    constraints: list[Constraint] = []
    for c, cnode in cons:
        onode = cnode.req("output")
        if c.output == "q":
            for r in robots:
                for j in r.joints or ():
                    jname = f"{r.name}.{j}"
                    oname = f"q.{jname}"
                    if oname in seen_out:
                        raise onode.error(f"{cnode.path}: joint outputs (q) constrained twice")
                    seen_out.add(oname)
                    jexpr = Expr(jname, ex.Name(jname, 0), onode.loc)
                    expanded.append(Output(oname, jexpr, onode.loc, joint=jname))
                    constraints.append(Constraint(oname, c.kind, c.target, c.lower, c.upper,
                                                  c.gain, c.weight, c.level, c.loc, c.band,
                                                  c.max_rate, c.kp, c.kd))
            continue
        if c.output not in names_out:
            raise onode.error(f"{cnode.path}: unknown output '{c.output}'", value=c.output,
                              choices=[*names_out, "q"])
        if c.output in seen_out:
            raise onode.error(f"{cnode.path}: output '{c.output}' is constrained twice",
                              value=c.output)
        seen_out.add(c.output)
        constraints.append(c)
    sources = list(spec_files)
    resolved_robots = []
    robots_node = root.req("robots").as_map()
    search = _package_path(path, root.get("package_path"))
    for r in robots:
        urdf = _urdf_path(path, str(r.urdf), robots_node.req(r.name).as_map().req("urdf"),
                          search)
        resolved_robots.append(Robot(r.name, urdf, r.base, r.joints, r.q_nominal, r.loc))
        sources.append(urdf)
    control = _control(root.get("control"))
    if control.scheme == "velocity":
        for c in constraints:
            if c.kp is not None:
                raise SpecError(f"constraint on {c.output}: kp, kd, bandwidth and damping_ratio "
                                "are gains of the acceleration scheme (control: {scheme: "
                                "acceleration}); the velocity scheme has gain", location=c.loc,
                                value=c.output)
    regain = 25
    if "estimation" in root:
        em = root.req("estimation").as_map()
        em.check_keys(ESTIMATION_KEYS)
        if "regain_after" in em:
            # cycles (0: a gated measurement stays gated)
            regain = em.req("regain_after").as_scalar().as_int_in(0, REGAIN_MAX)
    nq = sum(len(r.joints or ()) for r in robots)
    if control.joint_weights is not None and len(control.joint_weights) != nq:
        raise root.req("control").as_map().req("joint_weights").error(
            f"control.joint_weights: expected {nq} weights (one per joint), got "
            f"{len(control.joint_weights)}", value=len(control.joint_weights))
    return TaskSpec(task, path, tuple(resolved_robots), constants, tuple(frames), tuple(groups),
                    tuple(loops), tuple(expanded), tuple(constraints), tuple(meas),
                    tuple(dict.fromkeys(sources)), control, regain, search)
