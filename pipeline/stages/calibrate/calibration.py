"""Per-subject calibration of the marker model (paper eq. 1-2).

.. math::

    (q^*, p_G^*) = \\arg\\min_{q_k \\in D_q,\\; p_G \\in D_p}
    \\frac12 \\sum_{k=1}^{N_p} r_k^T r_k, \\qquad r_k = y_k - f(q_k, p_G)

solved with :func:`scipy.optimize.least_squares` (trust-region reflective,
which handles the box bounds ``D_q`` and ``D_p``) on the stacked unknowns
``z = (p_G, q_1, ..., q_{N_p})``. The residual is coded as ``f - y`` (same
cost), so its Jacobian is the model's own, analytic and structured: a dense
column block ``df/dp`` (:meth:`MarkerModel.jacobian_params`) beside a
block-diagonal ``df/dq_k`` (:meth:`MarkerModel.jacobian_q`), assembled as a
dense matrix because it is small (``48 N_p`` rows, ``14 + 7 N_p`` columns:
480 x 84 by default, small enough for the exact SVD-based trust-region step;
a sparse/iterative solver would pay off only for much larger ``N_p``).
Occluded markers drop out of the residual (their rows are removed, not
zero-filled).

Choices the paper leaves open, made here:

* ``D_p`` is a box ``p_0 +- deviation`` around the first estimate ``p_0``
  (per-parameter deviations are config keys);
* the ``N_p`` frames are equally spaced over the subject's frames in which
  every support shows at least three markers (a frame without one of the
  supports says nothing about that support's parameters);
* the start poses come from the closed-form support fit
  (:func:`pipeline.core.markers.chain.pose_from_supports`) under ``p_0``;
* an optional robust loss (``soft_l1``, scale ``f_scale_mm``) keeps a ghost
  marker in one of the frames from biasing the parameters;
* the reported residual RMS is over the inlier samples (within
  ``outlier_mm`` of the fit; outliers are counted), so a ghost that the robust
  loss ignored does not fail the subject;
* if the fit ends above ``max_residual_mm``, with more than
  ``max_outlier_fraction`` of its samples outliers, or without the optimiser
  meeting a tolerance, it is restarted from perturbed parameters (seeded),
  keeping the best; a subject that still breaks one of these rules is
  rejected with the rules it breaks (:func:`verdict`; the identify stage skips
  it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeResult, least_squares
from threadpoolctl import threadpool_limits

from pipeline.config.calibrate import CalibrateConfig
from pipeline.core.arm.geometry import N_JOINTS
from pipeline.core.markers.chain import MarkerChain, full_support_frames, pose_from_supports, support_counts
from pipeline.core.markers.models import SUPPORTS, MarkerModel
from pipeline.core.vocabulary.types import FloatArray

#: A parameter this close to its D_p bound, as a share of the bound's width, is at the bound.
BOUND_TOLERANCE = 1e-3


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of one subject's calibration.

    Attributes
    ----------
    params : array, shape (n_params,)
        Calibrated ``p_G``.
    q_rad : array, shape (N_p, 7)
        Poses of the calibration frames.
    frames : array of int, shape (N_p,)
        Indices of the calibration frames in the stacked frames.
    residual_rms_mm : float
        RMS distance between measured and predicted markers over the inlier samples.
    n_residuals : int
        Marker samples in the fit.
    n_outliers : int
        Samples further than ``outlier_mm`` from the fit.
    converged : bool
        The fit is accepted: the optimiser stopped on a tolerance, the residual
        is within ``max_residual_mm`` and outliers are within ``max_outlier_fraction``.
    status : str
        The optimiser's message (and the restart count).
    at_bounds : tuple of str
        Parameters within :data:`BOUND_TOLERANCE` of a ``D_p`` bound (a sign the bound is too tight).
    nfev : int
    optimiser_converged : bool
        The optimiser stopped on one of its tolerances (not on ``max_nfev``).
    sample_residual_mm : array, shape (N_p, m)
        Distance between measured and predicted marker at each calibration
        frame, NaN where the marker is not visible.
    lower_p, upper_p : array, shape (n_params,)
        ``D_p``.
    """

    params: FloatArray
    q_rad: FloatArray
    frames: np.ndarray
    residual_rms_mm: float
    n_residuals: int
    n_outliers: int
    converged: bool
    status: str
    at_bounds: tuple[str, ...]
    nfev: int
    optimiser_converged: bool = True
    sample_residual_mm: FloatArray | None = None
    lower_p: FloatArray | None = None
    upper_p: FloatArray | None = None

    @property
    def outlier_fraction(self) -> float:
        """Share of the fit's marker samples that are outliers."""
        return self.n_outliers / max(self.n_residuals, 1)


def verdict(result: CalibrationResult, settings: CalibrateConfig) -> list[str]:
    """The acceptance rules a fit breaks, each with its measured value, its limit and its key (empty: accepted).

    The rules: the optimiser met a tolerance within ``calibrate.max_nfev``
    evaluations (else it did not converge); the inlier residual RMS is within
    ``calibrate.max_residual_mm``; the outliers (samples further than
    ``calibrate.outlier_mm`` from the fit) are within
    ``calibrate.max_outlier_fraction`` of the samples.
    """
    optimiser_ok, rms_ok, outliers_ok = _rules(result.optimiser_converged, result.residual_rms_mm,
                                               result.n_outliers, result.n_residuals, settings)
    broken = []
    if not optimiser_ok:
        broken.append(f"did not converge: the optimiser met no tolerance within calibrate.max_nfev={settings.max_nfev} "
                      f"evaluations per attempt ({result.status})")
    if not rms_ok:
        broken.append(f"residual RMS {result.residual_rms_mm:.2f} mm above the limit {settings.max_residual_mm:g} mm "
                      "(calibrate.max_residual_mm)")
    if not outliers_ok:
        broken.append(f"outliers {100 * result.outlier_fraction:.1f} % > {100 * settings.max_outlier_fraction:g} % "
                      f"(calibrate.max_outlier_fraction): {result.n_outliers} of {result.n_residuals} marker samples "
                      f"further than calibrate.outlier_mm={settings.outlier_mm:g} mm from the fit")
    return broken


def _rules(optimiser_converged: bool, rms: float, n_out: int, n_samples: int,
           settings: CalibrateConfig) -> tuple[bool, bool, bool]:
    """Whether a fit meets each rule of :func:`verdict`: the optimiser, the residual RMS, the outlier share."""
    return (bool(optimiser_converged), bool(rms <= float(settings.max_residual_mm)),
            bool(n_out <= float(settings.max_outlier_fraction) * max(n_samples, 1)))


def _accepted(sol_status: int, rms: float, n_out: int, n_samples: int, settings: CalibrateConfig) -> bool:
    """The rules of :func:`verdict` on one attempt's outcome (``sol_status`` > 0: the optimiser converged)."""
    return all(_rules(sol_status > 0, rms, n_out, n_samples, settings))


def choose_frames(markers_mm: FloatArray, n_frames: int, chain: MarkerChain, min_per_support: int = 3) -> np.ndarray:
    """``n_frames`` frame indices equally spaced over the frames that see every support.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        The subject's chest-frame markers (all trials stacked), NaN where missing.
    n_frames : int
    chain : MarkerChain
        Gives each marker's segment.

    Returns
    -------
    array of int, shape (<= n_frames,)
        Fewer if the subject has fewer usable frames.
    """
    ok = np.flatnonzero(full_support_frames(markers_mm, chain, min_per_support))
    if len(ok) == 0:
        return ok
    pick = np.unique(np.linspace(0, len(ok) - 1, min(n_frames, len(ok))).round().astype(int))
    return ok[pick]


def _inlier_rms(residual: FloatArray, outlier_mm: float) -> tuple[float, int]:
    """RMS marker distance over samples within ``outlier_mm``, and the outlier count.

    ``residual`` holds the kept coordinates of every visible marker sample in
    order, so consecutive triples are one sample's (x, y, z).
    """
    d = np.linalg.norm(residual.reshape(-1, 3), axis=1)
    inlier = d <= outlier_mm
    if not inlier.any():
        return float("inf"), int(len(d))
    return float(np.sqrt(np.mean(d[inlier] ** 2))), int((~inlier).sum())


def parameter_bounds(model: MarkerModel, p0: FloatArray, deviation: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``D_p``: the box ``p0 +- deviation``, shape (n_params,) each."""
    deviation = np.broadcast_to(np.asarray(deviation, dtype=float), p0.shape)
    return p0 - deviation, p0 + deviation


def calibrate_subject(
    markers_mm: FloatArray,
    model: MarkerModel,
    p0: FloatArray,
    deviation: FloatArray,
    lower_q: FloatArray,
    upper_q: FloatArray,
    settings: CalibrateConfig,
    *,
    seed: int,
) -> CalibrationResult:
    """Solve eq. 1 for one subject.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        The subject's chest-frame arm markers, all selected trials stacked.
    model : MarkerModel
    p0 : array, shape (n_params,)
        First estimate of the parameters (centre of ``D_p``).
    deviation : array, shape (n_params,)
        Half-widths of ``D_p``.
    lower_q, upper_q : array, shape (7,)
        ``D_q``.
    settings : CalibrateConfig
        ``n_frames`` (``N_p``); ``loss``, ``f_scale_mm`` (robust loss of
        :func:`scipy.optimize.least_squares`; ``linear`` is eq. 1 as written);
        ``max_nfev`` (evaluations per attempt); ``max_residual_mm`` (residual RMS
        above which the fit counts as not converged and is restarted);
        ``outlier_mm`` (marker samples further than this from the fit are
        outliers: ghosts, swaps; counted and left out of the residual RMS, so one
        bad sample does not fail a fit the robust loss already shrugged off);
        ``max_outlier_fraction`` (the most outliers an accepted fit has);
        ``n_restarts`` (extra attempts from perturbed parameters).
    seed : int
        Seed of the perturbations.

    Raises
    ------
    ValueError
        If the subject has no frame that shows every support.
    """
    n_frames, loss, f_scale_mm = int(settings.n_frames), str(settings.loss), float(settings.f_scale_mm)
    max_nfev = int(settings.max_nfev)
    outlier_mm, n_restarts = float(settings.outlier_mm), int(settings.n_restarts)
    p0 = np.asarray(p0, dtype=float)
    lo_p, hi_p = parameter_bounds(model, p0, deviation)
    chain0 = MarkerChain.from_model(model, p0)
    frames = choose_frames(markers_mm, n_frames, chain=chain0)
    if len(frames) == 0:
        sizes = np.bincount(chain0.segment, minlength=len(SUPPORTS))
        seen = np.sum(support_counts(markers_mm, chain0) >= np.minimum(3, sizes), axis=0)
        counts = ", ".join(f"{s} {int(c)}" for s, c in zip(SUPPORTS, seen, strict=True))
        raise ValueError(f"no frame shows at least three markers of every support (frames that show a support's: "
                         f"{counts}, of {len(markers_mm)})")
    y = markers_mm[frames]  # (N, m, 3)
    visible = np.all(np.isfinite(y), axis=-1)  # (N, m)
    rows = np.repeat(visible[..., None], 3, axis=-1).reshape(-1)  # residual rows kept
    n_f, n_p = len(frames), model.n_params
    y_flat = y.reshape(-1)[rows]

    def unpack(z: FloatArray) -> tuple[FloatArray, FloatArray]:
        return z[:n_p], z[n_p:].reshape(n_f, N_JOINTS)

    def residual(z: FloatArray) -> FloatArray:
        p, q = unpack(z)
        return model.predict(q, p).reshape(-1)[rows] - y_flat

    def jacobian(z: FloatArray) -> FloatArray:
        p, q = unpack(z)
        Jp = model.jacobian_params(q, p)  # (N, m, 3, n_p)
        Jq = model.jacobian_q(q, p)  # (N, m, 3, 7)
        J = np.zeros((n_f, model.n_markers, 3, n_p + n_f * N_JOINTS))
        J[..., :n_p] = Jp
        for k in range(n_f):  # block-diagonal pose columns
            J[k, ..., n_p + 7 * k: n_p + 7 * (k + 1)] = Jq[k]
        return J.reshape(-1, J.shape[-1])[rows]

    lo = np.concatenate([lo_p, np.tile(lower_q, n_f)])
    hi = np.concatenate([hi_p, np.tile(upper_q, n_f)])
    rng = np.random.default_rng(seed)
    best: tuple[OptimizeResult, float, int] | None = None
    attempts = 0
    total_nfev = 0
    for attempt in range(1 + max(n_restarts, 0)):
        attempts += 1
        p_start = p0 if attempt == 0 else np.clip(p0 + rng.uniform(-0.5, 0.5, n_p) * (hi_p - lo_p), lo_p, hi_p)
        q_start = pose_from_supports(y, MarkerChain.from_model(model, p_start), lower_q, upper_q)
        z0 = np.clip(np.concatenate([p_start, q_start.reshape(-1)]), lo, hi)
        # One BLAS thread: the matrices are small (a few hundred rows), and
        # threads only contend with the other subjects' workers.
        with threadpool_limits(1):
            sol = least_squares(residual, z0, jac=jacobian, bounds=(lo, hi), method="trf", loss=loss,
                                f_scale=f_scale_mm, x_scale="jac", max_nfev=max_nfev)
        total_nfev += sol.nfev
        rms, n_out = _inlier_rms(sol.fun, outlier_mm)
        if best is None or rms < best[1]:
            best = (sol, rms, n_out)
        if _accepted(sol.status, rms, n_out, int(visible.sum()), settings):
            break
    assert best is not None  # the loop runs at least once
    sol, rms, n_out = best
    p, q = unpack(sol.x)
    span = hi_p - lo_p
    at_bounds = tuple(
        name for name, v, a, b, w in zip(model.param_names, p, lo_p, hi_p, span, strict=True)
        if min(v - a, b - v) <= BOUND_TOLERANCE * w
    )
    converged = _accepted(sol.status, rms, n_out, int(visible.sum()), settings)
    status = f"{sol.message} (attempts: {attempts})"
    sample = np.full(n_f * model.n_markers, np.nan)
    sample[visible.reshape(-1)] = np.linalg.norm(sol.fun.reshape(-1, 3), axis=1)
    return CalibrationResult(
        params=p, q_rad=q, frames=frames, residual_rms_mm=rms, n_residuals=int(visible.sum()), n_outliers=n_out,
        converged=converged, status=status, at_bounds=at_bounds, nfev=total_nfev,
        optimiser_converged=bool(sol.status > 0), sample_residual_mm=sample.reshape(n_f, model.n_markers),
        lower_p=lo_p, upper_p=hi_p,
    )
