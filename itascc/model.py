"""Spec -> symbolic model: the CasADi symbols q, chi_f, chi_u, p and, over them, the position
loop closure of every loop, the outputs y and the measurements z.

Position loop closure (itasc-method.md), per loop, relative to the lowest common ancestor c of
o1 and o2 in the frame tree:

    T_c^o1(q, chi_u) T_o1^f1(chi_fI, chi_u) T_f1^f2(chi_fII) T_f2^o2(chi_fIII, chi_u)
        = T_c^o2(q, chi_u)

``p`` holds the controller-state parameters of velocity-level feature frames (the unknown
contour): for each, the planar pose (x, y, angle) of the frame reached so far on the object.

The robots' kinematics are shared: every robot link that a frame is attached to is a symbol
``L`` (its pose in its robot's base, the 12 entries of [R | p]) perturbed by a body twist
``eps`` (6: v, w), T = [L; 0 0 0 1] (I + hat(eps)). Each loop is a chain of factors (links,
elementary motions, constants: Factor); ``closure_r`` is the closure over (L, chi_f, chi_u, p)
and ``closure_J`` its Jacobian over (eps, chi_f, chi_u) from the factors' screws
(chain_closure): the loops never see q. ``link_fk`` is the forward kinematics L(q) and
``residual`` the closure over q (L = L(q)), for checks and Python. The controller evaluates
L(q) and the links' body Jacobians once per cycle (lower.py), and dr/dq = dr/deps (at eps = 0)
times the body Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from itascc import se3
from itascc.errors import Location, ModelError
from itascc.kinematics import JointLimits, RobotKinematics
from itascc.spec import expr as ex
from itascc.spec.parse import WORLD
from itascc.spec.schema import Motion, SubMotion, TaskSpec


@dataclass(frozen=True)
class LoopInfo:
    name: str
    features: tuple[int, ...]  # indices into chi_f (also the residual rows: 6 per loop)
    uncertainty: tuple[int, ...]  # indices into chi_u that the closure depends on
    joints: tuple[int, ...]  # indices into q that the closure depends on
    loc: Location


@dataclass(frozen=True)
class ContourInfo:
    """A velocity-level feature frame: its planar state is p[params], it slides by ``along``
    (a feature coordinate) and the uncertainty coordinates ``absorb`` follow it in the chain."""

    loop: str
    params: tuple[int, int, int]
    along: str
    absorb: tuple[tuple[str, str], ...]  # (tx | ty | rz, uncertainty coordinate), in order
    feedforward: str | None = None  # "curvature": the rz coordinate turns at kappa * s_dot


@dataclass
class TaskModel:
    spec: TaskSpec
    robots: list[RobotKinematics]
    q: ca.SX
    chi_f: ca.SX
    chi_u: ca.SX
    p: ca.SX
    residual: ca.SX  # (6 * n_loops,) position loop closure
    y: ca.SX  # (n_y,)
    z: ca.SX  # (n_z,)
    q_names: list[str]
    f_names: list[str]
    u_names: list[str]
    p_names: list[str]
    y_names: list[str]
    z_names: list[str]
    loops: list[LoopInfo]
    contours: list[ContourInfo]
    link_names: list[str]  # robot/link, in the order of L and eps
    L: ca.SX  # (12 n_links,) symbols: each link's [R | p], column-major
    eps: ca.SX  # (6 n_links,) symbols: each link's body twist perturbation
    link_fk: ca.SX  # (12 n_links,) L(q)
    link_q: list[ca.SX]  # per link, its pose T_base_link(q) (4 x 4)
    # the closure over (L, chi_f, chi_u, p), from the loops' chains of factors, and its
    # Jacobian over (eps, chi_f, chi_u) at eps = 0, exact and at E = I (chain_closure)
    closure_r: ca.SX
    closure_J: ca.SX
    closure_J0: ca.SX
    q_nominal: np.ndarray
    chi_f_guess: np.ndarray
    chi_u0: np.ndarray
    p0: np.ndarray
    limits: list[JointLimits] = field(default_factory=list)
    # per loop, its two chains of factors (prod(left) = prod(right) at closure), for checks
    chains: list[tuple[list[Factor], list[Factor]]] = field(default_factory=list)
    # which outputs and measurements are angles (their errors and innovations wrap to
    # (-pi, pi]): inferred, see angle_flags
    y_angle: list[bool] = field(default_factory=list)
    z_angle: list[bool] = field(default_factory=list)

    @property
    def residual_L(self) -> ca.SX:
        """The closure over (L, eps, chi_f, chi_u, p): closure_r with each link's pose moved
        by its body twist, [L; 0 0 0 1] (I + hat(eps)); for checks (its derivative in eps at
        0 is closure_J's)."""
        L, eps = self.L, self.eps
        moved = [ca.vec(se3.perturbed(L[12 * k:12 * k + 12], eps[6 * k:6 * k + 6])[:3, :4])
                 for k in range(len(self.link_names))]
        return ca.substitute(self.closure_r, self.L, ca.vertcat(*moved)) if moved \
            else self.closure_r

    @property
    def dims(self) -> dict[str, int]:
        return {"n_q": self.q.numel(), "n_f": self.chi_f.numel(), "n_u": self.chi_u.numel(),
                "n_p": self.p.numel(), "n_y": self.y.numel(), "n_z": self.z.numel(),
                "n_loops": len(self.loops)}


@dataclass(frozen=True)
class Factor:
    """One factor of a chain of transforms, T(c + dc) = T(c) (I + hat(screw dc)) to first
    order in its coordinates c: a link's pose (c its body twist eps, screw the identity), an
    elementary motion (c its amount, screw its unit twist) or a constant (no screw)."""

    T: ca.SX  # 4 x 4, at c (a link's at eps = 0)
    screw: ca.SX | None = None  # 6 x m, rows v then w, in T's own frame
    coords: ca.SX | None = None  # m: the symbols or expression c

    def inverse(self) -> Factor:
        """T^-1 (I + hat(-Ad(T) screw dc)): the same coordinates, the screw in T's base."""
        screw = None if self.screw is None else -se3.ad_apply(self.T, self.screw)
        return Factor(se3.inv(self.T), screw, self.coords)


def _inverse_chain(fs: list[Factor]) -> list[Factor]:
    return [f.inverse() for f in reversed(fs)]


def chain_closure(left: list[Factor], right: list[Factor], V: ca.SX
                  ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The closure residual r of ``prod(left) = prod(right)`` (se3.closure_residual), its
    exact Jacobian over the symbols V and the same at E = I (N = I, Ad(E^-1) = I: exact at
    closure). The Jacobian comes from the factors' screws moved by adjoints to the
    loop's end frame: with E = prod(right)^-1 prod(left) and each left factor F_i followed by
    S_i (the product of the factors after it), E^-1 dE = sum_i Ad(S_i^-1) screw_i dc_i minus
    Ad(E^-1) of the same sum over the right factors; r's derivative is N(E) times that, N the
    6 x 6 Jacobian of r(E (I + hat(zeta))) at zeta = 0. This avoids differentiating r through
    the chain of products (the same Jacobian, to rounding, at a fraction of the
    instructions)."""
    def suffixes(fs: list[Factor]) -> tuple[ca.SX, ca.SX]:
        S, twist = ca.SX.eye(4), ca.SX(6, V.numel())
        for f in reversed(fs):
            if f.screw is not None and f.coords is not None:
                dc = ca.jacobian(f.coords, V)
                if dc.nnz():
                    twist = twist + se3.adinv_apply(S, f.screw) @ dc
            S = f.T @ S
        return S, twist

    T_left, z_left = suffixes(left)
    T_right, z_right = suffixes(right)
    E = se3.inv(T_right) @ T_left
    r = se3.pose_error(E)
    zeta = ca.SX.sym("zeta", 6)
    r_zeta = se3.pose_error(se3.perturbed(ca.vec(E[:3, :4]), zeta))
    N = ca.substitute(ca.jacobian(r_zeta, zeta), zeta, ca.SX.zeros(6))
    return r, N @ (z_left - se3.adinv_apply(E, z_right)), z_left - z_right


def _product(fs: list[Factor]) -> ca.SX:
    T = ca.SX.eye(4)
    for f in fs:
        T = T @ f.T
    return T


class _FrameTree:
    """Nodes: 'world', each robot's base (its name), each robot link ('robot/link'), each
    declared frame. ``edge(node)`` is (parent, the edge's chain of Factor)."""

    def __init__(self, spec: TaskSpec, robots: dict[str, RobotKinematics],
                 q_of: dict[str, ca.SX], env: dict[str, object]) -> None:
        self.spec = spec
        self.robots = robots
        self.q_of = q_of
        self.env = env
        self.frames = {f.name: f for f in spec.frames}
        self.robot_spec = {r.name: r for r in spec.robots}
        self._edges: dict[str, tuple[str, list[Factor]]] = {}
        self.links: dict[str, tuple[ca.SX, ca.SX, ca.SX]] = {}  # node -> (L, eps, T(q))

    def edge(self, node: str, loc: Location | None = None) -> tuple[str, list[Factor]]:
        if node in self._edges:
            return self._edges[node]
        if node == WORLD:
            return (WORLD, [])
        if node in self.robot_spec:
            r = self.robot_spec[node]
            e = (WORLD, [Factor(se3.const(se3.pose_matrix(r.base.xyz, r.base.rpy)))])
        elif "/" in node:
            rname, link = node.split("/", 1)
            T_q = self.robots[rname].link_pose(link, self.q_of[rname], loc)
            safe = f"{len(self.links)}"
            L, eps = ca.SX.sym(f"L{safe}", 12), ca.SX.sym(f"eps{safe}", 6)
            self.links[node] = (L, eps, T_q)
            T_L = ca.SX.eye(4)
            T_L[:3, :4] = ca.reshape(L, 3, 4)
            e = (rname, [Factor(T_L, ca.SX.eye(6), eps)])
        else:
            f = self.frames[node]
            offset = se3.const(se3.pose_matrix(f.offset.xyz, f.offset.rpy))
            e = (f.parent, [Factor(offset)] + chain_factors(f.motions, self.env))
            loc = f.parent_loc
            self.edge(f.parent, loc)  # resolve (and validate) the parent now, at its location
        self._edges[node] = e
        return e

    def ancestors(self, node: str) -> list[str]:
        out = [node]
        while out[-1] != WORLD:
            out.append(self.edge(out[-1])[0])
        return out

    def pose_factors(self, top: str, node: str) -> list[Factor]:
        """T_top^node as the chain of its edges' factors, walking down from the ancestor
        ``top``."""
        fs: list[Factor] = []
        while node != top:
            parent, edge = self.edge(node)
            fs = edge + fs
            node = parent
        return fs

    def pose(self, top: str, node: str) -> ca.SX:
        """T_top^node: the product of pose_factors."""
        return _product(self.pose_factors(top, node))

    def common(self, a: str, b: str) -> str:
        anc = set(self.ancestors(b))
        return next(n for n in self.ancestors(a) if n in anc)

    def relative_factors(self, a: str, b: str) -> list[Factor]:
        """T_a^b through the lowest common ancestor (constant when both are on one link)."""
        c = self.common(a, b)
        return _inverse_chain(self.pose_factors(c, a)) + self.pose_factors(c, b)


def chain_factors(motions: tuple[Motion, ...], env: dict[str, object],
                  p: ca.SX | None = None) -> list[Factor]:
    """The motions as factors: an elementary motion's screw is its unit twist (a contour's,
    that of its slide along x after its planar pose p, which is not differentiated)."""
    fs = []
    for mo in motions:
        amount = ca.SX(ex.evaluate(mo.amount.ast, env))
        if mo.kind == "contour":
            assert p is not None
            fs.append(Factor(se3.trans(0, p[0]) @ se3.trans(1, p[1]) @ se3.rot(2, p[2])))
            kind = "tx"
        else:
            kind = mo.kind
        axis = "xyz".index(kind[1])
        screw = np.zeros((6, 1))
        screw[axis + (0 if kind[0] == "t" else 3)] = 1.0
        T = se3.trans(axis, amount) if kind[0] == "t" else se3.rot(axis, amount)
        fs.append(Factor(T, None if amount.is_constant() else ca.SX(screw), amount))
    return fs


def chain(motions: tuple[Motion, ...], env: dict[str, object], p: ca.SX | None = None) -> ca.SX:
    """The transform of the motions, one after the other."""
    return _product(chain_factors(motions, env, p))


def _sub_factors(sub: SubMotion, env: dict[str, object], p: ca.SX | None) -> list[Factor]:
    fs = chain_factors(sub.motions, env, p)
    return _inverse_chain(fs) if sub.inverse else fs


def build_model(spec: TaskSpec) -> TaskModel:
    robots = [RobotKinematics.from_urdf(r.name, r.urdf, r.joints or (), r.loc)
              for r in spec.robots]
    q_names = [f"{r.name}.{j}" for r in spec.robots for j in r.joints or ()]
    f_names = [n for lp in spec.loops for n, _ in lp.features]
    u_names = spec.uncertainty_coords
    q = ca.SX.sym("q", len(q_names))
    chi_f = ca.SX.sym("chi_f", len(f_names))
    chi_u = ca.SX.sym("chi_u", len(u_names))

    p_names: list[str] = []
    p0: list[float] = []
    contour_of: dict[str, tuple[int, Motion]] = {}
    for lp in spec.loops:
        for mo in lp.sub[0].motions:
            if mo.kind == "contour":
                contour_of[lp.name] = (len(p_names), mo)
                p_names += [f"{lp.name}.contour.{c}" for c in ("x", "y", "angle")]
                assert mo.contour_start is not None
                p0 += list(mo.contour_start)
    p = ca.SX.sym("p", len(p_names))

    env: dict[str, object] = dict(spec.constants)
    env.update({n: q[i] for i, n in enumerate(q_names)})
    env.update({n: chi_f[i] for i, n in enumerate(f_names)})
    env.update({n: chi_u[i] for i, n in enumerate(u_names)})

    q_of = {}
    k = 0
    for r in spec.robots:
        nj = len(r.joints or ())
        q_of[r.name] = q[k:k + nj]
        k += nj
    tree = _FrameTree(spec, {r.name: r for r in robots}, q_of, env)
    for f in spec.frames:  # resolve every frame now, so errors point at the frame
        tree.edge(f.name)

    chains: list[tuple[list[Factor], list[Factor]]] = []
    loops = []
    contours = []
    for lp in spec.loops:
        pl = None
        if lp.name in contour_of:
            k0, mo = contour_of[lp.name]
            pl = p[k0:k0 + 3]
            chain_i = lp.sub[0].motions
            after = chain_i[chain_i.index(mo) + 1:]
            absorb = tuple((m.kind, n.name) for m in after for n in ex.names(m.amount.ast)
                           if n.name in u_names)
            along = [n.name for n in ex.names(mo.amount.ast)]
            contours.append(ContourInfo(lp.name, (k0, k0 + 1, k0 + 2),
                                        along[0] if along else "", absorb,
                                        mo.contour_feedforward))
        F_o1_f1 = (tree.relative_factors(lp.o1, lp.f1) if lp.f1 is not None
                   else _sub_factors(lp.sub[0], env, pl))
        F_f2_o2 = (tree.relative_factors(lp.f2, lp.o2) if lp.f2 is not None
                   else _sub_factors(lp.sub[2], env, None))
        c = tree.common(lp.o1, lp.o2)
        chains.append((tree.pose_factors(c, lp.o1) + F_o1_f1
                       + _sub_factors(lp.sub[1], env, None) + F_f2_o2,
                       tree.pose_factors(c, lp.o2)))
        fidx = tuple(f_names.index(n) for n, _ in lp.features)
        loops.append(LoopInfo(lp.name, fidx, (), (), lp.loc))  # u and q: below, from r

    y = ca.vertcat(*[ex.evaluate(o.expr.ast, env) for o in spec.outputs])
    z = ca.vertcat(*[ex.evaluate(m.expr.ast, env) for m in spec.measurements]) \
        if spec.measurements else ca.SX(0, 1)
    nodes = list(tree.links)
    L = ca.vertcat(*[tree.links[n][0] for n in nodes]) if nodes else ca.SX(0, 1)
    eps = ca.vertcat(*[tree.links[n][1] for n in nodes]) if nodes else ca.SX(0, 1)
    link_q = [tree.links[n][2] for n in nodes]
    closures = [chain_closure(left, right, ca.vertcat(eps, chi_f, chi_u))
                for left, right in chains]
    closure_r = ca.vertcat(*[c[0] for c in closures]) if closures else ca.SX(0, 1)
    nv = eps.numel() + chi_f.numel() + chi_u.numel()
    closure_J = ca.vertcat(*[c[1] for c in closures]) if closures else ca.SX(0, nv)
    closure_J0 = ca.vertcat(*[c[2] for c in closures]) if closures else ca.SX(0, nv)
    link_fk = ca.vertcat(*[ca.vec(T[:3, :4]) for T in link_q]) if nodes else ca.SX(0, 1)
    residual = ca.substitute(closure_r, L, link_fk)
    for li, info in enumerate(loops):  # what each loop's closure depends on (6 rows each)
        r_l, r_q = closure_r[6 * li:6 * li + 6], residual[6 * li:6 * li + 6]
        dep_u = tuple(i for i in range(len(u_names)) if ca.depends_on(r_l, chi_u[i]))
        dep_q = tuple(i for i in range(len(q_names)) if ca.depends_on(r_q, q[i]))
        loops[li] = replace(info, uncertainty=dep_u, joints=dep_q)

    qn = []
    for r in spec.robots:
        qn += list(r.q_nominal) if r.q_nominal is not None else [0.0] * len(r.joints or ())
    limits = [lim for rk in robots for lim in rk.limits]
    groups_mean = [m for g in spec.uncertainty for m in g.mean0]
    if y.numel() == 0:
        raise ModelError("the task has no outputs", location=None)
    return TaskModel(
        spec=spec, robots=robots, q=q, chi_f=chi_f, chi_u=chi_u, p=p, residual=residual,
        y=ca.SX(y), z=ca.SX(z), q_names=q_names, f_names=f_names, u_names=list(u_names),
        p_names=p_names, y_names=[o.name for o in spec.outputs],
        z_names=[m.name for m in spec.measurements], loops=loops, contours=contours,
        link_names=nodes, L=L, eps=eps, link_fk=link_fk, link_q=link_q,
        closure_r=closure_r, closure_J=closure_J, closure_J0=closure_J0,
        q_nominal=np.array(qn, dtype=float),
        chi_f_guess=np.array([g for lp in spec.loops for _, g in lp.features], dtype=float),
        chi_u0=np.array(groups_mean, dtype=float), p0=np.array(p0, dtype=float), limits=limits,
        **angle_flags(spec, set(f_names) | set(u_names)), chains=chains)


def angle_flags(spec: TaskSpec, coords: set[str]) -> dict[str, list[bool]]:
    """The outputs and measurements that are angles, from the kinds of the coordinates they
    read: a feature or uncertainty coordinate that is the amount of a rotation (rx, ry, rz;
    Euler angles and rpy are rotations) is an angle, and so is a sum or difference of angles,
    an angle's negative and an angle plus a number. Joint coordinates are not: a joint's
    limits make its angle no modular quantity."""
    angles = set()
    chains = [f.motions for f in spec.frames] + [sub.motions for lp in spec.loops
                                                 for sub in lp.sub]
    for chain_ in chains:
        for mo in chain_:
            if mo.kind in ("rx", "ry", "rz") and isinstance(mo.amount.ast, ex.Name) \
                    and mo.amount.ast.name in coords:
                angles.add(mo.amount.ast.name)

    def is_angle(n: ex.Node) -> bool:
        if isinstance(n, ex.Name):
            return n.name in angles
        if isinstance(n, ex.Unary):
            return n.op == "-" and is_angle(n.arg)
        if isinstance(n, ex.Binary) and n.op in "+-":
            a, b = is_angle(n.lhs), is_angle(n.rhs)
            return (a and b) or (a and isinstance(n.rhs, ex.Num)) or \
                (b and n.op == "+" and isinstance(n.lhs, ex.Num))
        return False

    return {"y_angle": [o.joint is None and is_angle(o.expr.ast) for o in spec.outputs],
            "z_angle": [is_angle(m.expr.ast) for m in spec.measurements]}
