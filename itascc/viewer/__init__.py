"""``itascc view``: the task in 3D on one self-contained HTML page (no network, no CDN).

The page gets the task as data (``scene``) and evaluates its kinematics itself, with the
compiler's numbers:

- each robot as Pinocchio's model of the URDF the compiler read: per joint its parent, its
  placement ``M_i`` (``model.jointPlacements``) and its motion (axis, revolute or
  prismatic); per link its parent joint and placement. The page composes
  ``T_base_link(q) = prod_i [M_i exp(axis_i q_i)] M_frame`` as ``itascc.kinematics`` does;
- each frame of the spec as its parent, its constant offset and its chain of motions, the
  motions' amounts as expression trees (the spec's own ASTs) over the uncertainty
  coordinates and constants;
- each loop's three sub-motions likewise, closed by Gauss-Newton in the page (the same
  residual as ``itascc.se3.closure_residual``) from the compiler's closed ``chi_f`` at the
  nominal configuration;
- the robots' geometry from the URDFs (boxes, cylinders, spheres; STL and OBJ meshes
  embedded; a COLLADA visual replaced by the link's collision mesh as ``itascc.sim.urdf``
  does), the ``check`` report and the constraints.

three.js (vendored: ``three.bundle.min.js``, MIT licence in ``THREE_LICENSE``) draws it; the
page inlines it and the viewer's own script (``viewer.js``). With ``--log`` the page replays
a simulation log: its q and chi_u columns, the true contact trail and the persons.
"""

from __future__ import annotations

import base64
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from itascc.errors import ItasccError
from itascc.spec import expr as ex
from itascc.spec.schema import Motion, TaskSpec

HERE = Path(__file__).resolve().parent
MESH_FORMATS = (".stl", ".obj")
MAX_MESH_BYTES = 20_000_000  # all meshes of a page together
MAX_LOG_FRAMES = 1500


def ast_json(node: ex.Node) -> list[Any]:
    """An expression tree as nested lists the page evaluates: ["n", 1.5], ["v", "x_p"],
    ["c", "sin", [args]], ["u", arg], ["b", "+", lhs, rhs]."""
    if isinstance(node, ex.Num):
        return ["n", node.value]
    if isinstance(node, ex.Name):
        if node.name in ex.BUILTIN_CONSTANTS:
            return ["n", ex.BUILTIN_CONSTANTS[node.name]]
        return ["v", node.name]
    if isinstance(node, ex.Call):
        return ["c", node.fn, [ast_json(a) for a in node.args]]
    if isinstance(node, ex.Unary):
        return ["u", ast_json(node.arg)]
    return ["b", "^" if node.op in ("^", "**") else node.op, ast_json(node.lhs),
            ast_json(node.rhs)]


def _motions(motions: tuple[Motion, ...]) -> list[Any]:
    out = []
    for mo in motions:
        item: dict[str, Any] = {"kind": mo.kind, "amount": ast_json(mo.amount.ast),
                                "text": mo.amount.text}
        if mo.kind == "contour":
            item["start"] = list(mo.contour_start or (0.0, 0.0, 0.0))
        out.append(item)
    return out


def _mat(T: np.ndarray) -> list[float]:
    """Row-major 4x4."""
    return [float(v) for v in np.asarray(T, dtype=float).reshape(4, 4).ravel()]


def _floats(text: str | None, n: int, default: float = 0.0) -> list[float]:
    if not text:
        return [default] * n
    vals = [float(v) for v in text.split()]
    return vals if len(vals) == n else [default] * n


def _origin(el: ET.Element | None) -> list[float]:
    from itascc.se3 import pose_matrix

    o = el.find("origin") if el is not None else None
    xyz = _floats(o.get("xyz") if o is not None else None, 3)
    rpy = _floats(o.get("rpy") if o is not None else None, 3)
    return _mat(pose_matrix(tuple(xyz), tuple(rpy)))  # type: ignore[arg-type]


class _Meshes:
    def __init__(self, search: tuple[Path, ...]) -> None:
        self.search = search
        self.files: dict[str, int] = {}
        self.data: list[dict[str, str]] = []
        self.size = 0

    def add(self, name: str, base: Path) -> int | None:
        from itascc.sim.urdf import _mesh_file

        f = _mesh_file(name, base, self.search)
        if f is None or f.suffix.lower() not in MESH_FORMATS:
            return None
        key = str(f)
        if key not in self.files:
            raw = f.read_bytes()
            if self.size + len(raw) > MAX_MESH_BYTES:
                return None
            self.size += len(raw)
            self.files[key] = len(self.data)
            self.data.append({"format": f.suffix.lower()[1:], "name": f.name,
                              "b64": base64.b64encode(raw).decode()})
        return self.files[key]


def _geometry(g: ET.Element | None, base: Path, meshes: _Meshes) -> dict[str, Any] | None:
    if g is None:
        return None
    for child in g:
        if child.tag == "box":
            return {"type": "box", "size": _floats(child.get("size"), 3, 0.01)}
        if child.tag == "cylinder":
            return {"type": "cylinder", "radius": float(child.get("radius", 0.01)),
                    "length": float(child.get("length", 0.01))}
        if child.tag == "sphere":
            return {"type": "sphere", "radius": float(child.get("radius", 0.01))}
        if child.tag == "mesh":
            idx = meshes.add(child.get("filename", ""), base)
            if idx is None:
                return None
            return {"type": "mesh", "mesh": idx, "scale": _floats(child.get("scale"), 3, 1.0)}
    return None


def _visuals(urdf: Path, meshes: _Meshes) -> dict[str, list[dict[str, Any]]]:
    """Per link, its visuals: pose in the link, geometry, colour. A visual mesh the page cannot
    read (COLLADA) is replaced by the link's first readable collision geometry."""
    root = ET.parse(urdf).getroot()
    colours = {}
    for mat in root.findall("material"):
        c = mat.find("color")
        if c is not None and mat.get("name"):
            colours[mat.get("name")] = _floats(c.get("rgba"), 4, 0.7)
    out: dict[str, list[dict[str, Any]]] = {}
    for link in root.findall("link"):
        items = []
        fallback = None
        for col in link.findall("collision"):
            geom = _geometry(col.find("geometry"), urdf.parent, meshes)
            if geom is not None:
                fallback = {"T": _origin(col), "geom": geom}
                break
        for vis in link.findall("visual"):
            geom = _geometry(vis.find("geometry"), urdf.parent, meshes)
            item = {"T": _origin(vis), "geom": geom} if geom is not None else fallback
            if item is None:
                continue
            rgba = None
            mat = vis.find("material")
            if mat is not None:
                c = mat.find("color")
                rgba = _floats(c.get("rgba"), 4, 0.7) if c is not None else \
                    colours.get(mat.get("name", ""))
            items.append({**item, "rgba": rgba})
        if not items and fallback is not None:
            items.append({**fallback, "rgba": None})
        out[link.get("name", "")] = items
    return out


_JOINT_KINDS = {"JointModelRX": ("r", (1, 0, 0)), "JointModelRY": ("r", (0, 1, 0)),
                "JointModelRZ": ("r", (0, 0, 1)), "JointModelRUBX": ("r", (1, 0, 0)),
                "JointModelRUBY": ("r", (0, 1, 0)), "JointModelRUBZ": ("r", (0, 0, 1)),
                "JointModelPX": ("p", (1, 0, 0)), "JointModelPY": ("p", (0, 1, 0)),
                "JointModelPZ": ("p", (0, 0, 1))}


def _robot(rk: Any, spec_robot: Any, q_offset: int, meshes: _Meshes) -> dict[str, Any]:
    import pinocchio as pin

    from itascc.se3 import pose_matrix

    m = rk.model
    joints = []
    for jid in range(1, m.njoints):
        jm = m.joints[jid]
        kind = jm.shortname()
        name = m.names[jid]
        if kind in _JOINT_KINDS:
            typ, axis = _JOINT_KINDS[kind]
        elif kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            typ = "r" if "Revolute" in kind else "p"
            a = np.asarray(jm.extract().axis, dtype=float)
            axis = tuple(float(v) for v in a / np.linalg.norm(a))
        else:  # not a joint the compiler supports: drawn at its placement
            typ, axis = "fixed", (0.0, 0.0, 1.0)
        qi = q_offset + rk.joints.index(name) if name in rk.joints else -1
        joints.append({"name": name, "parent": int(m.parents[jid]) - 1,
                       "M": _mat(m.jointPlacements[jid].homogeneous), "type": typ,
                       "axis": list(axis), "qi": qi})
    vis = _visuals(Path(rk.urdf), meshes)
    links = []
    for f in m.frames:
        if f.type != pin.FrameType.BODY:
            continue
        links.append({"name": f.name, "joint": int(f.parentJoint) - 1,
                      "M": _mat(f.placement.homogeneous), "visuals": vis.get(f.name, [])})
    return {"name": rk.name, "urdf": Path(rk.urdf).name,
            "base": _mat(pose_matrix(spec_robot.base.xyz, spec_robot.base.rpy)),
            "joints": joints, "links": links}


def _constraint_rows(spec: TaskSpec) -> list[dict[str, Any]]:
    from itascc.graph import _constraint_text

    outs = {o.name: o for o in spec.outputs}
    rows = []
    for c in spec.constraints:
        o = outs[c.output]
        rows.append({"output": c.output, "expr": o.expr.text, "kind": c.kind,
                     "target": _constraint_text(c).rsplit(", level", 1)[0], "level": c.level,
                     "gain": c.gain, "weight": c.weight})
    return rows


def _shown(p: Path) -> str:
    """A path as the page shows it: relative to the working folder where it is below it."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return p.name


def scene(spec_path: str | Path) -> dict[str, Any]:
    """The task as the page's data (see the module's docstring)."""
    from itascc.check import format_report, report
    from itascc.compiler import analyse
    from itascc.graph import LOOP_COLOURS
    from itascc.se3 import pose_matrix

    lowered = analyse(spec_path, strict=False)
    model = lowered.model
    spec = model.spec
    meshes = _Meshes(spec.package_path)
    robots, off = [], 0
    for rk, r in zip(model.robots, spec.robots):
        robots.append(_robot(rk, r, off, meshes))
        off += len(r.joints or ())
    rep = report(lowered)
    frames = [{"name": f.name, "parent": f.parent,
               "T": _mat(pose_matrix(f.offset.xyz, f.offset.rpy)),
               "motions": _motions(f.motions)} for f in spec.frames]
    loops = []
    for i, lp in enumerate(spec.loops):
        loops.append({"name": lp.name, "colour": LOOP_COLOURS[i % len(LOOP_COLOURS)],
                      "o1": lp.o1, "o2": lp.o2, "f1": lp.f1, "f2": lp.f2,
                      "features": [model.f_names.index(n) for n, _ in lp.features],
                      "sub": [{"motions": _motions(s.motions), "inverse": s.inverse}
                              for s in lp.sub]})
    limits = [[lim.lower, lim.upper] for lim in model.limits]
    u_sigma = [s for g in spec.uncertainty for s in g.sigma0]
    used_links = sorted({f.parent for f in spec.frames if "/" in f.parent})
    return {
        "task": spec.name, "file": _shown(Path(spec.file)),
        "robots": robots, "meshes": meshes.data, "frames": frames, "loops": loops,
        "links_used": used_links,
        "q_names": model.q_names, "q_nominal": model.q_nominal.tolist(),
        "q_limits": [[lo if math.isfinite(lo) else -math.pi, hi if math.isfinite(hi) else math.pi]
                     for lo, hi in limits],
        "u_names": model.u_names, "u0": model.chi_u0.tolist(), "u_sigma": u_sigma,
        "f_names": model.f_names, "chi_f0": lowered.chi_f_nominal.tolist(),
        "constants": dict(spec.constants),
        "outputs": [{"name": o.name, "expr": o.expr.text} for o in spec.outputs
                    if o.joint is None],
        "measurements": [{"name": z.name, "expr": z.expr.text, "sigma": z.sigma}
                         for z in spec.measurements],
        "report": rep, "report_text": format_report(rep),
        "constraints": _constraint_rows(spec),
    }


def read_log(path: str | Path, data: dict[str, Any]) -> dict[str, Any]:
    """The columns of a simulation log that the page replays: t, the task's q (columns named
    by the task's joints), chi_u (``chi_u.<name>``, the estimates), the true contact trail
    (``true.contact_x/y``, in the plate's frame) and the persons (``true.<name>.x/y``);
    at most MAX_LOG_FRAMES rows, evenly spaced."""
    path = Path(path)
    try:
        with path.open() as fh:
            header = fh.readline().strip().split(",")
        table = np.loadtxt(path, delimiter=",", skiprows=1, comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise ItasccError(f"{path}: not a log.csv of itascc simulate: {e}") from None
    col = {name: i for i, name in enumerate(header)}
    missing = [n for n in ["t", *data["q_names"]] if n not in col]
    if missing:
        raise ItasccError(f"{path}: the log has no column {missing[0]} (the task's joints "
                          f"are {', '.join(data['q_names'])}): a log of another task?",
                          value=missing[0])
    if table.shape[1] != len(header) or not len(table):
        raise ItasccError(f"{path}: {table.shape[1]} columns under {len(header)} names")
    step = max(1, math.ceil(len(table) / MAX_LOG_FRAMES))
    rows = table[::step]

    def cols(names: list[str]) -> list[list[float]]:
        return np.round(rows[:, [col[n] for n in names]], 9).tolist()

    out: dict[str, Any] = {"file": path.name, "t": np.round(rows[:, col["t"]], 6).tolist(),
                           "q": cols(data["q_names"])}
    u = [f"chi_u.{n}" for n in data["u_names"]]
    if data["u_names"] and all(n in col for n in u):
        out["chi_u"] = cols(u)
    if "true.contact_x" in col and "true.contact_y" in col:
        out["contact"] = cols(["true.contact_x", "true.contact_y"])
        contour = [lp for lp in data["loops"]
                   if any(m["kind"] == "contour" for m in lp["sub"][0]["motions"])]
        out["contact_frame"] = contour[0]["o1"] if contour else None
    persons = {}
    for name in header:
        if name.startswith("true.") and name.endswith(".x") and name != "true.contact_x":
            who = name[5:-2]
            if f"true.{who}.y" in col and "." not in who:
                persons[who] = cols([name, f"true.{who}.y"])
    out["persons"] = persons
    return out


def page(data: dict[str, Any]) -> str:
    """The HTML page: the template with three.js, the viewer's script and the data inlined."""
    def inline(text: str) -> str:  # nothing in a script may close the script element
        return text.replace("</script", "<\\/script")

    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    parts = {"/*THREE*/": inline((HERE / "three.bundle.min.js").read_text()),
             "/*VIEWER*/": inline((HERE / "viewer.js").read_text()), "/*DATA*/": blob,
             "<!--TITLE-->": f"itascc {data['task']}"}
    template = (HERE / "page.html").read_text()
    pieces = re.split("(" + "|".join(re.escape(k) for k in parts) + ")", template)
    return "".join(parts.get(p, p) for p in pieces)


def write_view(spec_path: str | Path, out: str | Path | None = None, *,
               log: str | Path | None = None) -> Path:
    data = scene(spec_path)
    if log is not None:
        data["log"] = read_log(log, data)
    path = Path(out) if out else Path(f"{data['task']}.html")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page(data))
    return path
