"""The validated task specification: frozen dataclasses, one per concept of the YAML file.

Every object keeps the ``Location`` it was read from, so that later stages (the model builder,
the rank check) can still point at the file, line and column that caused a problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from itascc.errors import Location
from itascc.spec import expr as ex

# The elementary motions of a chain. "contour" is the velocity-level feature frame: a planar
# pose kept as controller state (x, y, angle in the plane), then a slide along its x axis.
TRANSLATIONS = ("tx", "ty", "tz")
ROTATIONS = ("rx", "ry", "rz")
ELEMENTARY = TRANSLATIONS + ROTATIONS
EULER_ORDERS = ("zxy", "zxz", "xyz", "zyx", "zyz", "xzy", "yxz", "yzx", "xzx", "xyx", "yxy",
                "yzy")
UNCERTAINTY_MODELS = ("constant", "constant_velocity")
LEVELS = {"primary": 1, "secondary": 2}


@dataclass(frozen=True)
class Expr:
    """An expression as written, its AST, and where each of its characters stands."""

    text: str
    ast: ex.Node
    loc: Location
    offset_locs: tuple[Location, ...] = field(repr=False, compare=False, default=())

    def loc_at(self, offset: int) -> Location:
        if 0 <= offset < len(self.offset_locs):
            return self.offset_locs[offset]
        return self.loc


@dataclass(frozen=True)
class Pose:
    """A constant offset: translation ``xyz`` (m) then fixed-axis roll-pitch-yaw ``rpy`` (rad)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Motion:
    """One elementary motion: ``kind`` in ELEMENTARY or "contour"; ``amount`` in m or rad."""

    kind: str
    amount: Expr
    loc: Location
    contour_start: tuple[float, float, float] | None = None  # (x, y, angle) for "contour"
    # "curvature": the contour's rotation coordinate turns at kappa * s_dot, kappa given at run
    # time (Controller.set_curvature): the tangent-angle output's feed-forward
    contour_feedforward: str | None = None


@dataclass(frozen=True)
class Robot:
    name: str
    urdf: Path
    base: Pose
    joints: tuple[str, ...] | None  # None: all movable joints of the URDF, in file order
    q_nominal: tuple[float, ...] | None
    loc: Location


@dataclass(frozen=True)
class Frame:
    """A frame fixed to ``parent`` ("world", a frame, or "robot/link") by an offset and an
    optional chain of motions in uncertainty coordinates and constants."""

    name: str
    parent: str
    offset: Pose
    motions: tuple[Motion, ...]
    loc: Location
    parent_loc: Location


@dataclass(frozen=True)
class UncertaintyGroup:
    name: str
    coords: tuple[str, ...]
    model: str
    mean0: tuple[float, ...]
    sigma0: tuple[float, ...]
    process_noise: tuple[float, ...]  # random-walk intensity: of the value (constant) or of
    external: bool                    # its rate (constant_velocity), units per sqrt(s)
    loc: Location
    reset_after: float | None = None  # s without an informative measurement: back to the prior


@dataclass(frozen=True)
class SubMotion:
    """One of a loop's three sub-motions: a chain (possibly given in reverse) or a frame."""

    motions: tuple[Motion, ...] = ()
    inverse: bool = False
    loc: Location | None = None


@dataclass(frozen=True)
class Loop:
    name: str
    o1: str
    o2: str
    f1: str | None  # f1 given as a frame of the frame tree (then sub-motion I is derived)
    f2: str | None
    features: tuple[tuple[str, float], ...]  # (name, initial guess), in declaration order
    sub: tuple[SubMotion, SubMotion, SubMotion]  # I: o1->f1, II: f1->f2, III: f2->o2
    loc: Location
    frame_locs: dict[str, Location] = field(compare=False, default_factory=dict)


@dataclass(frozen=True)
class Output:
    name: str
    expr: Expr
    loc: Location
    joint: str | None = None  # set for outputs expanded from the "q" group: y_si = q_i


PROFILE_KINDS = ("constant", "ramp", "sine", "table")


@dataclass(frozen=True)
class Profile:
    """A desired value over time, evaluated in C each cycle with its time derivative:
    constant (v), ramp (v0 + rate t), sine (offset + amplitude sin(2 pi f t + phase)), or a
    piecewise-linear table of (t, v) held at its ends."""

    kind: str
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    table: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Constraint:
    """A constraint on one output row. ``kind`` is "equal", "inequality" or "rate"."""

    output: str
    kind: str
    target: float | str | Profile | None  # equal: number, "nominal" or profile; rate: ydot_d
    lower: float | None
    upper: float | None
    gain: float
    weight: float
    level: int
    loc: Location
    band: float = 0.02  # hysteresis of an inequality row (pinv solver), in output units
    max_rate: float | None = None  # bound on the feedback term K (y_d - y), output units per s
    # the acceleration scheme's gains (1/s^2, 1/s): kp (y_d - y) + kd (ydot_d - ydot); None:
    # from kp, kd, or a bandwidth and damping ratio as written, else kp = gain^2, kd = 2 gain
    # (critically damped at the velocity scheme's bandwidth)
    kp: float | None = None
    kd: float | None = None


@dataclass(frozen=True)
class ControlSpec:
    """Controller settings; all of them can be changed at run time too."""

    joint_weights: tuple[float, ...] | None = None  # W_q diagonal, in q's order
    damping: float = 0.05  # lambda_max of the damped least squares
    sigma_threshold: float = 0.02  # singular values below this are damped
    limit_gain: float = 5.0  # 1/s: joint position limits as qdot bounds K (q_lim - q)
    velocity_scale: float = 1.0  # fraction of the URDF velocity limits used
    qp_regularization: float = 1e-6  # W_q-weighted Tikhonov term of each QP level
    qp_eps: float = 1e-5  # OSQP absolute and relative tolerance
    qp_max_iter: int = 1000
    safe_command: str = "zero"  # on a failed cycle: "zero" or "last" (last good command)
    # "velocity": qdot commands; "acceleration": qdd solved from the task at acceleration level
    # and the torque tau = M(q) qdd + h(q, qdot) commanded
    scheme: str = "velocity"
    acceleration_limit: float = 10.0  # rad/s^2 (m/s^2), every joint (acceleration scheme)
    torque_scale: float = 1.0  # fraction of the URDF effort limits used (acceleration scheme)
    # the acceleration scheme's default bandwidth (rad/s) of every row without kp, kd or a
    # bandwidth of its own: kp = w^2, kd = 2 w; None: each row's velocity gain
    bandwidth: float | None = None
    rotor_inertia: float = 0.0  # kg m^2 at every joint, added to M's diagonal (reflected rotors)


@dataclass(frozen=True)
class Measurement:
    name: str
    expr: Expr
    sigma: float
    loc: Location
    gate: float = 3.5  # Mahalanobis gate in standard deviations of the innovation
    # cycles this measurement may stay gated before it is a candidate for re-acquisition;
    # None: the task's estimation.regain_after
    regain_after: int | None = None


@dataclass(frozen=True)
class TaskSpec:
    name: str
    file: Path
    robots: tuple[Robot, ...]
    constants: dict[str, float]
    frames: tuple[Frame, ...]
    uncertainty: tuple[UncertaintyGroup, ...]
    loops: tuple[Loop, ...]
    outputs: tuple[Output, ...]
    constraints: tuple[Constraint, ...]
    measurements: tuple[Measurement, ...]
    sources: tuple[Path, ...]
    control: ControlSpec = ControlSpec()
    # cycles a measurement may stay gated before it is taken again: a gate rejects outliers,
    # but a persistent innovation means the world moved (the closest person switched, the
    # probe came back onto a contour that turned away); 0 gates for ever
    estimation_regain: int = 25  # the files the task depends on (spec, URDFs), for hashing
    package_path: tuple[Path, ...] = ()  # where package:// URIs (URDFs, meshes) resolve

    @property
    def uncertainty_coords(self) -> list[str]:
        return [c for g in self.uncertainty for c in g.coords]
