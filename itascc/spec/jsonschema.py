"""A JSON Schema (draft 2020-12) of the task spec language, for editors (``itascc schema``).

YAML editors with a schema (yaml-language-server, as VS Code's YAML extension, Neovim, Emacs
and Helix use it) then complete keys, show their descriptions and mark unknown keys as the
user types. The schema checks the shape of a spec (keys, types, enumerations); the parser
(``itascc.spec.parse``) stays the judge of the rest: names declared, frames forming a tree,
six feature coordinates per loop, expressions. ``tests/test_schema.py`` checks that every spec
in ``task_specs/`` validates and that each section's properties are the keys the parser allows
(its ``*_KEYS`` constants).
"""

from __future__ import annotations

import json
from typing import Any

from itascc.spec.schema import ELEMENTARY, EULER_ORDERS, LEVELS, UNCERTAINTY_MODELS
from itascc.spec.yamlsrc import YMap, YNode, YScalar, YSeq

SCHEMA_ID = "urn:itascc:task-spec"

NAME = {"type": "string", "pattern": "^[A-Za-z_][A-Za-z0-9_]{0,63}$"}
NUMBER_OR_CONST = {"anyOf": [{"type": "number"}, {"type": "string"}],
                   "description": "a number or a constant expression such as pi/2"}
EXPR = {"anyOf": [{"type": "string"}, {"type": "number"}],
        "description": "an expression over joint (robot.joint), feature and uncertainty "
                       "coordinates and constants: + - * / ^, sin cos tan asin acos atan "
                       "atan2 sinh cosh tanh exp log sqrt abs min max hypot, pi"}


def _vec(n: int, item: dict[str, Any] | None = None, what: str = "") -> dict[str, Any]:
    return {"type": "array", "items": item or {"type": "number"}, "minItems": n,
            "maxItems": n, **({"description": what} if what else {})}


def _obj(props: dict[str, Any], required: tuple[str, ...] = (), what: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
    if required:
        out["required"] = list(required)
    if what:
        out["description"] = what
    return out


def _nonneg(what: str) -> dict[str, Any]:
    return {"type": "number", "minimum": 0, "description": what}


def _positive(what: str) -> dict[str, Any]:
    return {"type": "number", "exclusiveMinimum": 0, "description": what}


def _motion() -> dict[str, Any]:
    """One chain item: an elementary motion, an Euler triple, xyz, rpy, or a contour."""
    one = [_obj({k: EXPR}, (k,), f"{'translation along' if k[0] == 't' else 'rotation about'}"
                f" {k[1]} by the amount (m or rad)") for k in ELEMENTARY]
    one += [_obj({f"euler_{o}": _vec(3, EXPR)}, (f"euler_{o}",),
                 f"rotations about the moving {', '.join(o)} axes") for o in EULER_ORDERS]
    one.append(_obj({"xyz": _vec(3, EXPR)}, ("xyz",), "tx, ty, tz"))
    one.append(_obj({"rpy": _vec(3, EXPR)}, ("rpy",), "fixed-axis roll, pitch, yaw"))
    one.append(_obj({
        "contour": {**NAME, "description": "the arc length: a feature coordinate of the loop"},
        "start": _vec(3, NUMBER_OR_CONST, "the planar start pose [x, y, angle] on o1"),
        "feedforward": {"enum": ["curvature"],
                        "description": "the following rz turns at kappa * s_dot"},
    }, ("contour",), "the velocity-level feature frame of an unknown contour"))
    return {"oneOf": one}


def _chain(what: str) -> dict[str, Any]:
    return {"anyOf": [{"type": "array", "items": {"$ref": "#/$defs/motion"}}, {"type": "null"}],
            "description": what}


def _profile() -> dict[str, Any]:
    return {"oneOf": [
        NUMBER_OR_CONST,
        _obj({"constant": NUMBER_OR_CONST}, ("constant",)),
        _obj({"ramp": _obj({"start": NUMBER_OR_CONST, "rate": NUMBER_OR_CONST}, ("rate",),
                           "v = start + rate t")}, ("ramp",)),
        _obj({"sine": _obj({"offset": NUMBER_OR_CONST, "amplitude": NUMBER_OR_CONST,
                            "frequency": NUMBER_OR_CONST, "phase": NUMBER_OR_CONST},
                           ("amplitude", "frequency"),
                           "v = offset + amplitude sin(2 pi frequency t + phase)")}, ("sine",)),
        _obj({"table": {"type": "array", "minItems": 2, "items": _vec(2, NUMBER_OR_CONST),
                        "description": "[[t, v], ...], piecewise linear, held at its ends"}},
             ("table",)),
    ]}


def _pose(what: str) -> dict[str, Any]:
    return _obj({"xyz": _vec(3, what="translation (m)"),
                 "rpy": _vec(3, NUMBER_OR_CONST, "fixed-axis roll, pitch, yaw (rad)")},
                what=what)


def sections() -> dict[str, dict[str, Any]]:
    """Each section's object schema, by the name of the parser's key constant."""
    pose = _pose("a constant offset")
    top = _obj({
            "task": {**NAME, "maxLength": 40, "description": "the task's name, a C identifier "
                     "prefix of the generated code"},
            "description": {"type": "string"},
            "robots": {"type": "object", "minProperties": 1,
                       "additionalProperties": {"$ref": "#/$defs/robot"},
                       "propertyNames": NAME, "description": "name: {urdf, base, joints, "
                       "q_nominal}"},
            "constants": {"type": ["object", "null"], "propertyNames": NAME,
                          "additionalProperties": NUMBER_OR_CONST},
            "frames": {"type": ["object", "null"], "propertyNames": NAME,
                       "additionalProperties": {"$ref": "#/$defs/frame"}},
            "uncertainty": {"type": ["object", "null"], "propertyNames": NAME,
                            "additionalProperties": {"$ref": "#/$defs/uncertainty"}},
            "loops": {"type": "object", "minProperties": 1, "propertyNames": NAME,
                      "additionalProperties": {"$ref": "#/$defs/loop"},
                      "description": "kinematic loops o1 -> f1 -> f2 -> o2"},
            "outputs": {"type": "object", "propertyNames": NAME, "additionalProperties": EXPR,
                        "description": "name: expression"},
            "constraints": {"type": "array", "items": {"$ref": "#/$defs/constraint"}},
            "measurements": {"type": ["object", "null"], "propertyNames": NAME,
                             "additionalProperties": {"$ref": "#/$defs/measurement"}},
            "control": {"$ref": "#/$defs/control"},
            "estimation": {"$ref": "#/$defs/estimation"},
            "package_path": {"type": "array", "items": {"type": "string"},
                             "description": "folders (relative to the spec) where package:// "
                             "URIs resolve"},
            "extends": {"type": "string", "description": "another spec (relative to this "
                        "one) whose sections this one replaces where it has them (control "
                        "merged key by key)"},
        }, ("task",), "an iTASC task spec")
    # a spec that extends another may give only what it changes
    top["anyOf"] = [{"required": ["extends"]},
                    {"required": ["robots", "loops", "outputs", "constraints"]}]
    return {
        "TOP_KEYS": top,
        "POSE_KEYS": pose,
        "ROBOT_KEYS": _obj({
            "urdf": {"type": "string", "description": "a URDF file relative to the spec, or "
                     "package://NAME/..."},
            "base": {"$ref": "#/$defs/pose"},
            "joints": {"type": "array", "items": NAME, "minItems": 1, "uniqueItems": True,
                       "description": "the task's joints of this robot, in q's order"},
            "q_nominal": {"type": "array", "items": NUMBER_OR_CONST},
        }, ("urdf", "joints")),
        "FRAME_KEYS": _obj({
            "on": {"type": "string", "description": "world, a frame, or robot/link"},
            "xyz": _vec(3, what="translation (m)"),
            "rpy": _vec(3, NUMBER_OR_CONST, "fixed-axis roll, pitch, yaw (rad)"),
            "motion": _chain("motions in uncertainty coordinates and constants, after the "
                             "offset"),
        }, ("on",)),
        "UNCERTAINTY_KEYS": _obj({
            "coords": {"type": "array", "items": NAME, "minItems": 1},
            "model": {"enum": list(UNCERTAINTY_MODELS)},
            "mean0": {"type": "array", "items": {"type": "number"}},
            "sigma0": {"type": "array", "items": {"type": "number", "minimum": 0}},
            "process_noise": {"type": "array", "items": {"type": "number", "minimum": 0}},
            "external": {"type": "boolean", "description": "fed by an external estimator"},
            "reset_after": _positive("s without an informative measurement: back to the "
                                     "prior"),
        }, ("coords",)),
        "LOOP_KEYS": _obj({
            "o1": {"type": "string"}, "o2": {"type": "string"},
            "f1": {"type": "string", "description": "f1 as a frame of the tree (instead of "
                   "o1_to_f1)"},
            "f2": {"type": "string", "description": "f2 as a frame of the tree (instead of "
                   "f2_to_o2)"},
            "features": {"oneOf": [{"type": "object", "propertyNames": NAME,
                                    "additionalProperties": {"type": "number"},
                                    "minProperties": 6, "maxProperties": 6},
                                   {"type": "array", "items": NAME, "minItems": 6,
                                    "maxItems": 6}],
                         "description": "six feature coordinates (name: initial guess)"},
            "o1_to_f1": _chain("sub-motion I"), "f1_to_o1": _chain("sub-motion I, reversed"),
            "f1_to_f2": _chain("sub-motion II"), "f2_to_f1": _chain("sub-motion II, reversed"),
            "f2_to_o2": _chain("sub-motion III"),
            "o2_to_f2": _chain("sub-motion III, reversed"),
        }, ("o1", "o2", "features")),
        "CONTOUR_KEYS": _motion()["oneOf"][-1],
        "RAMP_KEYS": _profile()["oneOf"][2]["properties"]["ramp"],
        "SINE_KEYS": _profile()["oneOf"][3]["properties"]["sine"],
        "CONSTRAINT_KEYS": _obj({
            "output": {"type": "string", "description": "an output, or q (one row per joint)"},
            "equal": {"anyOf": [{"const": "nominal"}, {"$ref": "#/$defs/profile"}]},
            "rate": {"$ref": "#/$defs/profile", "description": "velocity level only"},
            "at_least": NUMBER_OR_CONST, "at_most": NUMBER_OR_CONST,
            "gain": _nonneg("feedback gain K (1/s)"),
            "weight": _nonneg("row weight"),
            "level": {"anyOf": [{"enum": list(LEVELS)}, {"type": "integer", "minimum": 1}],
                      "description": "priority: primary, secondary or 1, 2, 3, ..."},
            "band": _nonneg("hysteresis of an inequality (output units)"),
            "max_rate": _positive("bound on the feedback term K (y_d - y)"),
            "kp": _nonneg("acceleration scheme: position gain (1/s^2)"),
            "kd": _nonneg("acceleration scheme: velocity gain (1/s)"),
            "bandwidth": _positive("acceleration scheme: natural frequency (rad/s): kp = w^2, "
                                   "kd = 2 zeta w"),
            "damping_ratio": _positive("acceleration scheme: zeta (default 1)"),
        }, ("output",)),
        "MEASUREMENT_KEYS": _obj({
            "expr": EXPR, "sigma": _positive("noise standard deviation"),
            "gate": _positive("Mahalanobis gate in standard deviations (default 3.5)"),
            "regain_after": {"type": "integer", "minimum": 0, "maximum": 1_000_000_000,
                             "description": "cycles this measurement may stay gated before "
                             "it is re-acquired (default: estimation.regain_after)"},
        }, ("expr", "sigma")),
        "CONTROL_KEYS": _obj({
            "joint_weights": {"type": "array", "items": _positive("W_q entry")},
            "damping": _nonneg("lambda_max of the damped least squares"),
            "sigma_threshold": _nonneg("singular values below this are damped"),
            "limit_gain": _nonneg("1/s: joint limits as qdot bounds"),
            "velocity_scale": {"type": "number", "exclusiveMinimum": 0, "maximum": 1},
            "qp_regularization": _positive("W_q-weighted Tikhonov term of each QP level"),
            "qp_eps": _positive("the OSQP reference's tolerance"),
            "qp_max_iter": {"type": "integer", "minimum": 1},
            "safe_command": {"enum": ["zero", "last"]},
            "scheme": {"enum": ["velocity", "acceleration"],
                       "description": "velocity: qdot commands; acceleration: qdd solved, "
                       "torques tau = M qdd + h commanded"},
            "acceleration_limit": _positive("rad/s^2 (m/s^2), every joint"),
            "torque_scale": {"type": "number", "exclusiveMinimum": 0, "maximum": 1,
                             "description": "fraction of the URDF effort limits used"},
            "bandwidth": _positive("acceleration scheme: default natural frequency of the "
                                   "rows (rad/s)"),
            "rotor_inertia": _nonneg("kg m^2 added to M's diagonal"),
        }),
        "ESTIMATION_KEYS": _obj({
            "regain_after": {"type": "integer", "minimum": 0, "maximum": 1_000_000_000,
                             "description": "cycles a measurement may stay gated (the "
                             "default of each measurement's regain_after)"},
        }),
    }


# the sections of named entries (robots, frames, ...) whose entries' required keys a spec that
# extends another need not give again (its entries merge into the other spec's)
_MERGED = {"robots": "ROBOT_KEYS", "frames": "FRAME_KEYS", "uncertainty": "UNCERTAINTY_KEYS",
           "loops": "LOOP_KEYS", "measurements": "MEASUREMENT_KEYS"}


def json_schema() -> dict[str, Any]:
    s = sections()
    top = dict(s["TOP_KEYS"])
    # required keys of merged entries: only where the spec extends no other
    full = {}
    for section, key in _MERGED.items():
        req = s[key].pop("required", None)
        if req:
            full[section] = {"additionalProperties": {"required": req}}
    top["if"] = {"required": ["extends"]}
    top["else"] = {"properties": full}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "itascc task spec",
        **top,
        "$defs": {
            "pose": s["POSE_KEYS"], "robot": s["ROBOT_KEYS"], "frame": s["FRAME_KEYS"],
            "uncertainty": s["UNCERTAINTY_KEYS"], "loop": s["LOOP_KEYS"],
            "motion": _motion(), "profile": _profile(), "constraint": s["CONSTRAINT_KEYS"],
            "measurement": s["MEASUREMENT_KEYS"], "control": s["CONTROL_KEYS"],
            "estimation": s["ESTIMATION_KEYS"],
        },
    }


def schema_text() -> str:
    return json.dumps(json_schema(), indent=2) + "\n"


def plain_data(node: YNode) -> Any:
    """A spec's located YAML nodes as the plain data an editor's YAML 1.2 reader sees (keys as
    written, ``on`` a string): what the schema validates."""
    if isinstance(node, YMap):
        return {k: plain_data(v) for k, v in node.items()}
    if isinstance(node, YSeq):
        return [plain_data(v) for v in node]
    assert isinstance(node, YScalar)
    if node.plain:
        if node.text in ("", "~", "null", "Null", "NULL"):
            return None
        if node.text in ("true", "True", "TRUE", "false", "False", "FALSE"):
            return node.text.lower() == "true"
        if node.is_number():
            x = node.as_float()
            return int(x) if x.is_integer() and "." not in node.text and "e" not in \
                node.text.lower() else x
    return node.text
