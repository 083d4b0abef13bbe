"""Obstacle avoidance in the space of fPC weights: cost (17) and its minimisation.

Decision vector for ``M`` components: ``x = (q_bar, alpha_1, ..., alpha_M)``,
7 (M + 1) entries (``alpha_i`` the 7 weights of component ``i``), so adding a
component appends 7 zeros to a warm start.

Cost (17), with a ridge term on the weights of components 2.. (not in the
paper; ``plan.weight_reg``, 1e-4 by default, 0 gives the paper's cost):

.. math::

    J(x) = \\|q(0) - q_0\\|^2 + \\|q(t'_{fin}) - q_{fin}\\|^2 + \\rho P(q, P_O)
           + \\lambda \\sum_{i \\ge 2} \\|\\alpha_i\\|^2

in rad^2 (``rho`` in rad^2 mm^2, ``P`` in 1/mm^2). Why the ridge: once a
component beyond the first is enrolled, the start/goal term leaves 7 weights
free, and ``1/m^2`` keeps decreasing with distance, so without it the optimum
pushes the arm as far from the obstacle as the joint ranges allow: fast
motions that are still moving at the goal. The ridge keeps those weights
small unless the obstacle term needs them.

Variants (``plan.variant``):

* ``penalty``: eq. (17) as the paper writes it; start and goal are soft.
* ``exact``: ``q(0)`` and ``q(t'_fin)`` are linear in ``x`` (``A x = b``, 14
  equations), so the search runs in the null space of ``A``:
  ``x = x_p + N z`` with ``N`` an orthonormal null-space basis. Then ``M = 1``
  is exactly the closed form (no freedom) and each further component adds 7
  free weights for avoidance; start and goal are met to rounding.

Joint limits ``D_q`` (beyond the paper): ``lo <= q(t_k) <= hi`` at ``n_limit``
sample times is linear in ``x``; it is imposed as one smooth (soft-max)
inequality per joint and bound, see :meth:`PlanProblem.limit_constraint`.

Methods (``plan.method``): ``trust-constr`` (scipy's interior-point /
trust-region SQP, the counterpart of the paper's ``fmincon`` interior point)
or ``slsqp`` (sequential least squares QP; far less Python overhead per
iteration, so the default for speed). Both receive the analytic gradient.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import BFGS, NonlinearConstraint, minimize

from pipeline.config.plan import Method, PlanConfig, Variant
from pipeline.core.arm.geometry import N_JOINTS, ArmGeometry
from pipeline.core.motion.trajectory import BasisInterpolant
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.free_motion import FreeMotion
from pipeline.stages.plan.obstacles import ObstacleField

#: The variants a solve runs (``plan.variant=all`` selects both).
VARIANTS = tuple(v for v in Variant if v != Variant.all)


@dataclass
class PlanProblem:
    """One planning scenario, with the basis precomputed at the planner's samples.

    Attributes
    ----------
    interpolant : BasisInterpolant
    duration_s : float
        ``t'_fin``.
    q0, q_fin : array, shape (7,)
        Start and goal (rad).
    obstacles : ObstacleField
    geometry : ArmGeometry
    rho : float
        Obstacle weight of eq. (17) (rad^2 mm^2).
    weight_reg : float
        Ridge weight ``lambda`` on components 2.. (rad^2).
    rest_weight : float
        Weight of ``||dq/du (u = 1)||^2``, the squared goal speed in units of
        normalised time (beyond the paper; 0 turns it off): makes the motion
        arrive at rest, which a basis window ending mid-task does not give
        with the linear time map. With the minimum-jerk time map
        (``plan.time_warp``, the default on a cropped window) the goal speed
        is zero by construction and this term vanishes.
    joint_limits : array, shape (7, 2), or None
        ``D_q`` (rad); None: unconstrained.
    n_eval : int
        Samples of the trajectory on which the potential is evaluated.
    n_limit : int
        Samples on which the joint limits are imposed.
    n_check : int
        Samples of the dense check that decides whether a solution is good
        enough (Algorithm 1's stopping test).
    offset_alpha : array, shape (7, K), or None
        Weights of the closed form's fallback joints, kept as a fixed offset.

    Notes
    -----
    :meth:`from_config` takes the numbers from the ``plan`` options.
    """

    interpolant: BasisInterpolant
    duration_s: float
    q0: FloatArray
    q_fin: FloatArray
    obstacles: ObstacleField
    geometry: ArmGeometry
    rho: float
    weight_reg: float
    rest_weight: float
    joint_limits: FloatArray | None
    n_eval: int
    n_limit: int
    n_check: int
    offset_alpha: FloatArray | None = None  # (7, K) frozen fallback weights, or None
    u_eval: FloatArray = field(init=False)
    G: FloatArray = field(init=False)  # (7, 1+s, m) basis at u_eval
    off: FloatArray = field(init=False)  # (7, m) S_0 + frozen offset
    e0: FloatArray = field(init=False)  # (7, 1+s) basis at u = 0
    e1: FloatArray = field(init=False)
    off0: FloatArray = field(init=False)  # (7,) offset at u = 0
    off1: FloatArray = field(init=False)
    G_lim: FloatArray = field(init=False)
    off_lim: FloatArray = field(init=False)
    G_check: FloatArray = field(init=False)
    off_check: FloatArray = field(init=False)
    scale: float = field(init=False)
    v1: FloatArray = field(init=False)  # (7, 1+s) basis u-derivatives at u = 1
    voff1: FloatArray = field(init=False)  # (7,) offset u-derivative at u = 1

    def __post_init__(self) -> None:
        self.q0 = np.asarray(self.q0, dtype=float)
        self.q_fin = np.asarray(self.q_fin, dtype=float)
        self.u_eval = np.linspace(0.0, 1.0, self.n_eval)
        self.G = self.interpolant.evaluate(self.u_eval)
        ends = self.interpolant.evaluate(np.array([0.0, 1.0]))
        self.e0, self.e1 = ends[:, :, 0], ends[:, :, 1]
        u_lim = np.linspace(0.0, 1.0, self.n_limit)
        self.G_lim = self.interpolant.evaluate(u_lim)
        self.off = self._offset(self.G)
        self.off_lim = self._offset(self.G_lim)
        self.G_check = self.interpolant.evaluate(np.linspace(0.0, 1.0, self.n_check))
        self.off_check = self._offset(self.G_check)
        off_ends = self._offset(ends)
        self.off0, self.off1 = off_ends[:, 0], off_ends[:, 1]
        v_end = self.interpolant.evaluate(np.array([1.0]), 1)  # (7, 1+s, 1)
        self.v1 = v_end[:, :, 0]
        self.voff1 = self._offset(v_end)[:, 0]
        # Cost scale: the potential at contact, so the scaled cost is O(1).
        ref = self.rho * float(np.sum(1.0 / self.obstacles.radii_mm**2)) if self.obstacles.n else 0.0
        self.scale = ref if ref > 0 else 1.0

    @classmethod
    def from_config(
        cls,
        settings: PlanConfig,
        interpolant: BasisInterpolant,
        q0: FloatArray,
        q_fin: FloatArray,
        obstacles: ObstacleField,
        geometry: ArmGeometry,
        joint_limits: FloatArray,
        offset_alpha: FloatArray | None = None,
    ) -> PlanProblem:
        """The problem with ``plan.duration_s``, ``rho``, ``weight_reg``, ``rest_weight``, ``n_eval``,
        ``n_limit``, ``n_output`` (the dense check) and ``joint_limits`` (on: ``joint_limits`` (7, 2) rad)."""
        return cls(
            interpolant, settings.duration_s, q0, q_fin, obstacles, geometry, rho=settings.rho,
            weight_reg=settings.weight_reg, rest_weight=settings.rest_weight,
            joint_limits=joint_limits if settings.joint_limits else None,
            n_eval=settings.n_eval, n_limit=settings.n_limit, n_check=settings.n_output, offset_alpha=offset_alpha,
        )

    def _offset(self, G: FloatArray) -> FloatArray:
        off = G[:, 0].copy()
        if self.offset_alpha is not None:
            K = self.offset_alpha.shape[1]
            off += np.einsum("jk,jkm->jm", self.offset_alpha, G[:, 1 : 1 + K])
        return off

    @property
    def s_max(self) -> int:
        """Components the basis offers (the most Algorithm 1 can enrol)."""
        return self.interpolant.n_components

    # -- the linear maps -------------------------------------------------------------------
    @staticmethod
    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``x`` -> ``q_bar`` (7,), ``alpha`` (7, M)."""
        return x[:N_JOINTS], x[N_JOINTS:].reshape(-1, N_JOINTS).T

    @staticmethod
    def pack(q_bar: FloatArray, alpha: FloatArray) -> FloatArray:
        """``q_bar`` (7,), ``alpha`` (7, M) -> ``x`` (7 (M + 1),), the inverse of :meth:`unpack`."""
        return np.concatenate([q_bar, alpha.T.ravel()])

    def samples(self, x: FloatArray) -> FloatArray:
        """q at the evaluation samples, shape (n_eval, 7)."""
        q_bar, alpha = self.unpack(x)
        M = alpha.shape[1]
        return (self.off + q_bar[:, None] + np.einsum("jk,jkm->jm", alpha, self.G[:, 1 : 1 + M])).T

    def dense_samples(self, x: FloatArray) -> FloatArray:
        """q at the ``n_check`` samples of the dense check, shape (n_check, 7)."""
        q_bar, alpha = self.unpack(x)
        M = alpha.shape[1]
        return (self.off_check + q_bar[:, None] + np.einsum("jk,jkm->jm", alpha, self.G_check[:, 1 : 1 + M])).T

    def endpoint_matrix(self, M: int) -> tuple[FloatArray, FloatArray]:
        """``A`` (14, 7(M+1)) and ``b`` (14,) with ``A x = b`` iff start and goal are met."""
        A = np.zeros((2 * N_JOINTS, N_JOINTS * (M + 1)))
        eye = np.eye(N_JOINTS)
        A[:N_JOINTS, :N_JOINTS] = eye
        A[N_JOINTS:, :N_JOINTS] = eye
        for k in range(M):
            cols = slice(N_JOINTS * (k + 1), N_JOINTS * (k + 2))
            A[:N_JOINTS, cols] = np.diag(self.e0[:, 1 + k])
            A[N_JOINTS:, cols] = np.diag(self.e1[:, 1 + k])
        b = np.concatenate([self.q0 - self.off0, self.q_fin - self.off1])
        return A, b

    def limit_matrix(self, M: int) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """``D``, ``lo``, ``hi`` with ``lo <= D x <= hi`` iff q within D_q at the limit samples."""
        if self.joint_limits is None:
            return None
        m = self.G_lim.shape[2]
        D = np.zeros((m, N_JOINTS, N_JOINTS * (M + 1)))
        idx = np.arange(N_JOINTS)
        D[:, idx, idx] = 1.0
        for k in range(M):
            D[:, idx, N_JOINTS * (k + 1) + idx] = self.G_lim[:, 1 + k].T
        lo = self.joint_limits[:, 0][None, :] - self.off_lim.T
        hi = self.joint_limits[:, 1][None, :] - self.off_lim.T
        return D.reshape(m * N_JOINTS, -1), lo.ravel(), hi.ravel()

    def limit_constraint(self, M: int, *, margin: float, tau: float = 0.005):
        """Joint limits as 14 smooth inequalities ``c(x) >= 0`` (2 per joint), or None.

        ``c_j = -smax_k(q_j(t_k) - hi_j)`` and ``-smax_k(lo_j - q_j(t_k))``,
        with ``smax`` the log-sum-exp soft maximum of temperature ``tau``
        (rad), which is never below the true maximum: one constraint per
        joint and bound instead of one per sample keeps the QP subproblems
        small, and it errs on the safe side. ``margin`` (rad) shrinks the
        ranges. Returns ``(fun, jac)``.
        """
        lim = self.limit_matrix(M)
        if lim is None:
            return None
        D, lo, hi = lim
        m = D.shape[0] // N_JOINTS
        D3 = D.reshape(m, N_JOINTS, -1)
        lo = lo.reshape(m, N_JOINTS) + margin
        hi = hi.reshape(m, N_JOINTS) - margin

        def _parts(x):
            q = D3 @ x  # (m, 7)
            g = np.concatenate([q - hi, lo - q], axis=1)  # (m, 14), each <= 0 wanted
            gmax = g.max(axis=0)
            e = np.exp((g - gmax) / tau)
            s = e.sum(axis=0)
            return gmax + tau * np.log(s), e / s

        def fun(x):
            return -_parts(x)[0]

        def jac(x):
            w = _parts(x)[1]  # (m, 14)
            J = np.einsum("kj,kjn->jn", w[:, :N_JOINTS], D3)
            J2 = -np.einsum("kj,kjn->jn", w[:, N_JOINTS:], D3)
            return -np.vstack([J, J2])

        return fun, jac

    # -- cost (17) -------------------------------------------------------------------------
    def endpoint_errors(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``q(0) - q_0`` and ``q(t'_fin) - q_fin``, shape (7,) each, rad."""
        q_bar, alpha = self.unpack(x)
        M = alpha.shape[1]
        r0 = q_bar + self.off0 + np.einsum("jk,jk->j", alpha, self.e0[:, 1 : 1 + M]) - self.q0
        r1 = q_bar + self.off1 + np.einsum("jk,jk->j", alpha, self.e1[:, 1 : 1 + M]) - self.q_fin
        return r0, r1

    def cost(self, x: FloatArray, *, gradient: bool = True,
             endpoint_term: bool = True) -> tuple[float, FloatArray | None]:
        """Cost (17) (+ ridge) in rad^2, and its gradient with respect to ``x``."""
        q_bar, alpha = self.unpack(x)
        M = alpha.shape[1]
        Q = self.samples(x)
        P, dPdQ, _ = self.obstacles.potential(Q, self.geometry, gradient=gradient)
        r0, r1 = self.endpoint_errors(x)
        E = float(r0 @ r0 + r1 @ r1) if endpoint_term else 0.0
        reg = self.weight_reg * float(np.sum(alpha[:, 1:] ** 2))
        rv = self.end_speed_u(x) if self.rest_weight > 0 else None
        rest = self.rest_weight * float(rv @ rv) if rv is not None else 0.0
        f = E + self.rho * P + reg + rest
        if not gradient:
            return f, None
        assert dPdQ is not None  # the potential was evaluated with its gradient
        g_qbar = self.rho * dPdQ.sum(axis=0)
        g_alpha = self.rho * np.einsum("mj,jkm->kj", dPdQ, self.G[:, 1 : 1 + M])  # (M, 7)
        if endpoint_term:
            g_qbar = g_qbar + 2.0 * (r0 + r1)
            g_alpha = g_alpha + 2.0 * (r0[None, :] * self.e0[:, 1 : 1 + M].T + r1[None, :] * self.e1[:, 1 : 1 + M].T)
        if M > 1:
            g_alpha[1:] += 2.0 * self.weight_reg * alpha[:, 1:].T
        if rv is not None:
            g_alpha += 2.0 * self.rest_weight * rv[None, :] * self.v1[:, 1 : 1 + M].T
        return f, np.concatenate([g_qbar, g_alpha.ravel()])

    def end_speed_u(self, x: FloatArray) -> FloatArray:
        """``dq/du`` at the goal (rad per unit normalised time; ``q'(t'_fin) t'_fin``), shape (7,)."""
        _, alpha = self.unpack(x)
        M = alpha.shape[1]
        return self.voff1 + np.einsum("jk,jk->j", alpha, self.v1[:, 1 : 1 + M])

    def initial_x(self, free: FreeMotion, M: int) -> FloatArray:
        """The closed form as a decision vector for ``M`` components (fallback weights frozen)."""
        alpha = np.zeros((N_JOINTS, M))
        if self.offset_alpha is None:
            K = min(M, free.alpha.shape[1])
            alpha[:, :K] = free.alpha[:, :K]
        else:  # fallback joints' weights are in the offset; the others use component 1
            alpha[:, 0] = np.where(free.fallback, 0.0, free.alpha[:, 0])
        return self.pack(free.q_bar, alpha)


@dataclass
class SolveResult:
    """One local solve for a fixed ``M``."""

    x: FloatArray
    M: int
    cost: float  # cost (17) (+ ridge), rad^2
    n_evaluations: int
    success: bool
    message: str
    runtime_s: float


def extend(x: FloatArray, M_new: int) -> FloatArray:
    """Warm start for more components: pad the new weights with zeros."""
    n_new = N_JOINTS * (M_new + 1)
    return np.concatenate([x, np.zeros(n_new - x.size)])


def solve(problem: PlanProblem, x_init: FloatArray, variant: str, settings: PlanConfig) -> SolveResult:
    """Minimise cost (17) for ``M = x_init.size / 7 - 1`` components from ``x_init``.

    Parameters
    ----------
    problem : PlanProblem
    x_init : array, shape (7 (M + 1),)
        Warm start.
    variant : Variant
        ``penalty`` (eq. 17 as printed) or ``exact`` (start/goal as equality
        constraints, search in their null space).
    settings : PlanConfig
        The optimiser's options: ``method`` (``slsqp`` or ``trust-constr``),
        ``max_iter``, ``tol`` (on the scaled cost: SLSQP ``ftol``;
        trust-constr ``gtol``/``xtol``) and ``limit_margin_rad`` (the joint
        ranges shrunk by this much in the optimisation: they are imposed on
        samples, the margin covers the motion between them).
    """
    method, max_iter, tol = settings.method, settings.max_iter, settings.tol
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {[str(v) for v in VARIANTS]}, got {variant!r}")
    if method not in tuple(Method):
        raise ValueError(f"method must be one of {[str(m) for m in Method]}, got {method!r}")
    start = time.perf_counter()
    M = x_init.size // N_JOINTS - 1
    x_init = np.asarray(x_init, dtype=float)
    scale = problem.scale
    lim = problem.limit_constraint(M, margin=settings.limit_margin_rad)
    n_eval = [0]
    if variant == Variant.exact:
        A, b = problem.endpoint_matrix(M)
        x_p = x_init + np.linalg.lstsq(A, b - A @ x_init, rcond=1e-10)[0]
        N = null_space(A, rcond=1e-10)
        if N.shape[1] == 0:
            f, _ = problem.cost(x_p, gradient=False)
            return SolveResult(x_p, M, f, 1, True, "no free weights (closed form)", time.perf_counter() - start)

        def fun(z):
            n_eval[0] += 1
            f, g = problem.cost(x_p + N @ z, endpoint_term=False)
            return f / scale, (N.T @ g) / scale

        z0 = np.zeros(N.shape[1])
        lim_z = None
        if lim is not None:
            cf, cj = lim
            lim_z = (lambda z: cf(x_p + N @ z), lambda z: cj(x_p + N @ z) @ N)
        z, ok, msg = _minimize(fun, z0, lim_z, method, max_iter, tol)
        x = x_p + N @ z
    else:
        # Precondition: in w with x = x_init + T w, T = [V_r diag(sqrt(scale) / s), N] from the
        # SVD A = U diag(s) V_r^T of the endpoint map, the scaled endpoint term is ||r / sqrt(scale)
        # + U w_r||^2 (unit curvature) and the null-space part w_n only moves the potential. Without
        # it the endpoint term is ~1/scale times stiffer than the potential and BFGS crawls.
        A, _ = problem.endpoint_matrix(M)
        _, sv, Vt = np.linalg.svd(A, full_matrices=True)
        rank = int(np.sum(sv > 1e-10 * sv[0]))
        T = Vt.T.copy()
        T[:, :rank] *= np.sqrt(scale) / sv[:rank]

        def fun(w):
            n_eval[0] += 1
            f, g = problem.cost(x_init + T @ w)
            return f / scale, (T.T @ g) / scale

        lim_w = None
        if lim is not None:
            cf, cj = lim
            lim_w = (lambda w: cf(x_init + T @ w), lambda w: cj(x_init + T @ w) @ T)
        w, ok, msg = _minimize(fun, np.zeros(x_init.size), lim_w, method, max_iter, tol)
        x = x_init + T @ w
    f, _ = problem.cost(x, gradient=False)
    return SolveResult(x, M, f, n_eval[0], ok, msg, time.perf_counter() - start)


def _minimize(fun, x0, lim, method, max_iter, tol):
    """Run scipy's optimiser with the smooth inequality constraints ``lim = (c, dc/dx)``, ``c >= 0``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if method == Method.slsqp:
            cons = [] if lim is None else [{"type": "ineq", "fun": lim[0], "jac": lim[1]}]
            res = minimize(fun, x0, jac=True, method="SLSQP", constraints=cons,
                           options={"maxiter": max_iter, "ftol": tol})
        else:
            cons = [] if lim is None else [NonlinearConstraint(lim[0], 0.0, np.inf, jac=lim[1], hess=BFGS())]
            res = minimize(fun, x0, jac=True, method="trust-constr", hess=BFGS(), constraints=cons,
                           options={"maxiter": max_iter, "gtol": tol, "xtol": tol})
    x = res.x
    if not np.all(np.isfinite(x)):
        return x0, False, f"optimiser returned non-finite weights ({res.message})"
    return x, bool(res.success), str(res.message)
