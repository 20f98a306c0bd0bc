"""Symbolic model -> lowered task: the iTASC matrices as named CasADi Functions, and the checks
that the model is a valid iTASC model at its nominal configuration.

With r(q, chi_f, chi_u, p) = 0 the position loop closure (6 rows per loop) and
J_q, J_f, J_u its Jacobians (the velocity loop closure
J_q qdot + J_f chi_f_dot + J_u chi_u_dot = 0),
X_q = J_f^-1 J_q and X_u = J_f^-1 J_u (J_f is block diagonal: one 6x6 solve per loop):

    A   = C_q - C_f X_q                  (y_dot = A qdot - B chi_u_dot)
    B   = C_f X_u - C_u                  (= C_f J_f^-1 J_u when y does not name chi_u)
    H_u = D_u - D_f X_u                  (dz/dchi_u along the closure manifold)
    chi_f <- chi_f - J_f^-1 r            (Gauss-Newton re-solve of chi_f from q and chi_u)

The generated C's ``gn`` gives r and each loop's square block of J_f (column-major, in loop
order); the runtime takes the Newton step by a numeric LU of each block (itascc/csrc/model.c),
which a symbolic 6x6 solve would make about 40 % of gn's instructions. Python's ``gn`` gives
(r, chi_f - J_f^-1 r) from the symbolic solve.

where C_* and D_* are the partial derivatives of y and z.

The J_* are not differentiated through the loops' chains of transforms: each factor's screw
moved to the loop's end frame by an adjoint gives them (itascc.model.chain_closure). gn's
J_f is the exact derivative of r; the functions evaluated at closure (yAB, Hu, acc) take the
same with the residual's frame E = I, exact there and off by the order of the residual the
closure leaves (GN_FLOOR), as A is already for a chi_f that far from the solution.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from itascc.errors import ModelError
from itascc.model import TaskModel
from itascc.se3 import body_jacobian

log = logging.getLogger(__name__)

# Gauss-Newton stops when the max-norm of the loop-closure residual is below GN_TOL, or below
# GN_FLOOR and no longer halving (the rounding floor of a large cell reached: quadratic
# convergence has nothing left to gain).
# Below GN_ACCEPT one more Newton step is taken without evaluating its residual: quadratic
# convergence puts it at the rounding floor (about GN_ACCEPT^2 times the problem's curvature).
GN_TOL = 1e-14
GN_FLOOR = 1e-10
GN_ACCEPT = 1e-8
GN_MAX_ITER = 30
RANK_RTOL = 1e-9  # singular values below this times the largest count as zero


@dataclass(frozen=True)
class LoopCheck:
    name: str
    features: tuple[str, ...]
    uncertainty: tuple[str, ...]
    singular_values: tuple[float, ...]
    rank: int
    degenerate: tuple[str, ...]  # feature coordinates in the null space of J_f, if any
    residual: float

    @property
    def ok(self) -> bool:
        return self.rank == len(self.features)


@dataclass
class LoweredTask:
    model: TaskModel
    functions: dict[str, ca.Function]  # short name -> Function over (q, chi_f, chi_u, p)
    chi_f_nominal: np.ndarray
    checks: list[LoopCheck]
    y_nominal: np.ndarray  # outputs at the nominal configuration (targets "nominal")
    a_pattern: tuple[tuple[int, int], ...] = ()  # structural nonzeros (row, joint) of A
    # the generated functions (C name <task>_<short>): kin(q) -> (L, J_b); the others over
    # (q, L, J_b, chi_f, chi_u, p)
    c_functions: dict[str, ca.Function] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.model.spec.name

    def n_instructions(self) -> int:
        """Of the generated functions."""
        return sum(f.n_instructions() for f in self.c_functions.values())


def jf_blocks(model: TaskModel, J_f: ca.SX) -> ca.SX:
    """Each loop's block J_f[idx, idx], column-major, stacked in loop order (a loop's features
    are contiguous chi_f coordinates, as the runtime's loop_row0 / loop_nf read them)."""
    parts = []
    for lp in model.loops:
        idx = list(lp.features)
        if idx and idx != list(range(idx[0], idx[0] + len(idx))):
            raise ModelError(f"loop {lp.name}: its features are not contiguous in chi_f")
        parts.append(ca.vec(J_f[idx, idx]))
    return ca.vertcat(*parts) if parts else ca.SX(0, 1)


def _block_solve(model: TaskModel, J_f: ca.SX, rhs: ca.SX) -> ca.SX:
    """J_f^-1 rhs, one 6x6 solve per loop (J_f is block diagonal by construction)."""
    out = ca.SX(model.chi_f.numel(), rhs.size2())
    for lp in model.loops:
        idx = list(lp.features)
        out[idx, :] = ca.solve(J_f[idx, idx], rhs[idx, :])
    return out


C_INPUTS = ["q", "L", "J_b", "chi_f", "chi_u", "p"]  # every generated function but kin


def _acceleration_terms(model: TaskModel, J_f: ca.SX, J_u: ca.SX, J_eps: ca.SX, J_b: ca.SX,
                        J_b_q: ca.SX, qd: ca.SX, ud: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The acceleration scheme's terms: ``adq`` = d/dt (A qdot - B chi_u_dot) at qdd = 0 and
    chi_u_ddot = 0 (the ``Adot qdot`` and ``Bdot chi_u_dot`` of ydd = A qdd + adq), and the
    joint-space dynamics M(q), h(q, qdot) (itascc.dynamics).

    In the links' terms: with the links' body twists xi = J_b qdot, A qdot - B chi_u_dot =
    C_q qdot - C_f w + C_u chi_u_dot, w = J_f^-1 (J_eps xi + J_u chi_u_dot) (= -chi_f_dot, one
    6x6 solve a loop). Along the motion L moves as L hat(xi), chi_f at -w, and xi at the
    links' bias accelerations J_b_dot qdot (the one term over q: d/dt of kin's J_b(q) qdot).
    One forward sweep (jtimes) along these gives adq: the kinematics are not expanded over q
    again."""
    from itascc.dynamics import task_dynamics

    q, f, u, L, y = model.q, model.chi_f, model.chi_u, model.L, model.y
    nl = model.L.numel() // 12
    xi = ca.SX.sym("xi", 6 * nl)
    w = _block_solve(model, J_f, J_eps @ xi + J_u @ ud)
    v = ca.jacobian(y, q) @ qd - ca.jacobian(y, f) @ w + ca.jacobian(y, u) @ ud
    Ldot = []
    for k in range(nl):
        T = ca.reshape(L[12 * k:12 * k + 12], 3, 4)
        R, vl, om = T[:, :3], xi[6 * k:6 * k + 3], xi[6 * k + 3:6 * k + 6]
        Ldot.append(ca.vec(ca.horzcat(R @ ca.skew(om), R @ vl)))
    alpha = ca.jtimes(J_b_q @ qd, q, qd) if nl else ca.SX(0, 1)
    x = ca.vertcat(q, L, f, u, xi)
    dx = ca.vertcat(qd, *Ldot, -w, ud, alpha)
    adq = ca.jtimes(v, x, dx)
    adq = ca.substitute(adq, xi, J_b @ qd if nl else xi)
    qd_dyn, M, h = task_dynamics(model)
    M, h = ca.substitute([M, h], [qd_dyn], [qd])
    M = M + model.spec.control.rotor_inertia * ca.SX.eye(q.numel())
    return adq, M, h


def derive(model: TaskModel) -> tuple[dict[str, ca.Function], dict[str, ca.Function],
                                      tuple[tuple[int, int], ...]]:
    """The task's CasADi Functions: those the C evaluates (``kin`` over q; the others over
    (q, L, J_b, chi_f, chi_u, p), with L and J_b the links' poses and body Jacobians that
    ``kin`` gives once per cycle), the same composed over (q, chi_f, chi_u, p) for Python, and
    the structural nonzeros of A."""
    q, f, u, p = model.q, model.chi_f, model.chi_u, model.p
    L, eps, y, z = model.L, model.eps, model.y, model.z
    r = model.closure_r
    # the kinematics, once per cycle: link poses and their body Jacobians (sparse: a link
    # moves with its own robot's joints up its chain)
    J_b_q = ca.vertcat(*[body_jacobian(T, q) for T in model.link_q]) if model.link_q \
        else ca.SX(0, q.numel())
    J_b = ca.SX.sym("J_b", J_b_q.sparsity())
    # the loops' Jacobians over (eps, chi_f, chi_u): exact for the Newton step, which starts
    # anywhere (J_f_gn); at closure (E = I: the same to the order of the residual that the
    # closure leaves, GN_FLOOR, as A itself at that chi_f) for the functions evaluated there
    ne, nf = eps.numel(), f.numel()
    J_f_gn = model.closure_J[:, ne:ne + nf]
    J_eps, J_f, J_u = (model.closure_J0[:, :ne], model.closure_J0[:, ne:ne + nf],
                       model.closure_J0[:, ne + nf:])
    J_q = J_eps @ J_b if eps.numel() else ca.SX(r.numel(), q.numel())
    X = _block_solve(model, J_f, ca.horzcat(J_q, J_u))
    nq, nu = q.numel(), u.numel()
    X_q, X_u = X[:, :nq], X[:, nq:nq + nu]
    dx = _block_solve(model, J_f_gn, r)
    C_q, C_f, C_u = ca.jacobian(y, q), ca.jacobian(y, f), ca.jacobian(y, u)
    D_f, D_u = ca.jacobian(z, f), ca.jacobian(z, u)

    opts = {"cse": True}
    dense = ca.densify
    task = model.spec.name
    ins = [q, L, J_b, f, u, p]

    def fn(short: str, outs: list[ca.SX], names_out: list[str],
           sparse: tuple[str, ...] = ()) -> ca.Function:
        """The task's function ``short``; the outputs named in ``sparse`` keep their
        structural zeros out (the C runtime scatters the nonzeros into dense matrices whose
        zeros were set once), the rest are dense."""
        return ca.Function(f"{task}_{short}", ins,
                           [o if name in sparse else dense(o) for o, name in zip(outs, names_out)],
                           C_INPUTS, names_out, opts)

    def fewest(short: str, names_out: list[str], pre: list[ca.SX], P_f: ca.SX,
               P_q: ca.SX | None, P_u: ca.SX, sparse: tuple[str, ...] = (),
               post: tuple[ca.SX, ...] = ()) -> tuple[ca.Function, ca.SX | None]:
        """The function of ``pre`` plus, for the rows P, (P_q - P_f X_q) (if P_q is given) and
        P_f X_u - P_u, written with X = J_f^-1 [J_q J_u] (a solve a loop with a column per
        joint and uncertainty coordinate) or with P_f J_f^-1 (a solve of J_f' a loop with a
        column per row of P), and P_f X_q also as ((P_f J_f^-1) J_eps) J_b or as
        (P_f (J_f^-1 J_eps)) J_b (J_q = J_eps J_b: through the links' twists first, fewer
        products where the rows or the links are few): the one of fewer CasADi instructions
        (the same values to rounding), then ``post``. Returns it and its A (P_q
        given)."""
        W = _block_solve(model, J_f.T, P_f.T).T
        cands = [(P_f @ X_q, P_f @ X_u), (W @ J_q, W @ J_u)]
        if P_q is not None and eps.numel():  # the rows through the links' twists, then J_b
            cands += [((W @ J_eps) @ J_b, W @ J_u),
                      ((P_f @ _block_solve(model, J_f, J_eps)) @ J_b, P_f @ X_u)]
        best = None
        for K_q, K_u in cands:
            outs = pre + ([P_q - K_q] if P_q is not None else []) + [K_u - P_u, *post]
            cand = fn(short, outs, names_out, sparse)
            if best is None or cand.n_instructions() < best[0].n_instructions():
                best = (cand, outs[len(pre)] if P_q is not None else None)
        return best

    # A and B sparse: a task of many independent arms has mostly structural zeros there
    # and r, the closure residual at the chi_f evaluated: the check of a Newton step that the
    # runtime took without evaluating gn again (itascc_model_close_deferred, in C only)
    yAB, A = fewest("yAB", ["y", "A", "B", "r"], [y], C_f, C_q, C_u, sparse=("A", "B"),
                    post=(r,))
    # and J_u, dr/dchi_u: the runtime's start of the closure after the estimator's correction,
    # chi_f - J_f^-1 J_u (chi_u - chi_u_predicted), from Hu's point, and of the next cycle's
    # first closure; and r, the check of the first closure's last Newton step (in C only)
    Hu, _ = fewest("Hu", ["H_u", "J_u", "r"], [], -D_f, None, -D_u, post=(J_u, r))
    c_fns = {
        "kin": ca.Function(f"{task}_kin", [q], [ca.densify(model.link_fk), J_b_q], ["q"],
                           ["L", "J_b"], opts),
        "gn": fn("gn", [r, jf_blocks(model, J_f_gn)], ["r", "J_f_blocks"]),
        "y": fn("y", [y], ["y"]),
        "yAB": yAB,
        "z": fn("z", [z], ["z"]),
        "Hu": Hu,
    }
    acc_ins = []
    if model.spec.control.scheme == "acceleration":
        qd, ud = ca.SX.sym("qdot", nq), ca.SX.sym("chi_u_dot", nu)
        # the wrenches (force, torque; in each link's body frame) that the environment
        # applies to the task's links, measured: tau = M qdd + h - J_b' w
        wr = ca.SX.sym("wrench", 6 * (model.L.numel() // 12))
        acc_ins = [qd, ud, wr]
        adq, M, h = _acceleration_terms(model, J_f, J_u, J_eps, J_b, J_b_q, qd, ud)
        if wr.numel():
            h = h - J_b.T @ wr
        a_names = C_INPUTS + ["qdot", "chi_u_dot", "wrench"]
        c_fns["acc"] = ca.Function(f"{task}_acc", ins + acc_ins, [dense(adq)], a_names,
                                   ["adq"], opts)
        c_fns["dyn"] = ca.Function(f"{task}_dyn", ins + acc_ins, [dense(M), dense(h)], a_names,
                                   ["M", "h"], opts)
    # the same over (q, chi_f, chi_u, p[, qdot, chi_u_dot]): L and J_b from kin
    Lq, Jq = c_fns["kin"](q)
    py_fns = {}
    gn_step = ca.Function(f"{task}_gn_step", ins, [dense(r), dense(f - dx)], opts)
    py_fns["gn"] = ca.Function(f"{task}_gn_q", [q, f, u, p], gn_step(q, Lq, Jq, f, u, p),
                               ["q", "chi_f", "chi_u", "p"], ["r", "chi_f_next"], opts)
    for short, c in c_fns.items():
        if short in ("kin", "gn"):
            continue
        if short in ("acc", "dyn"):
            outs = c(q, Lq, Jq, f, u, p, *acc_ins)
            outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
            py_fns[short] = ca.Function(f"{task}_{short}_q", [q, f, u, p, *acc_ins], outs,
                                        ["q", "chi_f", "chi_u", "p", "qdot", "chi_u_dot",
                                         "wrench"], c.name_out(), opts)
            continue
        outs = c(q, Lq, Jq, f, u, p)
        outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
        # r (the closure's residual: the C runtime's check of its last Newton step) and J_u
        # (its start of the closure after a correction) are not the Python functions': they
        # close the loops themselves
        keep = [i for i, name in enumerate(c.name_out()) if name not in ("r", "J_u")]
        py_fns[short] = ca.Function(f"{task}_{short}_q", [q, f, u, p], [outs[i] for i in keep],
                                    ["q", "chi_f", "chi_u", "p"],
                                    [c.name_out()[i] for i in keep], opts)
    # J_f whole, for Python (the C assembles it from gn's blocks: block diagonal)
    jf = fn("Jf", [J_f_gn], ["J_f"])
    py_fns["Jf"] = ca.Function(f"{task}_Jf_q", [q, f, u, p], [jf(q, Lq, Jq, f, u, p)],
                               ["q", "chi_f", "chi_u", "p"], ["J_f"], opts)
    rows, cols = A.sparsity().get_triplet()
    return c_fns, py_fns, tuple(sorted(zip(rows, cols)))


def solve_features(gn: ca.Function, q: np.ndarray, chi_f0: np.ndarray, chi_u: np.ndarray,
                   p: np.ndarray, tol: float = GN_TOL,
                   max_iter: int = GN_MAX_ITER) -> tuple[np.ndarray, float, int]:
    """Gauss-Newton on the loop closure, in Python (the generated C does the same)."""
    x = np.array(chi_f0, dtype=float)
    res = prev = np.inf
    for it in range(max_iter + 1):
        r, x_next = gn(q, x, chi_u, p)
        res = float(np.max(np.abs(np.asarray(r)))) if r.numel() else 0.0
        x_next = np.asarray(x_next).ravel()
        if res < tol or (res < GN_FLOOR and res > 0.5 * prev):  # converged
            return x, res, it
        if not np.all(np.isfinite(x_next)):  # J_f singular
            return x, res, it
        if res < GN_ACCEPT:  # the last step: its residual is at the rounding floor
            return x_next, res, it + 1
        x, prev = x_next, res
    return x, res, max_iter


def check_loops(model: TaskModel, functions: dict[str, ca.Function]) -> tuple[np.ndarray,
                                                                             list[LoopCheck]]:
    """Close every loop at the nominal configuration and check that each loop's J_f is square
    and invertible, naming the degenerate coordinates when it is not."""
    gn, Jf_fn = functions["gn"], functions["Jf"]
    q0, u0, p0 = model.q_nominal, model.chi_u0, model.p0
    x, res, _ = solve_features(gn, q0, model.chi_f_guess, u0, p0, max_iter=60)
    r = np.asarray(gn(q0, x, u0, p0)[0]).ravel()
    J_f = np.asarray(Jf_fn(q0, x, u0, p0))
    checks = []
    for lp in model.loops:
        idx = list(lp.features)
        names = tuple(model.f_names[i] for i in idx)
        res_l = float(np.max(np.abs(r[idx]))) if idx else 0.0
        block = J_f[np.ix_(idx, idx)]
        if not np.all(np.isfinite(block)):
            block = np.zeros_like(block)
        _, sv, Vt = np.linalg.svd(block)
        smax = sv[0] if sv.size and sv[0] > 0 else 1.0
        rank = int(np.sum(sv > RANK_RTOL * smax)) if np.all(np.isfinite(sv)) else 0
        degenerate: tuple[str, ...] = ()
        if rank < len(idx):
            null = Vt[rank:]
            weight = np.sqrt(np.sum(null ** 2, axis=0))
            degenerate = tuple(n for n, w in zip(names, weight) if w > 0.3)
        checks.append(LoopCheck(lp.name, names, tuple(model.u_names[i] for i in lp.uncertainty),
                                tuple(float(s) for s in sv), rank, degenerate, res_l))
    return x, checks


def lower(model: TaskModel, *, strict: bool = True) -> LoweredTask:
    c_functions, functions, pattern = derive(model)
    chi_f0, checks = check_loops(model, functions)
    if strict:
        require_valid(model, checks)
    y0 = np.asarray(functions["y"](model.q_nominal, chi_f0, model.chi_u0, model.p0)).ravel()
    if strict:
        require_finite(model, functions, chi_f0)
    return LoweredTask(model, functions, chi_f0, checks, y0, pattern, c_functions)


def require_finite(model: TaskModel, functions: dict[str, ca.Function],
                   chi_f0: np.ndarray) -> None:
    """Every output and measurement, and its row of A, B or H_u, is finite at the nominal
    configuration (``x / 0``, ``log(0)``, ``sqrt(-1)`` would reach the controller as NaN)."""
    args = (model.q_nominal, chi_f0, model.chi_u0, model.p0)
    y, A, B = (np.asarray(v) for v in functions["yAB"](*args))
    z, H = np.asarray(functions["z"](*args)), np.asarray(functions["Hu"](*args))
    spec = model.spec
    for what, items, rows in (("output", spec.outputs, np.c_[y, A, B]),
                              ("measurement", spec.measurements, np.c_[z, H])):
        for item, row in zip(items, rows):
            if not np.all(np.isfinite(row)):
                part = "its value" if not np.isfinite(row[0]) else "its Jacobian"
                raise ModelError(f"{what} {item.name} = {item.expr.text}: {part} is not finite "
                                 "at the nominal configuration", location=item.expr.loc,
                                 value=item.name)


def require_valid(model: TaskModel, checks: list[LoopCheck]) -> None:
    for c, lp in zip(checks, model.spec.loops):
        if not c.ok:
            raise ModelError(f"loop {c.name}: J_f is singular at the nominal configuration "
                             f"(rank {c.rank} of {len(c.features)}); the feature coordinates are "
                             f"not minimal there, degenerate: {', '.join(c.degenerate) or '?'}",
                             location=lp.loc, value=c.degenerate)
        if c.residual > 1e-8:
            raise ModelError(f"loop {c.name} does not close at the nominal configuration "
                             f"(residual {c.residual:.3g} after Gauss-Newton from the feature "
                             "guesses): give better initial values under loops."
                             f"{c.name}.features", location=lp.loc, value=c.residual)
