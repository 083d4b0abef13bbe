"""Suspect label swaps: markers of one cluster whose mutual distances disagree with its layout.

A cluster (the markers of one segment, three or more) is rigid, so the
distances between its markers are the same in every frame as in its layout
(the static trial's, or a support's drawing). Two labels exchanged in a
recording (or a longer cycle of them) leave every marker where it is but
change which pair of labels each distance belongs to; the layout's distances
then fit the measured ones only after relabelling. For a trial's frames
``k`` and a permutation ``p`` of the cluster's markers (label ``i`` carries
the marker that the layout calls ``p[i]``) the misfit is

.. math::

    e(p) = \\sqrt{\\frac{\\sum_k \\sum_{i<j} (d_{kij} - L_{p_i p_j})^2}{\\sum_k \\sum_{i<j} 1}}

over the pairs visible in frame ``k`` (``d`` measured, ``L`` the layout's
distances). Expanding the square, ``e(p)`` needs only per-pair sums over the
frames (count, sum and sum of squares of ``d``), so every permutation of a
cluster is scored at once from three arrays of one entry per pair, whatever
the trial's length: brute force over up to :data:`MAX_PERMUTED` markers (720
permutations of six) is cheap. A larger cluster permutes its
:data:`MAX_PERMUTED` markers that disagree most.

Only the frames in which some pair's distance is off the layout's by more
than the tolerance are scored, so a swap in part of a trial (a marker
relabelled after an occlusion) is found as well as one throughout it. A
permutation fits when its misfit ``e`` over those frames is within the
tolerance and at most :data:`FIT_RATIO` of the recorded labels' (a skin
cluster that deforms, or a ghost, disagrees too, but no relabelling
explains it). A permutation that maps the layout's distances onto
themselves (a symmetric layout) cannot be told from the identity: such a
swap does not show in the distances, and of equal fits the permutation
that moves the fewest markers is reported.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from pipeline.core.vocabulary.types import FloatArray

#: Most markers whose permutations are tried in one cluster (6! = 720).
MAX_PERMUTED = 6
#: A relabelling fits when it leaves at most this share of the recorded labels' misfit (and at most the tolerance).
FIT_RATIO = 0.5


@dataclass(frozen=True)
class SuspectSwap:
    """A cluster whose measured distances disagree with its layout in some frames of one trial.

    Attributes
    ----------
    permutation : tuple of int, or None
        ``permutation[i]``: the layout marker that label ``i`` carries, over the
        cluster's markers; None if no permutation fits within the tolerance (the
        cluster moved on the skin, a marker fell off, or a ghost).
    n_frames : int
        Frames of the trial in which some pair's distance is off the layout's by more than the tolerance.
    n_frames_total : int
        Frames of the trial that show at least two of the cluster's markers.
    before_mm, after_mm : float
        Distance misfit ``e`` over those frames with the labels as recorded and
        after the permutation (``after_mm`` = the best permutation's, even if it
        does not fit).
    """

    permutation: tuple[int, ...] | None
    n_frames: int
    n_frames_total: int
    before_mm: float
    after_mm: float


def pair_distances(markers_mm: FloatArray) -> FloatArray:
    """Distance of every marker pair ``i < j`` in each frame, shape (n, m (m - 1) / 2), NaN where one is missing.

    Pairs in :func:`numpy.triu_indices` order (offset 1).
    """
    i, j = np.triu_indices(markers_mm.shape[1], 1)
    diff = markers_mm[:, i] - markers_mm[:, j]
    out: FloatArray = np.sqrt(np.einsum("npk,npk->np", diff, diff))
    return out


def frame_misfit_mm(distances_mm: FloatArray, layout_distances_mm: FloatArray) -> FloatArray:
    """Per-frame largest difference of a visible pair's distance from the layout's, shape (n,), NaN without a pair.

    ``distances_mm`` (n, pairs) and ``layout_distances_mm`` (pairs,) as :func:`pair_distances` gives them.
    """
    err = np.abs(distances_mm - layout_distances_mm)
    seen = np.isfinite(err)
    out: FloatArray = np.where(seen.any(axis=1), np.where(seen, err, 0.0).max(axis=1), np.nan)
    return out


def _permutations(m: int, movable: np.ndarray) -> np.ndarray:
    """Every permutation of ``range(m)`` that moves only ``movable`` indices, shape (P, m); the identity first."""
    base = np.arange(m)
    perms = []
    for order in itertools.permutations(movable.tolist()):
        p = base.copy()
        p[movable] = order
        perms.append(p)
    return np.array(perms, dtype=np.intp)


def find_swap(markers_mm: FloatArray, layout_mm: FloatArray, tolerance_mm: float) -> SuspectSwap | None:
    """The label permutation that best fits a cluster's layout in the trial's disagreeing frames.

    Parameters
    ----------
    markers_mm : array, shape (n, m, 3)
        One trial's markers of one cluster (any frame: distances do not depend on it), NaN where missing.
    layout_mm : array, shape (m, 3)
        The cluster's layout, same marker order.
    tolerance_mm : float
        A pair's distance off the layout's by more than this makes a frame disagree; a
        permutation fits with a misfit ``e`` below it (and below :data:`FIT_RATIO` of the recorded one).

    Returns
    -------
    SuspectSwap or None
        None if every frame agrees with the layout (or none shows two markers).
    """
    layout = np.asarray(layout_mm, dtype=float)
    m = len(layout)
    layout_d = pair_distances(layout[None])[0]  # (pairs,)
    d = pair_distances(np.asarray(markers_mm, dtype=float))  # (n, pairs)
    misfit = frame_misfit_mm(d, layout_d)
    seen_frames = np.isfinite(misfit)
    bad = seen_frames & (misfit > tolerance_mm)
    if not bad.any():
        return None
    db = d[bad]  # (k, pairs)
    seen = np.isfinite(db)
    count = seen.sum(axis=0).astype(float)  # per-pair sums over the frames
    s1 = np.where(seen, db, 0.0).sum(axis=0)
    s2 = np.where(seen, db**2, 0.0).sum(axis=0)
    i, j = np.triu_indices(m, 1)
    # The markers that disagree most are the ones to permute.
    with np.errstate(invalid="ignore", divide="ignore"):
        pair_err = np.sqrt(np.maximum(s2 - 2 * layout_d * s1 + count * layout_d**2, 0.0) / count)
    per_marker = np.full((m, m), np.nan)
    per_marker[i, j] = per_marker[j, i] = pair_err
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker never seen: NaN, permuted last
        worst = np.nanmean(per_marker, axis=1)
    movable = np.sort(np.argsort(-np.nan_to_num(worst, nan=-1.0), kind="stable")[:MAX_PERMUTED])
    perms = _permutations(m, movable)  # (P, m)
    full = np.zeros((m, m))
    full[i, j] = full[j, i] = layout_d
    lp = full[perms[:, i], perms[:, j]]  # (P, pairs): layout distance of labels i, j under p
    cost = np.sum(s2 - 2 * lp * s1 + count * lp**2, axis=1)
    rms = np.sqrt(np.maximum(cost, 0.0) / float(count.sum()))
    moved = np.sum(perms != np.arange(m), axis=1)
    # The best fit; of fits equal within a hundredth of the tolerance, the one that moves the fewest markers.
    close = rms <= rms.min() + 0.01 * tolerance_mm
    best = int(np.flatnonzero(close)[np.argmin(moved[close])])
    fits = bool(rms[best] <= min(tolerance_mm, FIT_RATIO * rms[0])) and moved[best] > 0
    return SuspectSwap(
        permutation=tuple(int(v) for v in perms[best]) if fits else None,
        n_frames=int(bad.sum()), n_frames_total=int(seen_frames.sum()),
        before_mm=float(rms[0]), after_mm=float(rms[best]),
    )


def describe_permutation(permutation: tuple[int, ...], names: tuple[str, ...]) -> str:
    """A permutation as its cycles of labels: ``RUAR1<->RUAR3`` (a swap) or ``A->B->C->A`` (a longer cycle).

    ``A->B`` reads: the marker labelled ``A`` is the layout's ``B``. Cycles are
    joined with ``, ``; the identity is ``none``.
    """
    seen: set[int] = set()
    cycles = []
    for start in range(len(permutation)):
        if start in seen or permutation[start] == start:
            continue
        cycle = [start]
        seen.add(start)
        nxt = permutation[start]
        while nxt != start:
            cycle.append(nxt)
            seen.add(nxt)
            nxt = permutation[nxt]
        labels = [names[i] for i in cycle]
        cycles.append(f"{labels[0]}<->{labels[1]}" if len(cycle) == 2 else "->".join([*labels, labels[0]]))
    return ", ".join(cycles) if cycles else "none"
