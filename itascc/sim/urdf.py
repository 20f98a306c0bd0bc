"""A URDF made fit for MuJoCo's importer, from the file the compiler read.

MuJoCo reads STL, OBJ and MSH meshes but not COLLADA (``.dae``, which URDF visual meshes
often are), knows no ``package://`` URIs and, by default, strips mesh paths and fuses links
joined by fixed joints (the task's frames sit on such links: ``tool0``, a TCP). So:

- ``package://NAME/...`` resolves on the spec's package path, relative names against the
  URDF's folder; every mesh gets an absolute path (``strippath="false"``);
- a visual mesh MuJoCo cannot read is replaced by the same link's collision mesh when that
  one is readable, else dropped; an unreadable collision mesh is dropped (logged);
- a link left with no geometry gets primitive geometry: a cylinder from its origin to each
  child joint (visual only), so every robot is seen in renders; one with no ``<inertial>``
  a small mass (MuJoCo refuses massless moving bodies; the arms are gravity compensated);
- ``fusestatic="false"``: every URDF link stays a MuJoCo body of its own name.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from itascc.spec.parse import resolve_package

log = logging.getLogger(__name__)

READABLE = (".stl", ".obj", ".msh")
PRIMITIVE_RADIUS = 0.03  # m, of the capsules drawn for links without geometry
MISSING_MASS = 0.01  # kg and kg m^2, for links without <inertial> (gravity compensated)
MISSING_INERTIA = 1e-5


def _mesh_file(name: str, base: Path, search: tuple[Path, ...]) -> Path | None:
    if name.startswith("package://"):
        return resolve_package(name, search)
    if name.startswith("file://"):
        name = name[len("file://"):]
    p = (base / name).resolve()
    return p if p.exists() else None


def _resolve_meshes(link: ET.Element, base: Path, search: tuple[Path, ...]) -> None:
    collision_mesh = None
    for col in list(link.findall("collision")):
        mesh = col.find("geometry/mesh")
        if mesh is None:
            continue
        f = _mesh_file(mesh.get("filename", ""), base, search)
        if f is None or f.suffix.lower() not in READABLE:
            log.info("link %s: collision mesh %s dropped (not found or not readable by "
                     "MuJoCo)", link.get("name"), mesh.get("filename"))
            link.remove(col)
            continue
        mesh.set("filename", str(f))
        collision_mesh = collision_mesh or (col, mesh)
    for vis in list(link.findall("visual")):
        mesh = vis.find("geometry/mesh")
        if mesh is None:
            continue
        f = _mesh_file(mesh.get("filename", ""), base, search)
        if f is not None and f.suffix.lower() in READABLE:
            mesh.set("filename", str(f))
            continue
        if collision_mesh is not None:  # the collision mesh, at the collision's origin
            col, cmesh = collision_mesh
            for child in list(vis):
                if child.tag in ("origin", "geometry"):
                    vis.remove(child)
            origin = col.find("origin")
            if origin is not None:
                vis.append(ET.fromstring(ET.tostring(origin)))
            geom = ET.SubElement(vis, "geometry")
            ET.SubElement(geom, "mesh", {k: v for k, v in cmesh.attrib.items()})
        else:
            log.info("link %s: visual mesh %s dropped", link.get("name"), mesh.get("filename"))
            link.remove(vis)


def _primitive(link: ET.Element, children: list[np.ndarray]) -> None:
    """Capsules from the link's origin to its child joints' origins (a sphere if none)."""
    ends = [c for c in children if np.linalg.norm(c) > 1e-3] or [np.zeros(3)]
    for p in ends:
        vis = ET.SubElement(link, "visual")
        length = float(np.linalg.norm(p))
        if length < 1e-3:
            geom = ET.SubElement(vis, "geometry")
            ET.SubElement(geom, "sphere", {"radius": f"{PRIMITIVE_RADIUS}"})
            continue
        # a cylinder along z, turned onto p (URDF has no capsule)
        z = p / length
        axis = np.cross([0.0, 0.0, 1.0], z)
        s, c = np.linalg.norm(axis), float(z[2])
        rpy = (0.0, 0.0, 0.0)
        if s > 1e-9:
            pitch = np.arctan2(s, c)
            yaw = np.arctan2(z[1], z[0])
            rpy = (0.0, float(pitch), float(yaw))
        mid = p / 2
        ET.SubElement(vis, "origin", {"xyz": " ".join(f"{v:.6g}" for v in mid),
                                      "rpy": " ".join(f"{v:.6g}" for v in rpy)})
        geom = ET.SubElement(vis, "geometry")
        ET.SubElement(geom, "cylinder", {"radius": f"{PRIMITIVE_RADIUS}",
                                         "length": f"{length:.6g}"})


def mujoco_urdf(urdf: Path, search: tuple[Path, ...] = ()) -> str:
    """The URDF's XML, rewritten for MuJoCo's importer (see the module's docstring)."""
    urdf = Path(urdf)
    root = ET.parse(urdf).getroot()
    base = urdf.parent
    children: dict[str, list[np.ndarray]] = {}
    for j in root.findall("joint"):
        parent = j.find("parent")
        origin = j.find("origin")
        xyz = np.zeros(3)
        if origin is not None and origin.get("xyz"):
            xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        if parent is not None:
            children.setdefault(parent.get("link", ""), []).append(xyz)
    for link in root.findall("link"):
        _resolve_meshes(link, base, search)
        if link.find("visual") is None and link.find("collision") is None:
            _primitive(link, children.get(link.get("name", ""), []))
        if link.find("inertial") is None:  # MuJoCo needs mass on a moving body
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", {"value": f"{MISSING_MASS}"})
            i = f"{MISSING_INERTIA}"
            ET.SubElement(inertial, "inertia", {"ixx": i, "iyy": i, "izz": i, "ixy": "0",
                                                "ixz": "0", "iyz": "0"})
    for old in root.findall("mujoco"):
        root.remove(old)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"strippath": "false", "fusestatic": "false",
                                   "discardvisual": "false", "balanceinertia": "true"})
    return ET.tostring(root, encoding="unicode")
