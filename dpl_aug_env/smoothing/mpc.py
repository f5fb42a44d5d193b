"""The paper's MPC smoother (equations 4 to 12), condensed per joint, with a qpsolvers backend.

Per joint the state is ``x_k = (θ_k, θ̇_k)`` and the input ``u_k = θ̈_k`` (constant acceleration
over a control period ``h = Δk``)::

    x_{k+1} = A x_k + B u_k,   A = [[1, h], [0, 1]],   B = [h²/2, h]

and over a horizon of ``N`` ticks the plan ``U = (u_0, ..., u_{N-1})`` minimises::

    J = (x_N - x̂_N)ᵀ S (x_N - x̂_N) + Σ_{k=1}^{N-1} (x_k - x̂_k)ᵀ Q (x_k - x̂_k)
        + Σ_{k=0}^{N-1} R1 (u_k - u_{k-1})² + R2 u_k²

subject to ``x_0 = x_cur``, ``θ_min ≤ θ_k ≤ θ_max``, ``|θ̇_k| ≤ θ̇_max`` (k = 1..N) and
``|u_k| ≤ θ̈_max``. ``u_{-1}`` is the input applied on the previous tick (zero after a reset).
Eliminating the states (``X = Φ x_0 + Γ U``) gives a dense QP in ``U`` whose Hessian is the same
on every tick and for every joint (the weights are shared); only the linear term and the
right-hand sides of the state bounds change. :class:`CondensedMPC` builds and factors it once.

On each tick the unconstrained optimum ``U* = K z`` (``z`` stacks ``x_0``, the reference and
``u_{-1}``) is one matrix product for all joints together. For every joint whose ``U*`` and
predicted states satisfy all bounds, ``U*`` *is* the QP's optimum and no QP is sent. The other
joints each get their QP, sent to the chosen qpsolvers backend, warm-started from the shifted
previous plan when the backend takes a primal warm start.

Fallback (never stops the loop): if a joint's QP fails (the backend raises, reports no solution,
returns non-finite values or a point violating the constraints by more than
``feasibility_tol``), the same QP is solved with *soft* state bounds: one slack ``s ≥ 0`` per joint
relaxes every position and velocity bound (``G U - s ≤ h``) at the cost ``soft_penalty (s + s²)``;
the input bounds stay hard, so this problem is always feasible. If that fails too, the previous
plan shifted by one tick and clipped to the input bounds is used. In every case the returned
setpoint is clipped into the position and velocity bounds, so setpoints never violate a bound
(after a fallback the clipped setpoint may be inconsistent with the dynamics for that tick).
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.linalg
import scipy.sparse as spa
from numpy.typing import ArrayLike

from dpl_aug_env.smoothing.base import (
    FloatArray,
    JointBounds,
    MissingDependencyError,
    Setpoint,
    Smoother,
)

#: Backends tried in this order when ``solver=None``: the fastest first, as measured by
#: ``dpl-aug bench mpc`` (see docs/smoothing.md); ``piqp`` is a core dependency, so it is always
#: there as the last resort.
DEFAULT_SOLVER_ORDER: tuple[str, ...] = ("daqp", "quadprog", "proxqp", "piqp")

#: The pip extra of dpl-aug-env that installs each backend (``None``: a core dependency).
BACKEND_EXTRAS: dict[str, str | None] = {
    "piqp": None,
    "daqp": "daqp",
    "quadprog": "quadprog",
    "osqp": "osqp",
    "proxqp": "proxqp",
    "clarabel": "clarabel",
    "highs": "highs",
}

#: Backends whose qpsolvers interface uses ``initvals`` as a primal warm start.
WARM_START_BACKENDS = frozenset(
    {
        "daqp",
        "osqp",
        "proxqp",
        "cvxopt",
        "kvxopt",
        "qpalm",
        "scs",
        "qpoases",
        "qpswift",
        "hpipm",
        "mosek",
        "sip",
        "pdhcg",
        "nppro",
    }
)

#: Backends that take box bounds natively; for the others the box is folded into ``G U ≤ h``
#: once, here, instead of by the qpsolvers wrapper on every call.
_NATIVE_BOX_BACKENDS = frozenset({"daqp", "piqp", "highs"})

#: Defaults for the backends whose own defaults are too loose for a smoother that feeds its
#: solution back as the next start state (OSQP and ProxQP stop at 1e-3 by default; Clarabel's
#: 1e-8 leaves visible error on the degenerate active sets of long horizons, 1e-10 stalls).
#: ``solver_options`` given by the user override these key by key.
DEFAULT_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "osqp": {
        "verbose": False,
        "eps_abs": 1e-6,
        "eps_rel": 1e-6,
        "polishing": True,
        "raise_error": False,
    },
    "proxqp": {"eps_abs": 1e-8, "eps_rel": 0.0, "max_iter": 1000},
    "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
}


class _Discard(io.TextIOBase):
    """A text stream that keeps nothing: where a quiet backend call's prints go."""

    def write(self, text: str) -> int:
        return len(text)


_DISCARD = _Discard()


#: Default weights (see :class:`MPCSmoother`), tuned in closed loop on the scripted
#: demonstrator at 2x (``studies/tune_mpc_weights/run.py``; docs/smoothing.md, "Tuning").
DEFAULT_WEIGHTS: dict[str, Any] = {
    "S": (3e3, 1.0),
    "Q": (3e3, 1.0),
    "R1": 3.0,
    "R2": 1e-4,
}


def installed_backends() -> list[str]:
    """Names of the qpsolvers backends installed in this environment."""
    return list(qpsolvers.available_solvers)


def resolve_solver(solver: str | None) -> str:
    """Check that ``solver`` is an installed qpsolvers backend (or pick the default).

    Raises
    ------
    MissingDependencyError
        If ``solver`` is a known backend that is not installed (the message names the pip extra).
    ValueError
        If ``solver`` is not a qpsolvers backend at all.
    """
    available = installed_backends()
    if solver is None:
        for name in DEFAULT_SOLVER_ORDER:
            if name in available:
                return name
        raise MissingDependencyError(
            f"no QP backend found among {DEFAULT_SOLVER_ORDER}; installed: {available}; "
            "reinstall dpl-aug-env (piqp is a core dependency)"
        )
    if not isinstance(solver, str):
        raise ValueError(f"solver must be a backend name (str), got {solver!r}")
    if solver in available:
        return solver
    if solver in BACKEND_EXTRAS:
        extra = BACKEND_EXTRAS[solver]
        hint = (
            f"pip install dpl-aug-env[{extra}]"
            if extra
            else "pip install --force-reinstall dpl-aug-env"
        )
        raise MissingDependencyError(
            f"QP backend {solver!r} is not installed (installed: {available}); install it with "
            f"`{hint}` (or `pip install dpl-aug-env[solvers]` for all of them)"
        )
    known = sorted(qpsolvers.solvers.solve_function.keys() | set(BACKEND_EXTRAS))
    raise ValueError(
        f"unknown QP backend {solver!r}; installed: {available}; qpsolvers knows {known} "
        "(backends without a dpl-aug-env extra install with `pip install qpsolvers[<name>]`)"
    )


def _weight_matrix(value: ArrayLike, name: str) -> FloatArray:
    """Build a 2x2 symmetric PSD state weight from a scalar, a pair or a matrix."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        mat = float(arr) * np.eye(2)
    elif arr.shape == (2,):
        mat = np.diag(arr)
    elif arr.shape == (2, 2):
        mat = arr.copy()
    else:
        raise ValueError(f"{name} must be a scalar, a pair or a 2x2 matrix, got shape {arr.shape}")
    if not np.isfinite(mat).all():
        raise ValueError(f"{name} must be finite, got {mat.tolist()}")
    if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(mat).max())):
        raise ValueError(f"{name} must be symmetric, got {mat.tolist()}")
    if np.linalg.eigvalsh(mat).min() < -1e-12 * max(1.0, np.abs(mat).max()):
        raise ValueError(f"{name} must be positive semi-definite, got {mat.tolist()}")
    return 0.5 * (mat + mat.T)


def _scalar_weight(value: ArrayLike, name: str) -> float:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    w = float(arr)
    if not math.isfinite(w) or w < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {w}")
    return w


@dataclass(frozen=True)
class MPCWeights:
    """The cost weights of the MPC (validated).

    Attributes
    ----------
    S : ndarray, shape (2, 2)
        Terminal state weight, on ``(θ_N - θ̂_N, θ̇_N - θ̂̇_N)`` [1/rad², 1/(rad·rad/s), 1/(rad/s)²].
    Q : ndarray, shape (2, 2)
        Stage state weight, same units, for ``k = 1 .. N-1``.
    R1 : float
        Input-change weight on ``(u_k - u_{k-1})²`` [1/(rad/s²)²]; the smoothing knob.
    R2 : float
        Input weight on ``u_k²`` [1/(rad/s²)²].
    """

    S: FloatArray
    Q: FloatArray
    R1: float
    R2: float

    @classmethod
    def from_options(cls, S: ArrayLike, Q: ArrayLike, R1: ArrayLike, R2: ArrayLike) -> MPCWeights:
        """Validate weights given as scalars (``w I``), pairs (diagonal) or 2x2 matrices."""
        return cls(
            _weight_matrix(S, "S"),
            _weight_matrix(Q, "Q"),
            _scalar_weight(R1, "R1"),
            _scalar_weight(R2, "R2"),
        )


class _JointQP:
    """The constant parts of one joint's QP and the buffers updated in place on each tick."""

    def __init__(
        self,
        hess: FloatArray,
        g_state: FloatArray,
        e_state: FloatArray,
        c_state: FloatArray,
        a_max: float,
        sparse: bool,
        native_box: bool,
        soft_penalty: float,
    ) -> None:
        n = hess.shape[0]
        self.n = n
        self.a_max = a_max
        box_finite = math.isfinite(a_max)
        eye = np.eye(n)
        zeros2 = np.zeros((n, 2))
        # Hard problem: state rows, plus the box folded in when the backend lacks native bounds.
        g_rows, e_rows, c_rows = [g_state], [e_state], [c_state]
        if box_finite and not native_box:
            g_rows += [eye, -eye]
            e_rows += [zeros2, zeros2]
            c_rows += [np.full(n, a_max), np.full(n, a_max)]
        # Normalise every row of G to unit length: the state rows have norms of order h^2 k,
        # and backends' absolute feasibility tolerances then mean the same thing for all rows.
        g_all = np.vstack(g_rows)
        row_norm = np.linalg.norm(g_all, axis=1) if g_all.shape[0] else np.zeros(0)
        row_norm[row_norm == 0] = 1.0
        self.row_norm = row_norm
        self.G = g_all / row_norm[:, None]
        self.E = np.vstack(e_rows) / row_norm[:, None]
        self.c = np.concatenate(c_rows) / row_norm
        self.q = np.zeros(n)
        self.h = np.zeros(self.G.shape[0])
        self._tmp = np.zeros(self.G.shape[0])
        lb = ub = None
        if box_finite and native_box:
            lb, ub = np.full(n, -a_max), np.full(n, a_max)
        if self.G.shape[0] == 0:
            self.problem = qpsolvers.Problem(
                spa.csc_matrix(hess) if sparse else hess, self.q, lb=lb, ub=ub
            )
        else:
            self.problem = qpsolvers.Problem(
                spa.csc_matrix(hess) if sparse else hess,
                self.q,
                spa.csc_matrix(self.G) if sparse else self.G,
                self.h,
                lb=lb,
                ub=ub,
            )
        # Soft problem: variables (U, s); every state row gets -s; s >= 0; box always folded.
        ns = e_state.shape[0]
        state_norm = row_norm[:ns]
        g_state = g_state / state_norm[:, None]
        e_state = e_state / state_norm[:, None]
        c_state = c_state / state_norm
        soft_p = np.zeros((n + 1, n + 1))
        soft_p[:n, :n] = hess
        soft_p[n, n] = 2.0 * soft_penalty
        g_soft = [np.hstack([g_state, -np.ones((ns, 1))])]
        e_soft, c_soft = [e_state], [c_state]
        if box_finite:
            g_soft += [np.hstack([eye, np.zeros((n, 1))]), np.hstack([-eye, np.zeros((n, 1))])]
            e_soft += [zeros2, zeros2]
            c_soft += [np.full(n, a_max), np.full(n, a_max)]
        g_soft.append(np.hstack([np.zeros((1, n)), -np.ones((1, 1))]))
        e_soft.append(np.zeros((1, 2)))
        c_soft.append(np.zeros(1))
        self.G_soft = np.vstack(g_soft)
        self.E_soft = np.vstack(e_soft)
        self.c_soft = np.concatenate(c_soft)
        self.q_soft = np.zeros(n + 1)
        self.q_soft[n] = soft_penalty
        self.h_soft = np.zeros(self.G_soft.shape[0])
        self.soft_problem = qpsolvers.Problem(
            spa.csc_matrix(soft_p) if sparse else soft_p,
            self.q_soft,
            spa.csc_matrix(self.G_soft) if sparse else self.G_soft,
            self.h_soft,
        )
        self._init_soft = np.zeros(n + 1)

    def update(self, q: FloatArray, x0: FloatArray) -> None:
        """Write the tick's linear term ``q`` (N,) and bound right-hand sides for state ``x0``."""
        self.q[:] = q
        np.dot(self.E, x0, out=self._tmp)
        np.subtract(self.c, self._tmp, out=self.h)

    def update_soft(self, x0: FloatArray) -> None:
        """Write the soft problem's vectors (after :meth:`update`)."""
        self.q_soft[: self.n] = self.q
        np.subtract(self.c_soft, self.E_soft @ x0, out=self.h_soft)

    def violation(self, u: FloatArray) -> float:
        """Largest violation of the hard constraints by plan ``u`` (0 when feasible)."""
        worst = 0.0
        if self.G.shape[0]:
            worst = float(np.max((self.G @ u - self.h) * self.row_norm))
        if math.isfinite(self.a_max):
            worst = max(worst, float(np.max(np.abs(u))) - self.a_max)
        return max(worst, 0.0)

    def soft_init(self, u: FloatArray) -> FloatArray:
        """Warm start ``(u, 0)`` for the soft problem."""
        self._init_soft[: self.n] = u
        self._init_soft[self.n] = 0.0
        return self._init_soft


def _backend_status(solution: Any) -> str:
    """Return the backend's own status, as far as the qpsolvers Solution carries it."""
    extras = getattr(solution, "extras", None) or {}
    if "status" in extras:
        return str(extras["status"])
    info = extras.get("info")
    status = getattr(info, "status", None)
    if status is not None:
        return str(status)
    return "found" if getattr(solution, "found", False) else "not found"


def _check_mpc_arguments(
    horizon: Any, soft_penalty: float, feasibility_tol: float, solver_options: Any
) -> None:
    """Refuse a horizon that is not an int >= 1, a bad penalty or tolerance, or bad options."""
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer):
        raise ValueError(f"horizon must be an int, got {horizon!r}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if not (math.isfinite(soft_penalty) and soft_penalty > 0):
        raise ValueError(f"soft_penalty must be finite and > 0, got {soft_penalty}")
    if not (math.isfinite(feasibility_tol) and feasibility_tol > 0):
        raise ValueError(f"feasibility_tol must be finite and > 0, got {feasibility_tol}")
    if solver_options is not None and not isinstance(solver_options, Mapping):
        raise ValueError(f"solver_options must be a mapping, got {solver_options!r}")


class CondensedMPC:
    """The condensed per-joint MPC: constant Hessian factored once, one QP per binding joint.

    Parameters
    ----------
    bounds : JointBounds
        Bounds of the joints this MPC handles (its ``n_joints`` is the number of columns of every
        per-joint array below).
    horizon : int
        N ≥ 1, in control ticks.
    control_period : float
        h = Δk [s].
    weights : MPCWeights
        The cost weights (shared by all joints).
    solver : str, optional
        qpsolvers backend; see :func:`resolve_solver`.
    solver_options : mapping, optional
        Passed to the backend on every call (over :data:`DEFAULT_SOLVER_OPTIONS`).
    warm_start : bool
        Pass the shifted previous plan as ``initvals`` to backends that use it.
    soft_penalty : float
        Weight of the slack in the soft-bound fallback (linear and quadratic), > 0.
    feasibility_tol : float
        A backend's solution violating a hard constraint by more than this (in the constraint's
        units: rad, rad/s or rad/s²) counts as failed.
    force_qp : bool
        Send every joint's QP to the backend even when the unconstrained optimum is feasible
        (for testing and benchmarking the backends; the result is the same up to tolerance).
    terminal_braking : bool
        Also bound the last planned state by ``θ_min ≤ θ_N + c θ̇_N ≤ θ_max`` with
        ``c = θ̇_max / θ̈_max`` [s] (joints with finite velocity and acceleration bounds). It
        makes the bounds recursively feasible: from the last plan's next state, that plan
        shifted by a tick plus one braking step (``u = -sign(θ̇) min(θ̈_max, |θ̇|/h)``) satisfies
        every bound again, so a run that starts feasible never needs the fallback. The
        braking distance it reserves, ``c |θ̇|``, is at least twice the true one
        ``θ̇² / (2 θ̈_max)``; it only binds near a position bound.

    Attributes
    ----------
    U : ndarray, shape (N, n_joints)
        The current plan [rad/s²] (after :meth:`solve`).
    """

    def __init__(
        self,
        bounds: JointBounds,
        horizon: int,
        control_period: float,
        weights: MPCWeights,
        solver: str | None = None,
        solver_options: Mapping[str, Any] | None = None,
        warm_start: bool = True,
        soft_penalty: float = 1e6,
        feasibility_tol: float = 1e-5,
        force_qp: bool = False,
        terminal_braking: bool = False,
    ) -> None:
        _check_mpc_arguments(horizon, soft_penalty, feasibility_tol, solver_options)
        self.solver = resolve_solver(solver)
        options = dict(DEFAULT_SOLVER_OPTIONS.get(self.solver, {}))
        options.update(solver_options or {})
        self.solver_options = options
        self.warm_start = bool(warm_start) and self.solver in WARM_START_BACKENDS
        self.force_qp = bool(force_qp)
        self.feasibility_tol = float(feasibility_tol)
        self.bounds = bounds
        self.weights = weights
        self.horizon = int(horizon)
        self.dt = float(control_period)
        self.n_joints = bounds.n_joints
        self._build_dynamics()
        self._build_cost()
        self._build_bounds(terminal_braking)
        self._build_qps(soft_penalty)
        self._allocate_buffers()
        # A backend's per-solve prints go nowhere unless solver_options ask for verbose output
        # (OSQP prints "Polishing not needed ..." on every solve whatever its verbose setting).
        self._quiet = not self.solver_options.get("verbose", False)
        if solver_options:
            self._check_solver_options(sorted(solver_options))

    def _build_dynamics(self) -> None:
        """Build the free response and input-to-state maps of x_1 .. x_N (positions, velocities)."""
        n, h = self.horizon, self.dt
        k = np.arange(1, n + 1, dtype=float)
        phi_p = np.column_stack([np.ones(n), k * h])
        phi_v = np.column_stack([np.zeros(n), np.ones(n)])
        lag = np.subtract.outer(np.arange(n), np.arange(n)).astype(float)  # (k-1) - j
        gam_p = np.where(lag >= 0, (lag + 0.5) * h * h, 0.0)
        gam_v = np.where(lag >= 0, h, 0.0)
        self._phi_p, self._phi_v, self._gam_p, self._gam_v = phi_p, phi_v, gam_p, gam_v

    def _build_cost(self) -> None:
        """Build the scaled Hessian, the linear map ``g = F z``, the gain ``U* = gain z``, ``T``.

        Raises
        ------
        ValueError
            A zero or not positive definite Hessian (the message names the weights to raise).
        """
        n, weights = self.horizon, self.weights
        phi_p, phi_v, gam_p, gam_v = self._phi_p, self._phi_v, self._gam_p, self._gam_v
        # Per-step state weights: Q for k = 1..N-1, S for k = N.
        w_pp = np.full(n, weights.Q[0, 0])
        w_pv = np.full(n, weights.Q[0, 1])
        w_vv = np.full(n, weights.Q[1, 1])
        w_pp[-1], w_pv[-1], w_vv[-1] = weights.S[0, 0], weights.S[0, 1], weights.S[1, 1]
        m_p = gam_p.T * w_pp + gam_v.T * w_pv  # ∂J/∂U from position errors (halved)
        m_v = gam_p.T * w_pv + gam_v.T * w_vv
        diff = np.eye(n) - np.eye(n, k=-1)
        hess = m_p @ gam_p + m_v @ gam_v + weights.R1 * diff.T @ diff + weights.R2 * np.eye(n)
        hess = 0.5 * (hess + hess.T)
        # Linear term g = F z, z = (θ0, θ̇0, θ̂_1..N, θ̂̇_1..N, u_{-1}).
        nz = 2 * n + 3
        f = np.zeros((n, nz))
        f[:, 0:2] = m_p @ phi_p + m_v @ phi_v
        f[:, 2 : 2 + n] = -m_p
        f[:, 2 + n : 2 + 2 * n] = -m_v
        f[0, 2 + 2 * n] = -weights.R1
        # Scale the cost so that the Hessian's largest diagonal entry is 1: same minimiser,
        # better behaved absolute tolerances in the backends.
        scale = float(np.max(np.diag(hess)))
        if not scale > 0:
            raise ValueError("the MPC Hessian is zero: make Q, S, R1 or R2 positive")
        hess /= scale
        f /= scale
        try:
            chol = scipy.linalg.cho_factor(hess, lower=True)
        except np.linalg.LinAlgError as exc:
            raise ValueError(
                "the MPC Hessian is not positive definite: make R1 or R2 positive"
            ) from exc
        gain = -scipy.linalg.cho_solve(chol, f)  # U* = gain @ z
        free = np.zeros((2 * n, nz))
        free[:n, 0:2] = phi_p
        free[n:, 0:2] = phi_v
        self.hessian = hess
        self.linear_map = f
        self.gain = gain
        # Y = [U; θ_1..N; θ̇_1..N] = T z, for the bound check of the unconstrained optimum.
        self._t = np.vstack([gain, gam_p @ gain + free[:n], gam_v @ gain + free[n:]])

    def _build_bounds(self, terminal_braking: bool) -> None:
        """Set the bounds of ``Y`` per joint and the terminal braking constants ``c`` [s]."""
        n, j, bounds = self.horizon, self.n_joints, self.bounds
        lo = np.empty((3 * n, j))
        hi = np.empty((3 * n, j))
        lo[:n], hi[:n] = -bounds.acceleration_max, bounds.acceleration_max
        lo[n : 2 * n], hi[n : 2 * n] = bounds.position_min, bounds.position_max
        lo[2 * n :], hi[2 * n :] = -bounds.velocity_max, bounds.velocity_max
        self._lo, self._hi = lo, hi
        self._any_bound = not bounds.is_unbounded
        self.terminal_braking = bool(terminal_braking)
        braking = np.isfinite(bounds.velocity_max) & np.isfinite(bounds.acceleration_max)
        braking &= self.terminal_braking
        self._brake_c = np.where(
            braking, bounds.velocity_max / np.where(braking, bounds.acceleration_max, 1.0), 0.0
        )
        self._brakes = bool(braking.any())
        self._term = np.zeros(j)
        self._term_bad = np.zeros(j, dtype=bool)
        self._term_tmp = np.zeros(j, dtype=bool)

    def _build_qps(self, soft_penalty: float) -> None:
        """Build one QP per joint: constant matrices, vectors updated in place on every solve."""
        sparse = self.solver not in qpsolvers.dense_solvers
        native_box = self.solver in _NATIVE_BOX_BACKENDS
        self._qps: list[_JointQP] = []
        for jj in range(self.n_joints):
            g, e, c = self._joint_constraints(jj)
            self._qps.append(
                _JointQP(
                    self.hessian,
                    g,
                    e,
                    c,
                    float(self.bounds.acceleration_max[jj]),
                    sparse,
                    native_box,
                    soft_penalty,
                )
            )

    def _joint_constraints(self, jj: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return joint ``jj``'s rows ``G U <= c - E x0`` (finite position, velocity bounds)."""
        n, bounds = self.horizon, self.bounds
        phi_p, phi_v, gam_p, gam_v = self._phi_p, self._phi_v, self._gam_p, self._gam_v
        g_rows, e_rows, c_rows = [], [], []
        c = self._brake_c[jj]
        g_term = (gam_p[-1] + c * gam_v[-1])[None]
        e_term = (phi_p[-1] + c * phi_v[-1])[None]
        for finite, g_blk, e_blk, c_val in (
            (bounds.position_max[jj] < np.inf, gam_p, phi_p, bounds.position_max[jj]),
            (bounds.position_min[jj] > -np.inf, -gam_p, -phi_p, -bounds.position_min[jj]),
            (bounds.velocity_max[jj] < np.inf, gam_v, phi_v, bounds.velocity_max[jj]),
            (bounds.velocity_max[jj] < np.inf, -gam_v, -phi_v, bounds.velocity_max[jj]),
            (c > 0 and bounds.position_max[jj] < np.inf, g_term, e_term,
             bounds.position_max[jj]),
            (c > 0 and bounds.position_min[jj] > -np.inf, -g_term, -e_term,
             -bounds.position_min[jj]),
        ):  # fmt: skip
            if finite:
                g_rows.append(g_blk)
                e_rows.append(e_blk)
                c_rows.append(np.full(g_blk.shape[0], c_val))
        return (
            np.vstack(g_rows) if g_rows else np.zeros((0, n)),
            np.vstack(e_rows) if e_rows else np.zeros((0, 2)),
            np.concatenate(c_rows) if c_rows else np.zeros(0),
        )

    def _allocate_buffers(self) -> None:
        """Allocate the per-tick buffers and the outcome of the last solve."""
        n, j = self.horizon, self.n_joints
        self.z = np.zeros((2 * n + 3, j))
        self.U = np.zeros((n, j))
        self._u_prev_plan = np.zeros((n, j))
        self._y = np.zeros((3 * n, j))
        self._bad_lo = np.zeros((3 * n, j), dtype=bool)
        self._bad_hi = np.zeros((3 * n, j), dtype=bool)
        self._init = np.zeros(n)
        self._q = np.zeros(n)
        self.qp_joints: list[int] = []
        self.fallback_joints: list[int] = []
        self.status = "unconstrained"
        self.solver_errors = 0  # backend calls that raised, since the last reset
        self.solver_warnings = 0  # warnings the backend raised, since the last reset
        self._warned_error = False
        self._warned_warning = False

    def _check_solver_options(self, given: list[str]) -> None:
        """Solve joint 0's QP once with the options: a backend that rejects them raises here."""
        qp = self._qps[0]
        qp.update(np.zeros(self.horizon), np.zeros(2))
        try:
            with self._backend_output():
                qpsolvers.solve_problem(qp.problem, self.solver, **self.solver_options)
        except Exception as exc:
            raise ValueError(
                f"the {self.solver} backend rejects solver_options {given}: "
                f"{type(exc).__name__}: {str(exc).strip()[:200]}"
            ) from exc

    # -- views on z ------------------------------------------------------------------------

    @property
    def z_state(self) -> FloatArray:
        """View on z's rows ``(θ0, θ̇0)``, shape (2, n_joints)."""
        return self.z[0:2]

    @property
    def z_ref_pos(self) -> FloatArray:
        """View on z's reference positions θ̂_1..θ̂_N [rad], shape (N, n_joints)."""
        return self.z[2 : 2 + self.horizon]

    @property
    def z_ref_vel(self) -> FloatArray:
        """View on z's reference velocities [rad/s], shape (N, n_joints)."""
        return self.z[2 + self.horizon : 2 + 2 * self.horizon]

    @property
    def z_u_prev(self) -> FloatArray:
        """View on z's previous input u_{-1} [rad/s²], shape (n_joints,)."""
        return self.z[2 + 2 * self.horizon]

    def reset(self) -> None:
        """Forget the previous plan (the warm start)."""
        self.U[:] = 0.0
        self._u_prev_plan[:] = 0.0
        self.qp_joints, self.fallback_joints, self.status = [], [], "unconstrained"
        self.solver_errors = 0
        self.solver_warnings = 0

    # -- solving ---------------------------------------------------------------------------

    def solve(
        self,
        position: ArrayLike,
        velocity: ArrayLike,
        ref_position: ArrayLike,
        ref_velocity: ArrayLike,
        u_prev: ArrayLike,
    ) -> FloatArray:
        """Solve one tick from explicit inputs (convenience and testing entry point).

        Parameters
        ----------
        position, velocity : array_like, shape (n_joints,)
            x_0 [rad], [rad/s].
        ref_position, ref_velocity : array_like, shape (N, n_joints)
            x̂_1 .. x̂_N [rad], [rad/s].
        u_prev : array_like, shape (n_joints,)
            u_{-1} [rad/s²].

        Returns
        -------
        ndarray, shape (N, n_joints)
            The optimal plan U [rad/s²] (a view on :attr:`U`; copy it to keep it).
        """
        self.z[0] = position
        self.z[1] = velocity
        self.z_ref_pos[:] = ref_position
        self.z_ref_vel[:] = ref_velocity
        self.z_u_prev[:] = u_prev
        self.solve_z()
        return self.U

    def solve_z(self) -> None:
        """Solve for the current contents of :attr:`z`; the plan goes to :attr:`U`."""
        z = self.z
        u_old = self._u_prev_plan
        u_old[:] = self.U
        y = self._y
        np.matmul(self._t, z, out=y)
        n = self.horizon
        self.U[:] = y[:n]
        if self.force_qp:
            joints = list(range(self.n_joints))
        elif self._any_bound:
            np.less(y, self._lo, out=self._bad_lo)
            np.greater(y, self._hi, out=self._bad_hi)
            np.logical_or(self._bad_lo, self._bad_hi, out=self._bad_lo)
            bad = self._bad_lo.any(axis=0)
            if self._brakes:
                n = self.horizon
                term, term_bad, tmp = self._term, self._term_bad, self._term_tmp
                np.multiply(self._brake_c, y[3 * n - 1], out=term)
                term += y[2 * n - 1]
                np.greater(term, self.bounds.position_max, out=term_bad)
                np.less(term, self.bounds.position_min, out=tmp)
                term_bad |= tmp
                bad |= term_bad
            joints = np.flatnonzero(bad).tolist()
        else:
            joints = []
        self.qp_joints = joints
        self.fallback_joints = []
        if not joints:
            self.status = "unconstrained"
            return
        status = "solved"
        for jj in joints:
            ok, st = self._solve_joint(jj, u_old[:, jj])
            if not ok:
                self.fallback_joints.append(jj)
                status = st
        self.status = status

    def _call(self, problem: Any, init: FloatArray | None) -> tuple[FloatArray | None, str]:
        """Send one problem to the backend; returns (x or None, backend status)."""
        sol, error = self._quiet_solve(problem, init)
        if error is not None:  # a failed solve must never stop the control loop
            self.solver_errors += 1
            if not self._warned_error:
                self._warned_error = True
                warnings.warn(
                    f"the {self.solver} backend raised {type(error).__name__} ({error}); the MPC "
                    "falls back on such ticks (counted in stats_summary()['solver_errors'])",
                    RuntimeWarning,
                    stacklevel=3,
                )
            return None, f"error: {type(error).__name__}"
        x = sol.x
        if not sol.found or x is None or not np.isfinite(x).all():
            return None, _backend_status(sol)
        return x, "solved"

    def _backend_output(self) -> contextlib.AbstractContextManager[Any]:
        """Where the backend's prints go: nowhere, unless ``solver_options`` ask for ``verbose``."""
        return contextlib.redirect_stdout(_DISCARD) if self._quiet else contextlib.nullcontext()

    def _quiet_solve(self, problem: Any, init: FloatArray | None) -> tuple[Any, Exception | None]:
        """Solve with the backend's prints discarded and its warnings counted.

        Returns the qpsolvers solution (None if the backend raised) and the exception raised.
        The first warning of the backend is reported once per smoother (the others are counted
        in ``solver_warnings``, :meth:`MPCSmoother.stats_summary`).
        """
        sol, error = None, None
        with warnings.catch_warnings(record=True) as caught, self._backend_output():
            warnings.simplefilter("always")
            try:
                sol = qpsolvers.solve_problem(
                    problem, self.solver, initvals=init, **self.solver_options
                )
            except Exception as exc:
                error = exc
        if caught:
            self.solver_warnings += len(caught)
            if not self._warned_warning:
                self._warned_warning = True
                warnings.warn(
                    f"the {self.solver} backend warned: {caught[0].message} (reported once; "
                    "every warning is counted in stats_summary()['solver_warnings'])",
                    RuntimeWarning,
                    stacklevel=4,
                )
        return sol, error

    def _solve_joint(self, jj: int, u_old: FloatArray) -> tuple[bool, str]:
        """Solve joint ``jj``'s QP (with fallbacks); writes ``U[:, jj]``."""
        qp = self._qps[jj]
        x0 = self.z[0:2, jj]
        np.dot(self.linear_map, self.z[:, jj], out=self._q)
        qp.update(self._q, x0)
        init = None
        if self.warm_start:
            self._init[:-1] = u_old[1:]
            self._init[-1] = u_old[-1]
            init = self._init
        x, st = self._call(qp.problem, init)
        if x is not None and qp.violation(x) <= self.feasibility_tol:
            np.clip(x, -qp.a_max, qp.a_max, out=self.U[:, jj])
            return True, "solved"
        if x is not None:
            st = "infeasible point"
        # Fallback 1: soft state bounds (always feasible).
        qp.update_soft(x0)
        xs, st_soft = self._call(qp.soft_problem, qp.soft_init(init) if init is not None else None)
        if xs is not None:
            np.clip(xs[:-1], -qp.a_max, qp.a_max, out=self.U[:, jj])
            return False, f"soft[{st}]"
        # Fallback 2: the previous plan shifted by one tick, clipped to the input bounds.
        self.U[:-1, jj] = u_old[1:]
        self.U[-1, jj] = u_old[-1]
        np.clip(self.U[:, jj], -qp.a_max, qp.a_max, out=self.U[:, jj])
        return False, f"shifted[{st}; soft: {st_soft}]"

    def predict(
        self, position: ArrayLike, velocity: ArrayLike, plan: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """States θ_1..θ_N [rad] and θ̇_1..θ̇_N [rad/s] (each (N, n_joints)) under ``plan``."""
        u = np.asarray(plan, dtype=float)
        x0 = np.vstack([np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)])
        return self._phi_p @ x0 + self._gam_p @ u, self._phi_v @ x0 + self._gam_v @ u


def _as_joint_list(mpc_joints: Sequence[int] | None, n_joints: int) -> list[int]:
    if mpc_joints is None:
        return list(range(n_joints))
    try:
        joints = [int(i) for i in mpc_joints]
    except TypeError as exc:
        raise ValueError(
            f"mpc_joints must be a sequence of joint indices, got {mpc_joints!r}"
        ) from exc
    if not joints:
        raise ValueError("mpc_joints must not be empty (use the 'linear' smoother instead)")
    if len(set(joints)) != len(joints):
        raise ValueError(f"mpc_joints has duplicates: {joints}")
    bad = [i for i in joints if not 0 <= i < n_joints]
    if bad:
        raise ValueError(f"mpc_joints {bad} out of range for {n_joints} joints")
    return joints


class MPCSmoother(Smoother):
    """The paper's MPC, one condensed QP per joint, on all joints or a subset.

    See the module docstring for the formulation and the fallback. The setpoint of joint ``i`` in
    ``mpc_joints`` is the first planned state ``x_1 = A x_0 + B u_0`` (position [rad], velocity
    [rad/s]) and its acceleration is ``u_0`` [rad/s²], the constant acceleration over the tick
    ending at the setpoint. The next tick starts from that state (``x_cur`` is the previous
    optimal state, as in the paper; the start state given to :meth:`reset` on the first tick).
    The other joints follow the ``linear`` smoother (acceleration reported as zero).

    The reference x̂_k at ``t_k = k Δk`` comes from the waypoints through
    :class:`~dpl_aug_env.smoothing.base.ReferenceTrack` (``reference_interpolation``: ``"linear"``
    or ``"zoh"``, i.e. the re-discretisation with ratio ``alpha = Δk s / Δt``); beyond the
    preview the last waypoint is held. The reference velocity is the finite difference of the
    waypoints (``"finite_difference"``) or the constant ``reference_velocity_value``
    (``"constant"``, as in the paper).

    Parameters
    ----------
    n_joints, control_period, bounds
        See :class:`~dpl_aug_env.smoothing.base.Smoother`. All four bounds are enforced on the MPC
        joints (position and velocity on x_1..x_N, acceleration on u_0..u_{N-1}).
    horizon : int, default 30
        N_m ≥ 1 [ticks].
    S, Q : float, pair or 2x2 array, optional
        Terminal and stage weights on the (position [rad], velocity [rad/s]) error: a scalar ``w``
        means ``w I``, a pair ``(w_θ, w_θ̇)`` a diagonal, or a symmetric PSD 2x2 matrix.
    R1, R2 : float, optional
        Weights ≥ 0 on the input change and on the input [1/(rad/s²)²]; R1 is the smoothing knob.
        The weights are given this one way, as keywords (``--smoother-option R1=1`` on the
        command line); each one not given is :data:`DEFAULT_WEIGHTS`'.
    solver : str, optional
        Any installed qpsolvers backend; default: the first installed of
        :data:`DEFAULT_SOLVER_ORDER`.
    solver_options : mapping, optional
        Passed through to the backend (over :data:`DEFAULT_SOLVER_OPTIONS`).
    reference_interpolation : {"linear", "zoh"}, default "linear"
    reference_velocity : {"finite_difference", "constant"}, default "finite_difference"
    reference_velocity_value : float, default 0.0
        The constant reference velocity [rad/s] for ``reference_velocity="constant"``.
    mpc_joints : sequence of int, optional
        Joints handled by the MPC (default: all); e.g. ``range(5)`` for the paper's set-up.
    warm_start : bool, default True
        Warm-start backends that accept it with the shifted previous plan.
    soft_penalty, feasibility_tol, force_qp, terminal_braking
        See :class:`CondensedMPC`; ``terminal_braking=True`` keeps a run that starts inside the
        bounds free of fallbacks.
    """

    name = "mpc"

    def __init__(
        self,
        n_joints: int,
        control_period: float = 0.005,
        bounds: JointBounds | None = None,
        *,
        horizon: int = 30,
        S: ArrayLike | None = None,
        Q: ArrayLike | None = None,
        R1: ArrayLike | None = None,
        R2: ArrayLike | None = None,
        solver: str | None = None,
        solver_options: Mapping[str, Any] | None = None,
        reference_interpolation: str = "linear",
        reference_velocity: str = "finite_difference",
        reference_velocity_value: float = 0.0,
        mpc_joints: Sequence[int] | None = None,
        warm_start: bool = True,
        soft_penalty: float = 1e6,
        feasibility_tol: float = 1e-5,
        force_qp: bool = False,
        terminal_braking: bool = False,
    ) -> None:
        super().__init__(n_joints, control_period, bounds)
        self._set_reference_options(
            reference_interpolation, reference_velocity, reference_velocity_value
        )
        given = {"S": S, "Q": Q, "R1": R1, "R2": R2}
        self.weights = MPCWeights.from_options(
            **{
                key: DEFAULT_WEIGHTS[key] if value is None else value
                for key, value in given.items()
            }
        )
        self._set_joints(mpc_joints)
        self.mpc = CondensedMPC(
            self.bounds.subset(self.mpc_joints),
            horizon,
            self.control_period,
            self.weights,
            solver=solver,
            solver_options=solver_options,
            warm_start=warm_start,
            soft_penalty=soft_penalty,
            feasibility_tol=feasibility_tol,
            force_qp=force_qp,
            terminal_braking=terminal_braking,
        )
        self.horizon = self.mpc.horizon
        self.solver = self.mpc.solver

    def _set_reference_options(
        self, interpolation: str, velocity: str, velocity_value: float
    ) -> None:
        """Check and keep how the reference is interpolated and its velocity made."""
        if interpolation not in ("linear", "zoh"):
            raise ValueError(
                f"reference_interpolation must be 'linear' or 'zoh', got {interpolation!r}"
            )
        if velocity not in ("finite_difference", "constant"):
            raise ValueError(
                f"reference_velocity must be 'finite_difference' or 'constant', got {velocity!r}"
            )
        v_const = float(velocity_value)
        if not math.isfinite(v_const):
            raise ValueError(f"reference_velocity_value must be finite, got {v_const}")
        self.reference_interpolation = interpolation
        self.reference_velocity = velocity
        self.reference_velocity_value = v_const

    def _set_joints(self, mpc_joints: Sequence[int] | None) -> None:
        """Split the joints into the MPC's and the linear ones; keep the MPC joints' bounds."""
        self.mpc_joints = _as_joint_list(mpc_joints, self.n_joints)
        self._mj = np.asarray(self.mpc_joints, dtype=int)
        self._all = self.mpc_joints == list(range(self.n_joints))
        self._lin = np.setdiff1d(np.arange(self.n_joints), self._mj)
        b = self.bounds.subset(self.mpc_joints)
        self._pmin, self._pmax = b.position_min, b.position_max
        self._vmax, self._neg_vmax = b.velocity_max, -b.velocity_max
        self._grid_pos: FloatArray = np.zeros((0, len(self.mpc_joints)))
        self._grid_vel: FloatArray = np.zeros((0, len(self.mpc_joints)))

    def stats_summary(self) -> dict[str, float | int | str]:
        """:meth:`Smoother.stats_summary` plus ``solver_errors`` and ``solver_warnings``.

        ``solver_errors`` counts the backend calls that raised, ``solver_warnings`` the
        warnings the backend gave (e.g. OSQP's "maximum iterations reached"), since the last
        reset; the first of each is reported once per smoother, as a ``RuntimeWarning``.
        """
        return {
            **super().stats_summary(),
            "solver_errors": self.mpc.solver_errors,
            "solver_warnings": self.mpc.solver_warnings,
        }

    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        self.mpc.reset()
        z = self.mpc.z
        z[0] = position[self._mj]
        z[1] = velocity[self._mj]
        self.mpc.z_u_prev[:] = 0.0
        if self.reference_velocity == "constant":
            self.mpc.z_ref_vel[:] = self.reference_velocity_value
        self._zeros = np.zeros(self.n_joints)
        self._load_grid(0)

    def _on_reference(self) -> None:
        self._load_grid(0)

    def _load_grid(self, need: int) -> None:
        """Cache the reference grid of the MPC joints, at least ``need`` rows long."""
        length = max(need, self._ref.ticks_per_interval() + self.horizon)
        pos, vel = self._ref.grid(length, self.reference_interpolation)
        if self._all:
            self._grid_pos, self._grid_vel = pos, vel
        else:
            self._grid_pos, self._grid_vel = pos[:, self._mj], vel[:, self._mj]

    def _tick(self) -> Setpoint:
        k = self._ref.ticks
        n = self.horizon
        if k - 1 + n > self._grid_pos.shape[0]:
            self._load_grid(k - 1 + n)
        mpc = self.mpc
        mpc.z_ref_pos[:] = self._grid_pos[k - 1 : k - 1 + n]
        if self.reference_velocity == "finite_difference":
            mpc.z_ref_vel[:] = self._grid_vel[k - 1 : k - 1 + n]
        mpc.solve_z()
        h = self.control_period
        z = mpc.z
        u0 = mpc.U[0]
        theta = z[0] + h * z[1] + (0.5 * h * h) * u0
        vel = z[1] + h * u0
        np.clip(theta, self._pmin, self._pmax, out=theta)
        np.clip(vel, self._neg_vmax, self._vmax, out=vel)
        if mpc.fallback_joints:
            # A clipped position sits on its bound: no velocity may point out of the box, or the
            # next tick starts from an infeasible state again.
            vel[(theta >= self._pmax) & (vel > 0)] = 0.0
            vel[(theta <= self._pmin) & (vel < 0)] = 0.0
        z[0] = theta
        z[1] = vel
        mpc.z_u_prev[:] = u0
        self._tick_n_qp = len(mpc.qp_joints) + len(mpc.fallback_joints)
        self._tick_status = mpc.status
        self._tick_fallback = bool(mpc.fallback_joints)
        if self._all:
            return Setpoint(theta, vel, u0.copy())
        lin_pos, lin_vel = self._ref.grid(max(k, self._ref.ticks_per_interval()), "linear")
        position = self.bounds.clip_position(lin_pos[k - 1])
        velocity = lin_vel[k - 1].copy()
        acceleration = self._zeros.copy()
        position[self._mj] = theta
        velocity[self._mj] = vel
        acceleration[self._mj] = u0
        return Setpoint(position, velocity, acceleration)
