"""The generic scenario: what the MuJoCo plant of any task is made of, beyond the spec.

A task needs no scenario file: ``default_scenario`` builds one from the spec alone (every
measurement computed from MuJoCo's kinematics of the true world, the uncertainty's true
values drawn from its prior). A scenario in ``<task>.scenarios.yaml`` (read with the spec's
located YAML, so errors point at file:line:column) may add, per name:

    description, extends, duration, solver, seed, weights  (as for the paper's cell)
    uncertainty: {COORD: true value, ...}          the others are drawn from the prior
    tolerance:   {OUTPUT: band, ...}               for the summary's time within tolerance
    timestep:    physics step (s), a divisor of the control period
    objects:     - {name, at, type, size, xyz, rpy, rgba, friction, weld_to}
    measurements: {NAME: {sensor, frame | joint | function, axis, component, relative_to,
                          sigma, bias, every, width, height, fovy}}

``at`` and ``frame`` name a frame of the task, a robot link ``robot/link``, ``world``, or a
loop's true object ``LOOP.o1`` / ``LOOP.o2``, all at their true poses; ``weld_to`` closes a
kinematic chain through the object (a weld to that frame's body, as a grasp does). Bindings
to what does not exist are errors at the binding, with the valid names.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from itascc.contract import SOLVERS
from itascc.errors import SpecError
from itascc.spec.schema import TaskSpec
from itascc.spec.yamlsrc import YMap, YNode, load_yaml

CELLS = ("generic", "contour_plate")  # contour_plate: the paper's cell (itascc.sim.paper)
OBJECT_TYPES = ("box", "sphere", "cylinder", "capsule", "plane")
SENSORS = ("rangefinder", "force", "torque", "frame_position", "frame_orientation",
           "joint_position", "camera", "function")
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
COMPONENTS = {"force": ("x", "y", "z"), "torque": ("x", "y", "z"),
              "frame_position": ("x", "y", "z"),
              # the rotation of frame against relative_to as roll, pitch, yaw (fixed axes
              # x, y, z), or the angle of the rotation
              "frame_orientation": ("roll", "pitch", "yaw", "angle")}
DEFAULT_DURATION = 10.0
DEFAULT_TOLERANCE = 0.005  # in the output's units (m or rad), when the scenario gives none


@dataclass(frozen=True)
class SceneObject:
    name: str
    at: str
    type: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)
    friction: float = 0.5
    weld_to: str | None = None
    node: YNode | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Binding:
    """A measurement taken from a MuJoCo sensor (or a user function) of the plant."""

    measurement: str
    sensor: str
    frame: str | None = None
    joint: str | None = None
    axis: str = "+z"
    component: str | None = None
    relative_to: str = "world"
    sigma: float | None = None  # None: the spec's sigma
    bias: float = 0.0
    every: int = 1  # control cycles between readings
    function: str | None = None  # "module:callable" (camera, function)
    camera: tuple[int, int, float] = (320, 240, 60.0)  # width, height, fovy (deg)
    node: YNode | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class GenericScenario:
    name: str
    description: str = ""
    duration: float = DEFAULT_DURATION
    solver: str = "pinv"
    seed: int = 0
    weights: dict[str, float] = field(default_factory=dict)
    uncertainty: dict[str, float] = field(default_factory=dict)
    tolerance: dict[str, float] = field(default_factory=dict)
    timestep: float = 0.001
    objects: tuple[SceneObject, ...] = ()
    bindings: tuple[Binding, ...] = ()
    cell: str = "generic"
    file: Path | None = None


def default_scenario(spec: TaskSpec) -> GenericScenario:
    return GenericScenario("default", description=f"{spec.name} on a plant built from the spec "
                           "alone: every measurement from MuJoCo's kinematics of the true world")


def with_options(sc: GenericScenario, duration: float | None = None, solver: str | None = None,
                 seed: int | None = None) -> GenericScenario:
    """The scenario with the command line's options."""
    kw = {}
    if duration is not None:
        if duration <= 0:
            raise SpecError(f"--duration must be > 0, got {duration}", value=duration)
        kw["duration"] = float(duration)
    if solver is not None:
        if solver not in SOLVERS:
            raise SpecError(f"unknown solver '{solver}'", value=solver, choices=SOLVERS)
        kw["solver"] = solver
    if seed is not None:
        kw["seed"] = int(seed)
    return replace(sc, **kw)


def scenario_file(spec_path: Path) -> Path:
    spec_path = Path(spec_path)
    return spec_path.with_name(spec_path.stem + ".scenarios.yaml")


def scenario_cell(spec_path: Path, name: str) -> str:
    """The cell a scenario of the file runs on ("generic" or "contour_plate"), following
    ``extends``."""
    table = scenario_table(spec_path)
    seen: set[str] = set()
    while True:
        if name not in table:
            raise table.error(f"unknown scenario '{name}'", value=name, choices=table.keys())
        node = table.req(name).as_map()
        if "cell" in node:
            v = node.req("cell").as_str()
            if v not in CELLS:
                raise node.req("cell").error(f"unknown cell '{v}'", value=v, choices=CELLS)
            return v
        if "extends" not in node or name in seen:
            return "generic"
        seen.add(name)
        name = node.req("extends").as_str()


def scenario_table(spec_path: Path) -> YMap:
    """The ``scenarios`` mapping of the spec's scenario file (located YAML)."""
    path = scenario_file(spec_path)
    if not path.exists():
        raise SpecError(f"no scenarios for {spec_path}: expected {path}", value=str(path))
    root = load_yaml(path).as_map()
    root.check_keys(("scenarios",), required=("scenarios",))
    return root.req("scenarios").as_map()


SCENARIO_KEYS = ("description", "extends", "cell", "duration", "solver", "seed", "weights",
                 "uncertainty", "tolerance", "timestep", "objects", "measurements")


def load_generic(spec_path: Path, spec: TaskSpec, name: str) -> GenericScenario:
    table = scenario_table(spec_path)
    if name not in table:
        raise table.error(f"unknown scenario '{name}'", value=name, choices=table.keys())
    return replace(_resolve(table, name, spec, set()), file=scenario_file(spec_path))


def _resolve(table: YMap, name: str, spec: TaskSpec, seen: set[str]) -> GenericScenario:
    if name in seen:
        raise table.error(f"scenario '{name}' extends itself", value=name)
    node = table.req(name).as_map()
    node.check_keys(SCENARIO_KEYS)
    base = GenericScenario(name)
    if "extends" in node:
        parent = node.req("extends").as_str()
        if parent not in table:
            raise node.req("extends").error(f"unknown scenario '{parent}'", value=parent,
                                            choices=table.keys())
        base = replace(_resolve(table, parent, spec, seen | {name}), name=name)
    kw: dict = {}
    if "description" in node:
        kw["description"] = node.req("description").as_str()
    if "cell" in node:
        v = node.req("cell").as_str()
        if v != "generic":
            raise node.req("cell").error(f"scenario '{name}' runs on cell '{v}', not on the "
                                         "generic plant", value=v, choices=CELLS)
    for key in ("duration", "timestep"):
        if key in node:
            v = node.req(key).as_float()
            if not v > 0:
                raise node.req(key).error(f"{key} must be > 0", value=v)
            kw[key] = v
    if "solver" in node:
        kw["solver"] = _choice(node, "solver", SOLVERS)
    if "seed" in node:
        kw["seed"] = node.req("seed").as_scalar().as_int()
    y_names = [o.name for o in spec.outputs]
    u_names = spec.uncertainty_coords
    for key, names, what in (("weights", y_names + ["q"] + [f"q.{r.name}" for r in spec.robots],
                              "output"),
                             ("uncertainty", u_names, "uncertainty coordinate"),
                             ("tolerance", y_names, "output")):
        if key in node:
            m = node.req(key).as_map()
            vals = {}
            for k, v in m.items():
                if k not in names:
                    raise m.key_node(k).error(f"{key}: unknown {what} '{k}'", value=k,
                                              choices=names)
                vals[k] = v.as_float()
                if key == "tolerance" and not vals[k] > 0:
                    raise v.error("a tolerance must be > 0", value=vals[k])
            kw[key] = {**getattr(base, key), **vals}
    if "objects" in node:
        kw["objects"] = tuple(_object(o) for o in node.req("objects").as_seq())
        names_seen: set[str] = set()
        for o in kw["objects"]:
            if o.name in names_seen:
                raise o.node.error(f"object '{o.name}' defined twice", value=o.name)
            names_seen.add(o.name)
    if "measurements" in node:
        m = node.req("measurements").as_map()
        z_names = [zm.name for zm in spec.measurements]
        binds = {b.measurement: b for b in base.bindings}
        for k, v in m.items():
            if k not in z_names:
                raise m.key_node(k).error(f"measurements: the task has no measurement '{k}'",
                                          value=k, choices=z_names)
            binds[k] = _binding(k, v)
        kw["bindings"] = tuple(binds.values())
    return replace(base, **kw)


def _choice(m: YMap, key: str, choices: tuple[str, ...], what: str | None = None) -> str:
    """m[key], one of choices (else a located error listing them)."""
    v = m.req(key).as_str()
    if v not in choices:
        raise m.req(key).error(f"unknown {what or key} '{v}'", value=v, choices=choices)
    return v


def _floats(node: YNode, n: int | None = None) -> tuple[float, ...]:
    return tuple(node.as_floats(n))


def _object(node: YNode) -> SceneObject:
    m = node.as_map()
    m.check_keys(("name", "at", "type", "size", "xyz", "rpy", "rgba", "friction", "weld_to"),
                 required=("name", "at", "type", "size"))
    typ = _choice(m, "type", OBJECT_TYPES, "object type")
    size = _floats(m.req("size"))
    if not 1 <= len(size) <= 3 or any(not s > 0 for s in size):
        raise m.req("size").error("size: 1 to 3 positive numbers (MuJoCo's geom size: half "
                                  "extents, or radius and half length)", value=list(size))
    kw = {}
    for key, n in (("xyz", 3), ("rpy", 3), ("rgba", 4)):
        if key in m:
            kw[key] = _floats(m.req(key), n)
    if "friction" in m:
        kw["friction"] = m.req("friction").as_float()
    if "weld_to" in m:
        kw["weld_to"] = m.req("weld_to").as_str()
    return SceneObject(m.req("name").as_str(), m.req("at").as_str(), typ, size, node=node, **kw)


def _binding(name: str, node: YNode) -> Binding:
    m = node.as_map()
    m.check_keys(("sensor", "frame", "joint", "axis", "component", "relative_to", "sigma",
                  "bias", "every", "function", "width", "height", "fovy"), required=("sensor",))
    sensor = _choice(m, "sensor", SENSORS)
    need = {"rangefinder": ("frame",), "force": ("frame", "component"),
            "torque": ("frame", "component"), "frame_position": ("frame", "component"),
            "frame_orientation": ("frame", "component"), "joint_position": ("joint",),
            "camera": ("frame", "function"), "function": ("function",)}[sensor]
    for key in need:
        if key not in m:
            raise m.error(f"measurements.{name}: a {sensor} binding needs '{key}'")
    kw: dict = {}
    for key in ("frame", "joint", "relative_to", "function"):
        if key in m:
            kw[key] = m.req(key).as_str()
    if "axis" in m:
        kw["axis"] = _choice(m, "axis", AXES)
    if "component" in m:
        kw["component"] = _choice(m, "component", COMPONENTS.get(sensor, ()),
                                  f"component of a {sensor}")
    if "sigma" in m:
        kw["sigma"] = m.req("sigma").as_float()
        if kw["sigma"] < 0:
            raise m.req("sigma").error("sigma must be >= 0", value=kw["sigma"])
    if "bias" in m:
        kw["bias"] = m.req("bias").as_float()
    if "every" in m:
        kw["every"] = m.req("every").as_scalar().as_int_in(1, 1_000_000)
    if sensor == "camera":
        w = m.req("width").as_scalar().as_int_in(16, 4096) if "width" in m else 320
        h = m.req("height").as_scalar().as_int_in(16, 4096) if "height" in m else 240
        fovy = m.req("fovy").as_float() if "fovy" in m else 60.0
        kw["camera"] = (w, h, fovy)
    return Binding(name, sensor, node=node, **kw)


def true_uncertainty(spec: TaskSpec, sc: GenericScenario) -> np.ndarray:
    """The uncertainty coordinates' true values: the scenario's, else drawn from the prior
    N(mean0, sigma0^2) with the scenario's seed (one draw per coordinate, in spec order, so
    a coordinate's value does not depend on which others the scenario sets)."""
    rng = np.random.default_rng([sc.seed, 14])
    out = []
    for g in spec.uncertainty:
        for c, m0, s0 in zip(g.coords, g.mean0, g.sigma0):
            draw = m0 + s0 * rng.standard_normal()
            out.append(sc.uncertainty.get(c, draw))
    return np.array(out, dtype=float)
