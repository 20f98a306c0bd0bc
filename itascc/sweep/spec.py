"""Sweep files beside a task spec (``<task>.sweeps.yaml``): Monte Carlo validation of a task
over randomized plants of the paper's cell, read with the spec's located YAML (every error at
its file:line:column, with the valid choices).

```yaml
sweeps:
  NAME:
    base: experiment1_segment   # a scenario of <task>.scenarios.yaml (the paper's cell)
    samples: 120
    seed: 7
    duration: 25.0              # optional: the base scenario's otherwise
    plant:
      contour: {sides: 4, edge: DIST, radius: DIST}     # a random rounded polygon
      mount_stiffness: DIST     # N/m (the model's K stays the spec's)
      friction: DIST
      front_plane: {offset: DIST, tilt_x: DIST, tilt_y: DIST}   # m, rad, rad
    noise: {force_N: DIST, force_bias_N: DIST, angle_rad: DIST, angle_bias_rad: DIST,
            laser_m: DIST, laser_bias_m: DIST, person_m: DIST, scanner_m: DIST}
    persons:                    # the base scenario's persons, by name
      walker: {speed: DIST, delay: DIST, dx: DIST, dy: DIST}
    faults:                     # added to the base scenario's, each field a DIST or a number
      - {kind: ft_spike, at: [DIST, ...], duration: DIST, magnitude: DIST}
    criteria:                   # a metric of summary.json, with max and/or min
      force_rms_error_N: {max: 2.0}
```

A DIST is a number (fixed) or one of ``{uniform: [lo, hi]}``, ``{loguniform: [lo, hi]}``,
``{normal: [mean, sd]}`` (optionally ``clip: [lo, hi]``), ``{choice: [a, b, ...]}``,
``{integers: [lo, hi]}`` (both included).

Sample ``i`` draws from ``numpy.random.default_rng([seed, i])`` in the file's order: a sample
does not depend on how many there are, so a sweep can be extended.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from itascc.errors import SpecError
from itascc.sim.paper.faults import _PARAMS as FAULT_PARAMS
from itascc.sim.paper.faults import FAULT_KINDS
from itascc.spec.yamlsrc import YMap, YNode, YScalar, load_yaml

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice", "integers")
PLANT_KEYS = ("contour", "mount_stiffness", "friction", "front_plane")
FRONT_PLANE_KEYS = ("offset", "tilt_x", "tilt_y")
CONTOUR_KEYS = ("sides", "edge", "radius")
NOISE_KEYS = ("force_N", "force_bias_N", "angle_rad", "angle_bias_rad", "laser_m",
              "laser_bias_m", "person_m", "scanner_m")
PERSON_KEYS = ("speed", "delay", "dx", "dy")
SWEEP_KEYS = ("description", "base", "samples", "seed", "duration", "plant", "noise",
              "persons", "faults", "criteria")
# the figures of a run (``itascc.sim.paper.metrics.summarize``) a criterion may bound, and
# that the results table holds; run-time figures (real-time factor, ms a frame) are not
# reproducible and stay in each sample's summary.json
METRICS = ("force_rms_error_N", "contact_lost_s", "contact_bounces", "y3_rms_error_mm",
           "y4_rms_deg", "tangential_speed_rms_error_mps", "contour_rms_error_m",
           "min_person_distance_m", "person_distance_violation_s", "image_centering_rms_m",
           "closest_person_rms_error_m", "closest_person_rms_error_tie_m",
           "vision_tangent_rms_error_deg", "vision_curvature_rms_error_per_m",
           "vision_lost_fraction", "max_qdot_over_limit", "all_commands_finite",
           "arc_length_m", "cycles_skipped", "faults_unrecovered")
MIN_STRAIGHT_M = 0.01  # each edge keeps at least this much straight between its arcs
CONTOUR_START = (0.0, -0.10)  # the task's contour start: the middle of edge 0, heading -x


@dataclass(frozen=True)
class Dist:
    """A distribution of one parameter (``kind`` None: the fixed value ``args[0]``)."""

    kind: str | None
    args: tuple[Any, ...]
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        a = self.args
        if self.kind is None:
            return a[0]
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(np.exp(rng.uniform(np.log(a[0]), np.log(a[1]))))
        if self.kind == "normal":
            x = float(rng.normal(a[0], a[1]))
            return x if self.clip is None else float(np.clip(x, *self.clip))
        if self.kind == "integers":
            return int(rng.integers(a[0], a[1], endpoint=True))
        return a[int(rng.integers(len(a)))]  # choice


@dataclass(frozen=True)
class Criterion:
    metric: str
    max: float | None = None
    min: float | None = None

    def passes(self, value: Any) -> bool:
        if value is None or (isinstance(value, float) and not np.isfinite(value)):
            return False
        v = float(value)
        return (self.max is None or v <= self.max) and (self.min is None or v >= self.min)

    def describe(self) -> str:
        parts = ([f"<= {self.max:g}"] if self.max is not None else []) + \
            ([f">= {self.min:g}"] if self.min is not None else [])
        return " and ".join(parts)

    def margin(self, value: Any) -> float:
        """How far past its bound a value is, in units of the bound (> 0: fails)."""
        if value is None or not np.isfinite(float(value)):
            return np.inf
        v = float(value)
        m = -np.inf
        if self.max is not None:
            m = max(m, (v - self.max) / max(abs(self.max), 1e-9))
        if self.min is not None:
            m = max(m, (self.min - v) / max(abs(self.min), 1e-9))
        return float(m)


@dataclass(frozen=True)
class FaultDraw:
    kind: str
    at: tuple[Dist, ...]
    duration: Dist
    params: dict[str, Dist]


@dataclass(frozen=True)
class Sweep:
    name: str
    file: Path
    description: str
    base: str
    samples: int
    seed: int
    duration: float | None
    # parameter name -> distribution, in the file's order (the table's columns)
    dists: dict[str, Dist] = field(default_factory=dict)
    faults: tuple[FaultDraw, ...] = ()
    criteria: tuple[Criterion, ...] = ()

    def draw(self, i: int) -> dict[str, Any]:
        """Sample i: {"params": flat name -> value (the table's columns), "faults": [...]}."""
        rng = np.random.default_rng([self.seed, i])
        params: dict[str, Any] = {"seed": int(rng.integers(0, 2 ** 31 - 1))}
        contour = {k: self.dists.get(f"contour.{k}") for k in CONTOUR_KEYS}
        for name, d in self.dists.items():
            if name.startswith("contour."):
                continue
            params[name] = d.draw(rng)
        if any(contour.values()):
            params.update(draw_polygon(rng, contour))
        faults = []
        for k, f in enumerate(self.faults):
            at = sorted(float(d.draw(rng)) for d in f.at)
            duration = float(f.duration.draw(rng))
            extra = {p: d.draw(rng) for p, d in f.params.items()}
            for j, a in enumerate(at):
                params[f"faults.{k}.{f.kind}.at.{j}"] = a
            params[f"faults.{k}.{f.kind}.duration"] = duration
            for p, v in extra.items():
                if isinstance(v, (list, tuple)):
                    for j, x in enumerate(v):
                        params[f"faults.{k}.{f.kind}.{p}.{j}"] = x
                else:
                    params[f"faults.{k}.{f.kind}.{p}"] = v
            faults.append({"kind": f.kind, "at": at, "duration": duration, "params": extra})
        return {"params": params, "faults": faults}


def draw_polygon(rng: np.random.Generator, dists: dict[str, Dist | None]) -> dict[str, Any]:
    """A random convex rounded polygon: ``sides`` edges whose directions turn by 2 pi / sides
    at each corner, edge 0 horizontal through the task's contour start; the lengths of all
    edges but the last two drawn from ``edge``, the last two closing the polygon; each corner's
    radius from ``radius``. Redrawn (up to 200 times) until every edge keeps MIN_STRAIGHT_M of
    straight between its arcs. Returns the flat parameters (every edge and radius, and the
    derived perimeter and smallest radius)."""
    sides_d = dists.get("sides") or Dist(None, (4,))
    edge_d = dists.get("edge") or Dist(None, (0.30,))
    radius_d = dists.get("radius") or Dist(None, (0.05,))
    n = int(sides_d.draw(rng))
    turn = 2 * np.pi / n
    heads = np.pi - turn * np.arange(n)  # edge k's heading
    dirs = np.c_[np.cos(heads), np.sin(heads)]
    for _ in range(200):
        lengths = np.zeros(n)
        lengths[:n - 2] = [float(edge_d.draw(rng)) for _ in range(n - 2)]
        radii = np.array([float(radius_d.draw(rng)) for _ in range(n)])
        # close: l_{n-2} d_{n-2} + l_{n-1} d_{n-1} = -sum of the others
        rhs = -(lengths[:n - 2, None] * dirs[:n - 2]).sum(axis=0)
        lengths[n - 2:] = np.linalg.solve(dirs[n - 2:].T, rhs)
        tang = radii * np.tan(turn / 2)
        straight = lengths - tang - np.roll(tang, 1)
        if np.all(radii > 0) and np.all(straight >= MIN_STRAIGHT_M):
            break
    else:
        raise SpecError(f"no {n}-sided rounded polygon of these edges and radii closes with "
                        f"{MIN_STRAIGHT_M} m straight on each edge in 200 draws")
    out: dict[str, Any] = {"contour.sides": n}
    out.update({f"contour.edge.{k}": float(x) for k, x in enumerate(lengths)})
    out.update({f"contour.radius.{k}": float(x) for k, x in enumerate(radii)})
    poly = polygon_of(out)
    out["contour.perimeter"] = float(poly.perimeter)
    out["contour.min_radius"] = float(radii.min())
    return out


def polygon_of(params: dict[str, Any]):
    """The RoundedPolygon of a sample's flat contour parameters."""
    from itascc.sim.paper.contour import RoundedPolygon

    n = int(params["contour.sides"])
    lengths = np.array([params[f"contour.edge.{k}"] for k in range(n)])
    radii = tuple(float(params[f"contour.radius.{k}"]) for k in range(n))
    heads = np.pi - 2 * np.pi / n * np.arange(n)
    dirs = np.c_[np.cos(heads), np.sin(heads)]
    # vertex k ends edge k (edge 0 ends at its start plus half its length, the start being
    # the middle of edge 0)
    verts = [np.array(CONTOUR_START) + 0.5 * lengths[0] * dirs[0]]
    for k in range(1, n):
        verts.append(verts[-1] + lengths[k] * dirs[k])
    return RoundedPolygon(tuple(tuple(map(float, v)) for v in verts), radii)


def sweep_file(spec_path: Path) -> Path:
    spec_path = Path(spec_path)
    return spec_path.with_name(spec_path.stem + ".sweeps.yaml")


def load_sweep(spec_path: Path, name: str, file: Path | None = None) -> Sweep:
    """Sweep ``name`` of the sweep file beside the spec (or ``file``), checked against the
    base scenario (its persons) and the known metrics."""
    from itascc.sim.paper.scenario import load_scenario

    path = Path(file) if file else sweep_file(spec_path)
    if not path.exists():
        raise SpecError(f"no sweeps for {spec_path}: expected {path}", value=str(path))
    root = load_yaml(path).as_map()
    root.check_keys(("sweeps",), required=("sweeps",))
    table = root.req("sweeps").as_map()
    if name not in table:
        raise table.error(f"unknown sweep '{name}'", value=name, choices=table.keys())
    node = table.req(name).as_map()
    node.check_keys(SWEEP_KEYS, required=("base", "samples", "seed"))
    base_node = node.req("base")
    base = base_node.as_str()
    try:
        scenario = load_scenario(Path(spec_path), base)
    except SpecError as e:
        raise base_node.error(f"base: {e.message}", value=base, choices=e.choices) from None
    samples = node.req("samples").as_scalar().as_int_in(1, 10_000_000)
    seed = node.req("seed").as_scalar().as_int_in(0, 2 ** 63 - 1)
    duration = None
    if "duration" in node:
        duration = node.req("duration").as_float()
        if duration <= 0:
            raise node.req("duration").error("duration must be > 0", value=duration)
    dists: dict[str, Dist] = {}
    if "plant" in node:
        plant = node.req("plant").as_map()
        plant.check_keys(PLANT_KEYS)
        for key, v in plant.items():
            if key == "contour":
                cm = v.as_map()
                cm.check_keys(CONTOUR_KEYS)
                for ck, cv in cm.items():
                    lo = {"sides": 3, "edge": 1e-3, "radius": 1e-3}[ck]
                    dists[f"contour.{ck}"] = parse_dist(cv, lo=lo, integer=ck == "sides")
            elif key == "front_plane":
                fm = v.as_map()
                fm.check_keys(FRONT_PLANE_KEYS)
                for fk, fv in fm.items():
                    dists[f"front_plane.{fk}"] = parse_dist(fv)
            else:
                dists[key] = parse_dist(v, lo=0.0)
    if "noise" in node:
        nm = node.req("noise").as_map()
        nm.check_keys(NOISE_KEYS)
        for key, v in nm.items():
            dists[f"noise.{key}"] = parse_dist(v, lo=None if "bias" in key else 0.0)
    if "persons" in node:
        pm = node.req("persons").as_map()
        names = [p.name for p in scenario.persons]
        for pname, v in pm.items():
            if pname not in names:
                raise pm.key_node(pname).error(f"scenario '{base}' has no person '{pname}'",
                                               value=pname, choices=names)
            m = v.as_map()
            m.check_keys(PERSON_KEYS)
            for key, dv in m.items():
                lo = {"speed": 1e-3}.get(key)
                dists[f"persons.{pname}.{key}"] = parse_dist(dv, lo=lo)
    faults = tuple(_parse_fault(item) for item in node.req("faults").as_seq()) \
        if "faults" in node else ()
    criteria = []
    if "criteria" in node:
        cm = node.req("criteria").as_map()
        for metric, v in cm.items():
            if metric not in METRICS:
                raise cm.key_node(metric).error(f"unknown metric '{metric}'", value=metric,
                                                choices=METRICS)
            m = v.as_map()
            m.check_keys(("max", "min"))
            if not m.keys():
                raise m.error(f"criterion {metric}: give max and/or min")
            lo = m.req("min").as_float() if "min" in m else None
            hi = m.req("max").as_float() if "max" in m else None
            if lo is not None and hi is not None and lo > hi:
                raise m.error(f"criterion {metric}: min {lo:g} > max {hi:g}")
            criteria.append(Criterion(metric, max=hi, min=lo))
    sw = Sweep(name, path, node.req("description").as_str() if "description" in node else "",
               base, samples, seed, duration, dists, faults, tuple(criteria))
    if any(k.startswith("contour.") for k in dists):
        try:  # an impossible polygon is an error of the file, not of a sample
            draw_polygon(np.random.default_rng(0), {k: dists.get(f"contour.{k}")
                                                    for k in CONTOUR_KEYS})
        except SpecError as e:
            raise node.req("plant").as_map().req("contour").error(e.message) from None
    return sw


def _parse_fault(item: YNode) -> FaultDraw:
    m = item.as_map()
    kind_node = m.req("kind")
    kind = kind_node.as_str()
    if kind not in FAULT_KINDS:
        raise kind_node.error(f"unknown fault kind '{kind}'", value=kind, choices=FAULT_KINDS)
    extra = tuple(FAULT_PARAMS.get(kind, {}))
    m.check_keys(("kind", "at", "duration", *extra), required=("kind", "at"))
    at_node = m.req("at")
    ats = at_node.as_seq() if not isinstance(at_node, (YScalar, YMap)) else [at_node]
    if not len(ats):
        raise at_node.error("at: give one or more fault times (numbers or distributions)")
    at = tuple(parse_dist(a, lo=0.0) for a in ats)
    duration = parse_dist(m.req("duration"), lo=0.0) if "duration" in m else Dist(None, (0.0,))
    params: dict[str, Dist] = {}
    for key in extra:
        if key in m:
            if key == "xy":
                xy = m.req(key).as_seq()
                if len(xy) != 2:
                    raise xy.error("xy: [x, y], each a number or a distribution")
                params[key] = _Pair(parse_dist(xy[0]), parse_dist(xy[1]))
            else:
                params[key] = parse_dist(m.req(key))
    if kind == "person_appears" and "xy" not in params:
        raise m.error("a person_appears fault needs xy: [x, y], where the person stands")
    return FaultDraw(kind, at, duration, params)


@dataclass(frozen=True)
class _Pair(Dist):
    """Two distributions drawn together ([x, y] of a person who appears)."""

    def __init__(self, a: Dist, b: Dist) -> None:
        object.__setattr__(self, "kind", "pair")
        object.__setattr__(self, "args", (a, b))
        object.__setattr__(self, "clip", None)

    def draw(self, rng: np.random.Generator) -> Any:
        return [float(self.args[0].draw(rng)), float(self.args[1].draw(rng))]


def parse_dist(node: YNode, lo: float | None = None, integer: bool = False) -> Dist:
    """A number, or ``{KIND: [args], clip: [lo, hi]}``; ``lo``: the smallest value the
    parameter may take (checked against the distribution's support where it is bounded)."""
    if isinstance(node, YScalar):
        x = node.as_float()
        if integer:
            x = node.as_int()
        _check_lo(node, x, lo)
        return Dist(None, (x,))
    if not isinstance(node, YMap):
        raise node.error(f"{node.path}: expected a number or a distribution "
                         "({KIND: [args]}), got a list", choices=DISTRIBUTIONS)
    kinds = [k for k in node.keys() if k != "clip"]
    if len(kinds) != 1 or kinds[0] not in DISTRIBUTIONS:
        bad = next((k for k in kinds if k not in DISTRIBUTIONS), None)
        where = node.key_node(bad) if bad else node
        raise where.error(f"{node.path}: expected one distribution"
                          + (f", got '{bad}'" if bad else f", got {len(kinds)}"),
                          value=bad, choices=DISTRIBUTIONS)
    kind = kinds[0]
    args_node = node.req(kind)
    if kind == "choice":
        items = args_node.as_seq()
        if not len(items):
            raise items.error(f"{node.path}: choice needs at least one value")
        vals = tuple(it.as_scalar().as_int() if integer else it.as_float() for it in items)
        for it, v in zip(items, vals):
            _check_lo(it, v, lo)
        if "clip" in node:
            raise node.key_node("clip").error(f"{node.path}: clip is for normal only")
        return Dist("choice", vals)
    if integer and kind != "integers":
        raise node.key_node(kind).error(f"{node.path}: a whole number: use integers or "
                                        "choice", value=kind, choices=("integers", "choice"))
    a, b = args_node.as_floats(2)
    where = args_node.as_seq()
    clip = None
    if "clip" in node:
        if kind != "normal":
            raise node.key_node("clip").error(f"{node.path}: clip is for normal only")
        clip = tuple(node.req("clip").as_floats(2))
        if clip[0] > clip[1]:
            raise node.req("clip").error(f"{node.path}: clip [lo, hi] with lo <= hi",
                                         value=list(clip))
    if kind in ("uniform", "loguniform", "integers"):
        if a > b:
            raise where.error(f"{node.path}: {kind} [lo, hi] needs lo <= hi, got [{a:g}, {b:g}]",
                              value=[a, b])
        if kind == "loguniform" and a <= 0:
            raise where[0].error(f"{node.path}: loguniform needs lo > 0, got {a:g}", value=a)
        if kind == "integers":
            a, b = where[0].as_scalar().as_int(), where[1].as_scalar().as_int()
        _check_lo(where[0], a, lo)
    else:  # normal
        if b < 0:
            raise where[1].error(f"{node.path}: normal [mean, sd] needs sd >= 0, got {b:g}",
                                 value=b)
        if lo is not None and (clip is None or clip[0] < lo):
            raise node.error(f"{node.path}: this parameter is at least {lo:g}: a normal "
                             f"needs clip: [lo, hi] with lo >= {lo:g}")
    return Dist(kind, (a, b), clip)


def _check_lo(node: YNode, x: float, lo: float | None) -> None:
    if lo is not None and x < lo:
        raise node.error(f"{node.path}: must be at least {lo:g}, got {x:g}", value=x)
