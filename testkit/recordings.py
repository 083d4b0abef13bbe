"""Recorded lab files written again, changed: in another lab's axes, as TRC, relabelled, a marker dropped or gapped.

The one place the tests turn an existing recording (C3D or TRC, as
:func:`pipeline.stages.synth.formats.read_recording` reads it) into the
variant a test needs. :func:`rewrite_recording` does it for one file,
:func:`rewrite_folder` for every C3D under a folder. The builders that
generate recordings (:mod:`testkit.cluster_lab`, :mod:`testkit.protocols`)
write the project's frame (Z up, Y forward) with their true labels; a test
wanting another lab writes that folder first and rewrites it here.

Units and frames: coordinates stay in mm at the source's rate. ``lab``
names the axes of the lab the output is written in (up, forward, as in a
marker-set file's ``lab:`` block, :func:`pipeline.core.markers.lab_axes.lab_rotation`);
the source is taken as written in the project's frame. Every such rotation
only permutes and negates coordinates, and the source's values are float32
(C3D) or given to 9 significant digits (TRC), so the output holds the same
numbers, turned, bit for bit: every variant of a folder imports to the same
dataset.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.core.markers.lab_axes import lab_rotation
from pipeline.stages.synth.formats import read_recording, write_c3d, write_trc

#: The project's own lab axes (up, forward): a rewrite in these leaves the coordinates as they are.
PROJECT_LAB = ("+z", "+y")
_WRITERS = {".c3d": write_c3d, ".trc": write_trc}


def rewrite_recording(source: Path, dest: Path | None = None, *, lab: tuple[str, str] = PROJECT_LAB,
                      relabel: dict[str, str] | None = None, drop: tuple[str, ...] = (),
                      gap: tuple[str, float] | None = None) -> Path:
    """Write the recording ``source`` again as ``dest`` (default: over ``source``), changed; returns ``dest``.

    Parameters
    ----------
    source : Path
        A C3D or TRC file in the project's frame (mm).
    dest : Path, optional
        Where to write; its suffix (``.c3d`` or ``.trc``) picks the format. Its folder must exist.
    lab : (up, forward)
        The axes of the lab the output is written in; the project's frame leaves the coordinates untouched.
    relabel : dict, optional
        Labels written under other names (source label -> written label; a lab's labelling mistake when it
        is a permutation).
    drop : tuple of str
        Markers (source labels) left out of the output.
    gap : (label, share), optional
        The marker (source label) missing (NaN) from the first ``share`` (0..1) of the frames.
    """
    dest = source if dest is None else dest
    writer = _WRITERS.get(dest.suffix.lower())
    if writer is None:
        raise ValueError(f"{dest}: cannot write a recording as {dest.suffix!r} (.c3d or .trc)")
    rec = read_recording(source)
    names, markers_mm = list(rec.marker_names), rec.markers_mm.copy()  # (n_frames, n_markers, 3)
    if gap is not None:
        markers_mm[: int(gap[1] * len(markers_mm)), names.index(gap[0])] = np.nan
    if drop:
        keep = [i for i, n in enumerate(names) if n not in drop]
        names, markers_mm = [names[i] for i in keep], markers_mm[:, keep]
    if tuple(lab) != PROJECT_LAB:
        to_lab = lab_rotation(*lab).T  # the project's frame -> the lab's
        markers_mm = np.einsum("ij,nmj->nmi", to_lab, markers_mm)
    swap = relabel or {}
    writer(dest, rec.rate_hz, tuple(swap.get(n, n) for n in names), markers_mm)
    return dest


def rewrite_folder(source: Path, dest: Path, *, fmt: str = "c3d", lab: tuple[str, str] = PROJECT_LAB,
                   relabel: dict[str, dict[str, str]] | None = None) -> Path:
    """Every C3D under ``source`` written again under ``dest`` as ``fmt`` (``c3d`` or ``trc``) in a lab of axes
    ``lab`` (:func:`rewrite_recording`); returns ``dest``.

    ``relabel`` maps a file name (as in ``source``) to its labels written under other names. Sub-folders of
    ``source`` are kept; file names get the ``fmt`` suffix.
    """
    for path in sorted(source.rglob("*.c3d")):
        out = (dest / path.relative_to(source)).with_suffix(f".{fmt}")
        out.parent.mkdir(parents=True, exist_ok=True)
        rewrite_recording(path, out, lab=lab, relabel=(relabel or {}).get(path.name))
    return dest
