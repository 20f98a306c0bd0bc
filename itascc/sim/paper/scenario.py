"""Scenarios beside a task spec (``<task>.scenarios.yaml``): the cell (``contour_plate``, the
paper's), duration, solver, person source, constraint weights, and the persons' scripted
paths. Read with the spec's located YAML, so a
bad scenario is reported at its file:line:column too."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from itascc.sim.cell import scenario_table
from itascc.sim.paper.faults import Fault, parse_faults
from itascc.sim.paper.sensors import PERSON_SOURCES
from itascc.spec.yamlsrc import YMap

SOLVERS = ("pinv", "qp")
TRACKER_FILTERS = ("jpdaf", "sjpdaf")
CURVATURE_SOURCES = ("vision", "ground_truth")
CELLS = ("contour_plate",)  # the cells this simulator builds: the paper's


@dataclass(frozen=True)
class Person:
    name: str
    path: np.ndarray  # (k, 3): t, x, y waypoints

    def at(self, t: float) -> np.ndarray:
        p = self.path
        return np.array([np.interp(t, p[:, 0], p[:, 1]), np.interp(t, p[:, 0], p[:, 2])])


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration: float
    solver: str
    person_source: str
    seed: int
    weights: dict[str, float]
    persons: tuple[Person, ...] = field(default_factory=tuple)
    tracker_filter: str = "jpdaf"  # with person_source: tracker
    vision: bool = False  # z3 from camera 2's contour estimator
    # the contour's curvature fed forward (the spec's contour motion must allow it), from
    # the vision estimator, or (labelled so: an upper bound for comparison) the true contour
    curvature_feedforward: bool = False
    curvature_source: str = "vision"
    faults: tuple[Fault, ...] = ()
    cell: str = "contour_plate"
    # the task spec that runs (a variant of the one beside the scenarios, e.g. the
    # acceleration scheme's, which extends it); None: that one
    task_spec: Path | None = None


def load_scenario(spec_path: Path, name: str) -> Scenario:
    table = scenario_table(spec_path)
    if name not in table:
        raise table.error(f"unknown scenario '{name}'", value=name, choices=table.keys())
    return _resolve(table, name, set())


def _resolve(table: YMap, name: str, seen: set[str]) -> Scenario:
    if name in seen:
        raise table.error(f"scenario '{name}' extends itself", value=name)
    node = table.req(name).as_map()
    node.check_keys(("cell", "description", "extends", "duration", "solver", "person_source",
                     "seed", "weights", "persons", "tracker_filter", "vision",
                     "curvature_feedforward", "curvature_source", "faults", "task_spec"))
    base = None
    if "extends" in node:
        parent = node.req("extends").as_str()
        if parent not in table:
            raise node.req("extends").error(f"unknown scenario '{parent}'", value=parent,
                                            choices=table.keys())
        base = _resolve(table, parent, seen | {name})
    kw = {} if base is None else dict(base.__dict__)
    kw["name"] = name
    kw.setdefault("description", "")
    if "description" in node:
        kw["description"] = node.req("description").as_str()
    if "task_spec" in node:
        tn = node.req("task_spec")
        p = (Path(tn.loc.file).parent / tn.as_str()).resolve()
        if not p.is_file():
            raise tn.error(f"task_spec: no spec file {p}", value=tn.as_str())
        kw["task_spec"] = p
    if "duration" in node:
        kw["duration"] = node.req("duration").as_float()
        if kw["duration"] <= 0:
            raise node.req("duration").error("duration must be > 0", value=kw["duration"])
    for key, choices in (("cell", CELLS), ("solver", SOLVERS),
                         ("person_source", PERSON_SOURCES), ("tracker_filter", TRACKER_FILTERS),
                         ("curvature_source", CURVATURE_SOURCES)):
        if key in node:
            v = node.req(key).as_str()
            if v not in choices:
                raise node.req(key).error(f"unknown {key} '{v}'", value=v, choices=choices)
            kw[key] = v
    for key in ("vision", "curvature_feedforward"):
        if key in node:
            kw[key] = node.req(key).as_scalar().as_bool()
    if "faults" in node:
        kw["faults"] = parse_faults(node.req("faults"))
    if "seed" in node:
        kw["seed"] = node.req("seed").as_scalar().as_int()
    if "weights" in node:
        wm = node.req("weights").as_map()
        kw["weights"] = {**kw.get("weights", {}), **{k: v.as_float() for k, v in wm.items()}}
    if "persons" in node:
        persons = []
        for pn in node.req("persons").as_seq():
            pm = pn.as_map()
            pm.check_keys(("name", "path"), required=("name", "path"))
            pts = np.array([item.as_floats(3) for item in pm.req("path").as_seq()])
            if len(pts) == 0 or np.any(np.diff(pts[:, 0]) <= 0):
                raise pm.req("path").error("a path is [[t, x, y], ...] with increasing t")
            persons.append(Person(pm.req("name").as_str(), pts))
        kw["persons"] = tuple(persons)
    missing = [k for k in ("duration", "solver", "person_source", "seed") if k not in kw]
    if missing:
        raise node.error(f"scenario '{name}' does not set {', '.join(missing)}")
    kw.setdefault("weights", {})
    kw.setdefault("persons", ())
    if (kw.get("curvature_feedforward") and kw.get("curvature_source", "vision") == "vision"
            and not kw.get("vision")):
        raise node.error(f"scenario '{name}': curvature_feedforward from the vision estimator "
                         "needs vision: true (or curvature_source: ground_truth)")
    return Scenario(**kw)
