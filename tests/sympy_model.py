"""A sympy derivation of the PPR robot model from first principles.

Nothing here is copied from the paper: the model is rebuilt from the Lagrangian and every map
used by ``ppr_rs.reference`` and the Rust core is derived from it symbolically, then exposed as
cached, lambdified NumPy functions. The tests compare the two numeric implementations against
these functions, and check the paper's printed formulas against the symbolic expressions.

Model
-----
Generalized coordinates ``q = (xB, yB, theta, theta2)``: base position [m], body angle [rad]
and arm angle [rad]. The base (mass ``M``) sits at ``(xB, yB)``; the arm's tip (point mass
``m``) at ``(xB + l cos theta2, yB + l sin theta2)``; the body rotates with inertia ``I``. The
torsional spring between body and arm stores ``V = K (theta - theta2)**2 / 2``. The
generalized forces are ``Q = (F1, F2, T, 0)``.

Numeric functions take the parameters as a 5-tuple ``p = (M, m, l, I, K)`` of floats.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

__all__ = [
    "C",
    "D",
    "Ddot",
    "K_matrix",
    "energy",
    "extension_inverse",
    "feedforward",
    "flat_fourth_from_state",
    "flat_from_state",
    "forward_dynamics",
    "pbc_law",
    "symbolic",
    "theta_d",
]

FloatArray = npt.NDArray[np.float64]
Params = Sequence[float]

#: Highest flat-output derivative the flatness maps use.
FLAT_ORDER = 4


def _symbols() -> dict[str, Any]:
    """All symbols of the derivation."""
    M, m, l, I, K = sp.symbols("M m l I K", positive=True)  # noqa: E741
    q = sp.Matrix(sp.symbols("x_B y_B theta theta_2", real=True))
    qd = sp.Matrix(sp.symbols("xdot_B ydot_B thetadot thetadot_2", real=True))
    qdd = sp.Matrix(sp.symbols("xddot_B yddot_B thetaddot thetaddot_2", real=True))
    F1, F2, T = sp.symbols("F_1 F_2 T", real=True)
    F1d, F2d, Td = sp.symbols("Fdot_1 Fdot_2 Tdot", real=True)
    # flat[k][i]: k-th time derivative of flat output i in (xB, yB, theta2).
    flat = sp.Matrix(
        FLAT_ORDER + 1,
        3,
        lambda k, i: sp.Symbol(f"{('x', 'y', 'w')[i]}{k}", real=True),
    )
    return {
        "params": (M, m, l, I, K),
        "q": q,
        "qdot": qd,
        "qddot": qdd,
        "u": (F1, F2, T),
        "udot": (F1d, F2d, Td),
        "flat": flat,
        "t": sp.Symbol("t", real=True),
    }


def _total_derivative(expr: sp.Expr, pairs: Sequence[tuple[sp.Symbol, sp.Expr]]) -> sp.Expr:
    """``d expr / dt`` for ``expr`` a function of symbols ``z`` with rates ``zdot``."""
    return sp.Add(*(sp.diff(expr, z) * zdot for z, zdot in pairs))


@functools.cache
def symbolic() -> dict[str, Any]:
    """The symbolic model (derived once, then cached).

    Returns
    -------
    dict
        Symbols (``params``, ``q``, ``qdot``, ``qddot``, ``u``, ``udot``, ``flat``,
        ``lam``, ``kv``, ``q_d``, ``qdot_d``, ``qddot_d``) and expressions:

        ``T_kin``, ``V``
            Kinetic and spring energy.
        ``D``, ``C``, ``K``, ``Ddot``
            Mass matrix (Hessian of ``T_kin`` in ``qdot``), Christoffel Coriolis matrix,
            stiffness matrix (Hessian of ``V``), and ``dD/dt``.
        ``eom``
            Euler-Lagrange residual ``d/dt dL/dqdot - dL/dq - Q`` (4x1), from the Lagrangian.
        ``accel``
            ``qddot`` solved from ``eom = 0`` (4x1).
        ``theta``, ``theta_dot``, ``theta_ddot``
            Body angle and rates in terms of the flat derivatives (the theta2 equation).
        ``F1``, ``F2``, ``T``
            Inputs in terms of the flat derivatives (the other three equations).
        ``F1_ddot``, ``F2_ddot``
            Second derivatives of ``F1``, ``F2`` (dynamic extension).
        ``flat_state``
            4x3 matrix: derivatives 0..3 of the flat outputs in terms of
            ``(q, qdot, F1, F1dot, F2, F2dot)``.
        ``pbc_Q``
            The PBC law (3.2), ``D xi' + C xi + K q - Kv s`` (4x1).
    """
    s = _symbols()
    M, m, l, I, K = s["params"]  # noqa: E741
    q, qd, qdd = s["q"], s["qdot"], s["qddot"]
    F1, F2, T = s["u"]
    xB, yB, th, th2 = q
    n = 4

    # ---------------------------------------------------------------- Lagrangian
    # Positions of the two point masses; velocities by the chain rule.
    base = sp.Matrix([xB, yB])
    tip = sp.Matrix([xB + l * sp.cos(th2), yB + l * sp.sin(th2)])
    v_base = base.jacobian(q) * qd
    v_tip = tip.jacobian(q) * qd
    T_kin = (
        sp.Rational(1, 2) * M * v_base.dot(v_base)
        + sp.Rational(1, 2) * m * v_tip.dot(v_tip)
        + sp.Rational(1, 2) * I * qd[2] ** 2
    )
    T_kin = sp.expand(sp.simplify(T_kin))
    V = sp.Rational(1, 2) * K * (th - th2) ** 2
    L = T_kin - V
    Q = sp.Matrix([F1, F2, T, 0])

    # Euler-Lagrange equations: d/dt(dL/dqdot_i) is the total derivative along (q, qdot, qddot).
    pairs = [*zip(q, qd, strict=True), *zip(qd, qdd, strict=True)]
    eom = sp.Matrix(
        [
            sp.expand(_total_derivative(sp.diff(L, qd[i]), pairs) - sp.diff(L, q[i]) - Q[i])
            for i in range(n)
        ]
    )

    # ---------------------------------------------------------------- D, C, K
    D = sp.hessian(T_kin, list(qd)).applyfunc(sp.simplify)
    Kst = sp.hessian(V, list(q))

    # Christoffel symbols of the first kind: c_{ijk} = (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k)/2,
    # C_kj = sum_i c_{ijk} qdot_i.
    def christoffel(i: int, j: int, k: int) -> sp.Expr:
        return sp.Rational(1, 2) * (
            sp.diff(D[k, j], q[i]) + sp.diff(D[k, i], q[j]) - sp.diff(D[i, j], q[k])
        )

    C = sp.Matrix(
        n, n, lambda k, j: sp.simplify(sum(christoffel(i, j, k) * qd[i] for i in range(n)))
    )
    Ddot = D.applyfunc(lambda e: _total_derivative(e, list(zip(q, qd, strict=True))))

    # ---------------------------------------------------------------- forward dynamics
    A = eom.jacobian(qdd)
    b = -eom.subs(dict.fromkeys(qdd, 0))
    accel = A.LUsolve(b).applyfunc(lambda e: sp.trigsimp(sp.cancel(e)))

    # ---------------------------------------------------------------- flatness
    flat = s["flat"]
    t = s["t"]
    fx, fy, fw = (sp.Function(name, real=True)(t) for name in ("xf", "yf", "wf"))
    funcs = (fx, fy, fw)
    th_f = sp.Function("thf", real=True)(t)

    def as_time_functions(expr: sp.Expr, theta: sp.Expr) -> sp.Expr:
        """Replace q, qdot, qddot by the flat outputs' time functions and ``theta``."""
        sub: dict[sp.Symbol, sp.Expr] = {}
        for idx, f in zip((0, 1, 3), funcs, strict=True):
            sub[q[idx]] = f
            sub[qd[idx]] = sp.diff(f, t)
            sub[qdd[idx]] = sp.diff(f, t, 2)
        sub[q[2]] = theta
        sub[qd[2]] = sp.diff(theta, t)
        sub[qdd[2]] = sp.diff(theta, t, 2)
        return expr.subs(sub)

    def to_flat_symbols(expr: sp.Expr) -> sp.Expr:
        """Replace the derivatives of the time functions by the ``flat`` symbols."""
        for k in range(FLAT_ORDER, 0, -1):
            expr = expr.subs({sp.Derivative(f, (t, k)): flat[k, i] for i, f in enumerate(funcs)})
        expr = expr.subs({f: flat[0, i] for i, f in enumerate(funcs)})
        if t in expr.free_symbols:
            raise AssertionError("a derivative of order > 4 survived")
        return expr

    # The theta2 equation (row 4) holds no thetaddot and is linear in theta: solve it for theta.
    row4 = as_time_functions(eom[3], th_f)
    if row4.has(sp.Derivative(th_f, (t, 2))) or row4.has(sp.Derivative(th_f, t)):
        raise AssertionError("the theta2 equation should involve theta only, not its rates")
    (theta_t,) = sp.solve(row4, th_f)
    theta_dot_t = sp.diff(theta_t, t)
    theta_ddot_t = sp.diff(theta_t, t, 2)
    # The other rows give the inputs.
    (F1_t,) = sp.solve(as_time_functions(eom[0], theta_t), F1)
    (F2_t,) = sp.solve(as_time_functions(eom[1], theta_t), F2)
    (T_t,) = sp.solve(as_time_functions(eom[2], theta_t), T)
    flat_exprs = {
        "theta": theta_t,
        "theta_dot": theta_dot_t,
        "theta_ddot": theta_ddot_t,
        "F1": F1_t,
        "F2": F2_t,
        "T": T_t,
        "F1_dot": sp.diff(F1_t, t),
        "F2_dot": sp.diff(F2_t, t),
        "F1_ddot": sp.diff(F1_t, t, 2),
        "F2_ddot": sp.diff(F2_t, t, 2),
    }
    flat_exprs = {k: sp.expand(to_flat_symbols(v)) for k, v in flat_exprs.items()}

    # ---------------------------------------------------------------- flat outputs from the state
    F1d, F2d, Td = s["udot"]
    rows = (0, 1, 3)
    acc_rows = [accel[i] for i in rows]
    for a in acc_rows:
        if a.has(T):
            raise AssertionError("the accelerations of xB, yB, theta2 should not involve T")
    # d/dt along the motion: q' = qdot, qdot' = accel, F' = Fdot.
    motion = [*zip(q, qd, strict=True), *zip(qd, accel, strict=True), (F1, F1d), (F2, F2d), (T, Td)]
    jerk_rows = [sp.expand(_total_derivative(a, motion)) for a in acc_rows]
    for j in jerk_rows:
        if j.has(T) or j.has(Td):
            raise AssertionError("the third derivatives of the flat outputs should not involve T")
    flat_state = sp.Matrix(
        [
            [q[i] for i in rows],
            [qd[i] for i in rows],
            acc_rows,
            jerk_rows,
        ]
    )

    # ---------------------------------------------------------------- PBC law (3.2)
    lam = sp.Matrix(sp.symbols("lambda_1:5", positive=True))
    kv = sp.Matrix(sp.symbols("k_v1:4", nonnegative=True))
    q_d = sp.Matrix(sp.symbols("x_Bd y_Bd theta_d theta_2d", real=True))
    qdot_d = sp.Matrix(sp.symbols("xdot_Bd ydot_Bd thetadot_d thetadot_2d", real=True))
    qddot_d = sp.Matrix(sp.symbols("xddot_Bd yddot_Bd thetaddot_d thetaddot_2d", real=True))
    Lam = sp.diag(*lam)
    Kv = sp.diag(kv[0], kv[1], kv[2], 0)
    xi = qdot_d - Lam * (q - q_d)
    xi_dot = qddot_d - Lam * (qd - qdot_d)
    s_var = qd - xi
    pbc_Q = D * xi_dot + C * xi + Kst * q - Kv * s_var

    return {
        **s,
        "T_kin": T_kin,
        "V": V,
        "L": L,
        "Q": Q,
        "eom": eom,
        "D": D,
        "C": C,
        "K": Kst,
        "Ddot": Ddot,
        "accel": accel,
        **flat_exprs,
        "flat_state": flat_state,
        "lam": lam,
        "kv": kv,
        "q_d": q_d,
        "qdot_d": qdot_d,
        "qddot_d": qddot_d,
        "xi": xi,
        "xi_dot": xi_dot,
        "s": s_var,
        "pbc_Q": pbc_Q,
    }


# ==================================================================== numeric (lambdified) side


def _flat_list(*groups: Any) -> list[sp.Symbol]:
    out: list[sp.Symbol] = []
    for g in groups:
        if isinstance(g, sp.MatrixBase):
            out.extend(list(g))
        elif isinstance(g, (tuple, list)):
            out.extend(g)
        else:
            out.append(g)
    return out


@functools.cache
def _numeric() -> dict[str, Callable[..., Any]]:
    """Lambdified versions of the symbolic expressions (built once)."""
    s = symbolic()
    p, q, qd = s["params"], s["q"], s["qdot"]
    u, ud, flat = s["u"], s["udot"], s["flat"]
    F1, F2, _ = u
    F1d, F2d, _ = ud

    def lam(args: list[sp.Symbol], expr: Any) -> Callable[..., Any]:
        return sp.lambdify(args, expr, modules="numpy", cse=True)

    flat_args = list(flat)  # row-major: flat[k, i]
    return {
        "D": lam(_flat_list(p, q), s["D"]),
        "C": lam(_flat_list(p, q, qd), s["C"]),
        "K": lam(_flat_list(p), s["K"]),
        "Ddot": lam(_flat_list(p, q, qd), s["Ddot"]),
        "accel": lam(_flat_list(p, q, qd, u), s["accel"]),
        "energy": lam(_flat_list(p, q, qd), s["T_kin"] + s["V"]),
        "theta_d": lam(
            _flat_list(p, flat_args),
            sp.Matrix([s["theta"], s["theta_dot"], s["theta_ddot"]]),
        ),
        "flat_state": lam(_flat_list(p, q, qd, [F1, F1d, F2, F2d]), s["flat_state"]),
        "extension_inverse": lam(
            _flat_list(p, flat_args), sp.Matrix([s["F1_ddot"], s["F2_ddot"], s["T"]])
        ),
        "feedforward": lam(
            _flat_list(p, flat_args), sp.Matrix([s["theta"], s["F1"], s["F2"], s["T"]])
        ),
        "pbc": lam(
            _flat_list(p, s["lam"], s["kv"], q, qd, s["q_d"], s["qdot_d"], s["qddot_d"]),
            s["pbc_Q"],
        ),
    }


def _vec(name: str, v: Any, n: int) -> list[float]:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name} must have {n} values, got {arr.size}")
    return [float(x) for x in arr]


def _flat_args(flat: Any) -> list[float]:
    arr = np.asarray(flat, dtype=np.float64)
    if arr.shape != (FLAT_ORDER + 1, 3):
        raise ValueError(f"flat must have shape (5, 3), got {arr.shape}")
    return [float(x) for x in arr.reshape(-1)]


def _out(v: Any, shape: tuple[int, ...]) -> FloatArray:
    return np.asarray(v, dtype=np.float64).reshape(shape)


def D(p: Params, q: Any) -> FloatArray:
    """Mass matrix D(q), shape (4, 4) [kg, kg·m, kg·m²]."""
    return _out(_numeric()["D"](*_vec("p", p, 5), *_vec("q", q, 4)), (4, 4))


def C(p: Params, q: Any, qdot: Any) -> FloatArray:
    """Christoffel Coriolis matrix C(q, qdot), shape (4, 4)."""
    return _out(_numeric()["C"](*_vec("p", p, 5), *_vec("q", q, 4), *_vec("qdot", qdot, 4)), (4, 4))


def K_matrix(p: Params) -> FloatArray:
    """Stiffness matrix (Hessian of the spring energy), shape (4, 4) [N·m/rad]."""
    return _out(_numeric()["K"](*_vec("p", p, 5)), (4, 4))


def Ddot(p: Params, q: Any, qdot: Any) -> FloatArray:
    """Time derivative of D along the motion, shape (4, 4)."""
    return _out(
        _numeric()["Ddot"](*_vec("p", p, 5), *_vec("q", q, 4), *_vec("qdot", qdot, 4)), (4, 4)
    )


def forward_dynamics(p: Params, q: Any, qdot: Any, u3: Any) -> FloatArray:
    """Accelerations qddot (4,) from the Euler-Lagrange equations with Q = (F1, F2, T, 0)."""
    return _out(
        _numeric()["accel"](
            *_vec("p", p, 5), *_vec("q", q, 4), *_vec("qdot", qdot, 4), *_vec("u", u3, 3)
        ),
        (4,),
    )


def energy(p: Params, q: Any, qdot: Any) -> float:
    """Kinetic plus spring energy [J]."""
    return float(_numeric()["energy"](*_vec("p", p, 5), *_vec("q", q, 4), *_vec("qdot", qdot, 4)))


def theta_d(p: Params, flat: Any) -> FloatArray:
    """(theta, theta', theta'') from flat derivatives 0..4 (shape (5, 3)); returns (3,)."""
    return _out(_numeric()["theta_d"](*_vec("p", p, 5), *_flat_args(flat)), (3,))


def flat_from_state(p: Params, x8: Any, ext4: Any) -> FloatArray:
    """Flat-output derivatives 0..3, shape (4, 3), from the state and ``(F1, F1', F2, F2')``."""
    x = _vec("x", x8, 8)
    return _out(_numeric()["flat_state"](*_vec("p", p, 5), *x, *_vec("ext", ext4, 4)), (4, 3))


def extension_inverse(p: Params, flat: Any) -> FloatArray:
    """(F1'', F2'', T), shape (3,), from flat derivatives 0..4 (shape (5, 3))."""
    return _out(_numeric()["extension_inverse"](*_vec("p", p, 5), *_flat_args(flat)), (3,))


def feedforward(p: Params, flat: Any) -> FloatArray:
    """(theta, F1, F2, T), shape (4,), from flat derivatives 0..4 (shape (5, 3))."""
    return _out(_numeric()["feedforward"](*_vec("p", p, 5), *_flat_args(flat)), (4,))


def pbc_law(
    p: Params,
    lam4: Any,
    kv3: Any,
    q: Any,
    qdot: Any,
    qd: Any,
    qd_dot: Any,
    qd_ddot: Any,
) -> FloatArray:
    """The full generalized force Q (4,) of the PBC law (3.2), 4th (unapplied) entry included."""
    return _out(
        _numeric()["pbc"](
            *_vec("p", p, 5),
            *_vec("lam", lam4, 4),
            *_vec("kv", kv3, 3),
            *_vec("q", q, 4),
            *_vec("qdot", qdot, 4),
            *_vec("qd", qd, 4),
            *_vec("qd_dot", qd_dot, 4),
            *_vec("qd_ddot", qd_ddot, 4),
        ),
        (4,),
    )


@functools.cache
def _fourth_numeric() -> Callable[..., Any]:
    """Lambdified fourth derivatives of the flat outputs along the motion (built on demand)."""
    s = symbolic()
    p, q, qd, accel = s["params"], s["q"], s["qdot"], s["accel"]
    F1, F2, T = s["u"]
    F1d, F2d, Td = s["udot"]
    F1dd, F2dd = sp.symbols("Fddot_1 Fddot_2", real=True)
    motion = [
        *zip(q, qd, strict=True),
        *zip(qd, accel, strict=True),
        (F1, F1d),
        (F2, F2d),
        (F1d, F1dd),
        (F2d, F2dd),
        (T, Td),
    ]
    rows = [_total_derivative(j, motion) for j in s["flat_state"][3, :]]
    for r in rows:
        if r.has(Td):
            raise AssertionError("the fourth derivatives of the flat outputs should not involve T'")
    return sp.lambdify(
        _flat_list(p, q, qd, [F1, F1d, F2, F2d, F1dd, F2dd, T]),
        sp.Matrix(rows),
        modules="numpy",
        cse=True,
    )


def flat_fourth_from_state(
    p: Params, x8: Any, ext4: Any, f1_ddot: float, f2_ddot: float, torque: float
) -> FloatArray:
    """Fourth derivatives (3,) of ``(xB, yB, theta2)`` along the motion.

    The state is ``x8``, the extension ``ext4 = (F1, F1', F2, F2')``, and the inputs of the
    extended system are ``(F1'', F2'', T)``.
    """
    return _out(
        _fourth_numeric()(
            *_vec("p", p, 5),
            *_vec("x", x8, 8),
            *_vec("ext", ext4, 4),
            float(f1_ddot),
            float(f2_ddot),
            float(torque),
        ),
        (3,),
    )
