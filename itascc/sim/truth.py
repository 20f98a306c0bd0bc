"""The task's quantities on the true world, from MuJoCo's own kinematics.

The compiler's model gives the loops, outputs and measurements over the link poses L of the
robots (``model.closure_r``, over L, not q). Here L is read from the MuJoCo plant (the bodies
of the URDF links, in their robot's base), the uncertainty coordinates are their true
values, and the loops are closed by Gauss-Newton on that: the feature coordinates, outputs
and measurements of the true world. Nothing of the compiler's forward kinematics is used, so
a disagreement between the compiler's URDF reading and MuJoCo's shows up as an error.

Also the true poses of the task's frames that carry uncertainty coordinates, and of each
loop's true objects: o1 followed by the leading motions of o1 -> f1 that are in uncertainty
coordinates and constants only (the real object frame of De Schutter et al.'s o1 -> o1'), and
o2 likewise from the trailing motions of f2 -> o2. A scenario names them ``LOOP.o1`` and
``LOOP.o2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from itascc import se3
from itascc.model import TaskModel, build_model, chain
from itascc.spec import expr as ex
from itascc.spec.schema import Motion, TaskSpec

WORLD = "world"


@dataclass(frozen=True)
class Anchor:
    """Where a frame of the task is in the plant: the MuJoCo body it is fixed to and its
    constant pose in that body (at the true uncertainty coordinates)."""

    body: str  # "world" or "robot/link"
    T: np.ndarray  # (4, 4)


def body_pose(m: mujoco.MjModel, data: mujoco.MjData, body: str) -> np.ndarray:
    """A MuJoCo body's pose in the world (4 x 4), as the last kinematics left it."""
    b = m.body(body).id
    T = np.eye(4)
    T[:3, :3] = data.xmat[b].reshape(3, 3)
    T[:3, 3] = data.xpos[b]
    return T


def _numeric(T: ca.SX) -> np.ndarray:
    return np.array(ca.evalf(T), dtype=float)


class TruthModel:
    def __init__(self, spec: TaskSpec, model: TaskModel | None = None) -> None:
        self.spec = spec
        self.model = m = model or build_model(spec)
        ne, nf = m.eps.numel(), m.chi_f.numel()
        self._close = ca.Function("close", [m.L, m.chi_f, m.chi_u, m.p],
                                  [m.closure_r, m.closure_J[:, ne:ne + nf]], {"cse": True})
        self._yz = ca.Function("yz", [m.q, m.L, m.chi_f, m.chi_u, m.p], [m.y, m.z],
                               {"cse": True})
        self.link_names = list(m.link_names)
        self.bases = {rb.name: se3.pose_matrix(rb.base.xyz, rb.base.rpy) for rb in spec.robots}
        self.frames = {f.name: f for f in spec.frames}
        self.chi_f = m.chi_f_guess.copy()
        self.residual = np.inf

    # ------------------------------------------------------------ kinematics of the plant

    def links(self, mjm: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """L: each link's [R | p] (column-major) in its robot's base, from MuJoCo's bodies."""
        out = []
        for node in self.link_names:
            robot = node.split("/", 1)[0]
            Tb = np.linalg.solve(self.bases[robot], body_pose(mjm, data, node))
            out.append(Tb[:3, :4].ravel(order="F"))
        return np.concatenate(out) if out else np.zeros(0)

    def close(self, L: np.ndarray, chi_u: np.ndarray, p: np.ndarray, tol: float = 1e-12,
              max_iter: int = 30) -> np.ndarray:
        """chi_f closing every loop on the true world (Gauss-Newton from the last one)."""
        f = self.chi_f.copy()
        for _ in range(max_iter):
            r, J = self._close(L, f, chi_u, p)
            r = np.asarray(r, float).ravel()
            self.residual = float(np.max(np.abs(r))) if len(r) else 0.0
            if self.residual < tol:
                break
            f = f - np.linalg.lstsq(np.asarray(J, float), r, rcond=None)[0]
        self.chi_f = f
        return f

    def evaluate(self, q: np.ndarray, L: np.ndarray, chi_u: np.ndarray,
                 p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, z) of the true world."""
        f = self.close(L, chi_u, p)
        y, z = self._yz(q, L, f, chi_u, p)
        return np.asarray(y, float).ravel(), np.asarray(z, float).ravel()

    # ------------------------------------------------------------ frames at their true pose

    def _env(self, chi_u: np.ndarray) -> dict[str, object]:
        env: dict[str, object] = dict(self.spec.constants)
        env.update({n: float(v) for n, v in zip(self.model.u_names, chi_u)})
        return env

    def anchor(self, name: str, chi_u: np.ndarray) -> Anchor:
        """The true pose of a frame of the task (or a robot link, or ``LOOP.o1``/``LOOP.o2``)
        on the MuJoCo body that carries it."""
        env = self._env(chi_u)
        if name == WORLD:
            return Anchor(WORLD, np.eye(4))
        if "." in name:
            loop_name, end = name.rsplit(".", 1)
            lp = next(lp for lp in self.spec.loops if lp.name == loop_name)
            if end == "o1":
                a = self.anchor(lp.o1, chi_u)
                lead = _uncertain_prefix(lp.sub[0].motions, self.model.u_names,
                                         reverse=lp.sub[0].inverse)
                T = _numeric(chain(lead, env))
                return Anchor(a.body, a.T @ (np.linalg.inv(T) if lp.sub[0].inverse else T))
            a = self.anchor(lp.o2, chi_u)
            trail = _uncertain_suffix(lp.sub[2].motions, self.model.u_names,
                                      reverse=lp.sub[2].inverse)
            T = _numeric(chain(trail, env))
            # f2 -> o2 ends with T_trail: the real o2' sits at o2 T_trail^-1
            return Anchor(a.body, a.T @ (T if lp.sub[2].inverse else np.linalg.inv(T)))
        if "/" in name:
            return Anchor(name, np.eye(4))
        if name in self.bases:
            return Anchor(WORLD, self.bases[name])
        f = self.frames[name]
        T = se3.pose_matrix(f.offset.xyz, f.offset.rpy) @ _numeric(chain(f.motions, env))
        a = self.anchor(f.parent, chi_u)
        return Anchor(a.body, a.T @ T)

    def anchor_names(self) -> list[str]:
        """Every name ``anchor`` takes: the frames, robot bases, linked links, loop objects."""
        names = [WORLD, *self.bases, *(f.name for f in self.spec.frames), *self.link_names]
        for lp in self.spec.loops:
            names += [f"{lp.name}.o1", f"{lp.name}.o2"]
        return list(dict.fromkeys(names))


def _only_uncertain(mo: Motion, u_names: list[str]) -> bool:
    if mo.kind == "contour":
        return False
    return all(n.name in u_names for n in ex.names(mo.amount.ast))


def _uncertain_prefix(motions: tuple[Motion, ...], u_names: list[str],
                      reverse: bool = False) -> tuple[Motion, ...]:
    """The leading motions in uncertainty coordinates and constants (of o1 -> f1 as walked
    from o1: for a chain given in reverse, its trailing ones)."""
    seq = list(reversed(motions)) if reverse else list(motions)
    out = []
    for mo in seq:
        if not _only_uncertain(mo, u_names):
            break
        out.append(mo)
    return tuple(reversed(out)) if reverse else tuple(out)


def _uncertain_suffix(motions: tuple[Motion, ...], u_names: list[str],
                      reverse: bool = False) -> tuple[Motion, ...]:
    """The trailing motions of f2 -> o2 in uncertainty coordinates and constants."""
    seq = list(motions) if reverse else list(reversed(motions))
    out = []
    for mo in seq:
        if not _only_uncertain(mo, u_names):
            break
        out.append(mo)
    return tuple(out) if reverse else tuple(reversed(out))
