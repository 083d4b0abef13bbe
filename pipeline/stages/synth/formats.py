"""Read one recorded trial's marker trajectories, whatever the lab's file format.

:func:`read_recording` tells the format from the file's content, not its name,
and returns a :class:`RecordedTrial` (lab frame, mm, NaN where a marker is
missing). Four formats:

**C3D** (bytes 1-2: the parameter block pointer, then ``0x50``). Points
(x, y, z, residual word per point and frame); rate ``POINT:RATE``; labels
``POINT:LABELS`` continued by ``LABELS2``, ``LABELS3``... beyond 255 points, a
``Subject:`` prefix stripped; units ``POINT:UNITS`` (``m``, ``cm`` or ``mm``;
absent means mm) converted to mm. A sample is missing (NaN) if its residual is
negative (the C3D rule for an invalid point) or if its three coordinates are
exactly 0 (what many exporters write for an occluded marker). Analog data,
force plates and the other groups are ignored.

Two readers give the same result. ``ezc3d`` reads any C3D (Intel or DEC
processor, float or scaled-integer data; ezc3d 1.7 refuses MIPS files, which
is then the error), but it builds an object per point
sample: nine tenths of its read time for a trial of 770 frames x 49 markers.
The common case, an Intel file with float data (what Vicon, Qualisys,
OptiTrack and Phase Space export), is read directly: :func:`_c3d_parameters`
walks the parameter section (a list of group and parameter records) for the
header and the ``POINT`` group, and the point block is one ``float32`` array
read with numpy, its analog words skipped. Any other file, or one whose
header and parameters disagree on the point or frame count, goes to ezc3d.
Both readers refuse a cut file: ezc3d reports the frames it could read as the
file's own count, so its result is checked against the header, ``POINT:FRAMES``
and the bytes of point data the file holds (:func:`_check_frames_read`).

**Vicon Nexus "Trajectories" CSV**: line 1 ``Trajectories``, line 2 the frame
rate, line 3 ``Subject:Marker`` names (one every third column from the third),
line 4 ``Frame,Sub Frame,X,Y,Z,...``, line 5 units, data from line 6, an empty
cell for an occluded sample. The data end at the first empty line (a Vicon
export may hold further sections after it).

**OpenSim TRC** (line 1 starts with ``PathFileType``), tab-separated::

    PathFileType    4   (X/Y/Z) trial.trc
    DataRate    CameraRate  NumFrames   NumMarkers  Units   OrigDataRate    OrigDataStartFrame  OrigNumFrames
    150.00  150.00  900 12  mm  150.00  1   900
    Frame#  Time    RSHO            RELB            ...
                    X1  Y1  Z1  X2  Y2  Z2  ...

    1   0.000   127.093 -276.935    354.728 ...

Line 2 holds keywords and line 3 their values (matched by name; ``DataRate``,
``NumMarkers`` and ``Units`` are required, every pair is kept in
:attr:`RecordedTrial.header`, e.g. ``OrigDataStartFrame``). The rate is
``DataRate`` and a frame's time is its index over that rate: the ``Time``
column, often printed to 3 decimals, is only checked against it (within
5 ms plus 1 % of the elapsed time). ``Units`` ``mm`` or ``m`` (converted to
mm). Line 4 names ``NumMarkers`` markers after ``Frame#`` and ``Time`` (each
name is usually followed by two empty cells, which are skipped), line 5
reads ``X1 Y1 Z1 X2 ...``, then, after any empty lines, one row per frame:
``Frame#`` (consecutive integers), ``Time``, three coordinates per marker. An
empty cell (or ``nan``) is a missing sample, and so is every marker after
the end of a row cut short (writers drop a row's trailing empty cells); a
marker sample with any coordinate missing is missing whole. Cells beyond a
row's ``2 + 3 NumMarkers`` must be empty (some writers end each line with a
tab). The data end at the first empty line, and their row count must equal
``NumFrames`` where the header gives it.

**Wide CSV** (this project's plain format), one header line then one line per
frame, no quoting::

    frame,time_s,RSHO1_x_mm,RSHO1_y_mm,RSHO1_z_mm,RUAR1_x_mm,...
    0,0.000000,127.093,-276.935,354.728,,,,...
    1,0.010000,127.102,-276.941,354.731,131.2,-150.8,301.7,...

``frame`` consecutive integers, ``time_s`` in seconds, uniformly spaced (every
step within 1 % of the mean step; the rate is ``1 / mean step``, rounded to
0.001 Hz), then three columns ``<marker>_x_mm, <marker>_y_mm, <marker>_z_mm``
per marker in that order, lab frame, mm; an empty cell or ``NaN`` is a
missing sample.

Bad input is a :class:`~pipeline.core.vocabulary.errors.DataError` naming the file (and
the line or frame):

- a CSV line with fewer or more cells than its header announces (a short row);
  a TRC row with more (non-empty) cells than ``2 + 3 NumMarkers``;
- a CSV or TRC whose last line has no line break: the file was cut in the
  middle of a line (a cut exactly at a line break cannot be told from a
  shorter recording);
- a TRC header without ``DataRate``, ``NumMarkers`` or ``Units``, with as many
  values as keys, with a rate that is not positive, units other than ``mm`` or
  ``m``, a marker-name line whose count disagrees with ``NumMarkers``, an
  ``X1 Y1 Z1 ...`` line that does not follow it, a row count other than
  ``NumFrames``, a ``Time`` column that disagrees with ``DataRate``, or a cell
  that is not a number (line and column named);
- a C3D with no points (or no frames), an unknown unit, a rate that is not
  positive;
- duplicate marker labels (listed), empty labels, and, in
  :meth:`RecordedTrial.select`, the labels a caller asks for that the file
  lacks (listed);
- an implausible scale: over the whole trial, the visible samples of all
  markers must span (largest extent along x, y or z) between
  ``MIN_EXTENT_MM`` = 20 mm and ``MAX_EXTENT_MM`` = 20 m. A human marker set
  spans hundreds of mm; positions in metres labelled mm span under ~3 "mm",
  positions in mm labelled m over 100 m. A trial with no visible sample at
  all is refused too.
"""

from __future__ import annotations

import csv
import io
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.core.vocabulary.errors import DataError
from pipeline.core.vocabulary.types import FloatArray

#: Plausible extent (mm) of a trial's visible marker positions (see the module docstring).
MIN_EXTENT_MM = 20.0
MAX_EXTENT_MM = 20_000.0
#: C3D ``POINT:UNITS`` -> mm per unit.
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
C3D_MAGIC = 0x50
WIDE_HEADER = ("frame", "time_s")
AXES = ("x", "y", "z")
#: TRC ``Units`` -> mm per unit.
TRC_UNITS_MM = {"mm": 1.0, "m": 1000.0}
#: The first word of a TRC file, its header line count (before any empty lines and the data) and required keys.
TRC_MAGIC = "PathFileType"
TRC_HEADER_LINES = 5
TRC_REQUIRED_KEYS = ("DataRate", "NumMarkers", "Units")
#: Tolerance of the TRC ``Time`` check: printed to 3 (or 2) decimals, so a few ms plus a share of the elapsed time.
TRC_TIME_SLACK_S = 0.005
TRC_TIME_SLACK_SHARE = 0.01


@dataclass(frozen=True)
class RecordedTrial:
    """Markers of one recorded trial, lab frame, mm.

    Attributes
    ----------
    path : Path
        The file it was read from (named in errors).
    rate_hz : float
        Frame rate, Hz.
    markers_mm : array, shape (n_frames, n_markers, 3)
        Positions in mm, NaN where missing.
    marker_names : tuple of str
        ``n_markers`` distinct names, in the file's order.
    header : dict of str to str
        The file's own header values by key, as written (a TRC's line 2 keys
        and line 3 values: ``DataRate``, ..., ``OrigDataStartFrame``); empty
        for the other formats.
    """

    path: Path
    rate_hz: float
    markers_mm: FloatArray
    marker_names: tuple[str, ...]
    header: dict[str, str] = field(default_factory=dict)

    def select(self, names: tuple[str, ...]) -> FloatArray:
        """The markers ``names`` in that order, shape (n_frames, len(names), 3), mm.

        Raises
        ------
        DataError
            Listing every name the file lacks.
        """
        index = {n: i for i, n in enumerate(self.marker_names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise DataError(f"{self.path}: no marker(s) {missing}")
        return self.markers_mm[:, [index[n] for n in names]]


def detect_format(path: Path) -> str:
    """``"c3d"``, ``"trc"``, ``"vicon_csv"`` or ``"wide_csv"``, from the first bytes of ``path``."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    if len(head) >= 2 and head[1] == C3D_MAGIC and head[0] >= 2:
        return "c3d"
    line1 = head.decode("utf-8-sig", errors="replace").split("\n", 1)[0]
    if line1.split()[:1] == [TRC_MAGIC]:
        return "trc"
    first = line1.strip().split(",")
    if first[0].strip() == "Trajectories":
        return "vicon_csv"
    if tuple(c.strip() for c in first[:2]) == WIDE_HEADER:
        return "wide_csv"
    raise DataError(
        f"{path}: not a recording this pipeline reads (a C3D file, an OpenSim TRC file, a Vicon 'Trajectories' CSV "
        f"or a wide CSV with header 'frame,time_s,<marker>_x_mm,...'); line 1 reads {first[0][:40]!r}"
    )


def read_recording(path: Path) -> RecordedTrial:
    """Read a C3D, OpenSim TRC, Vicon Trajectories CSV or wide CSV trial (format from the content; module docstring)."""
    path = Path(path)
    return READERS[detect_format(path)](path)


def _check_names(path: Path, names: list[str]) -> tuple[str, ...]:
    if any(not n for n in names):
        raise DataError(f"{path}: empty marker label(s) at position(s) {[i for i, n in enumerate(names) if not n]}")
    duplicates = sorted(n for n, c in Counter(names).items() if c > 1)
    if duplicates:
        raise DataError(f"{path}: duplicate marker label(s) {duplicates}")
    return tuple(names)


def _check_scale(path: Path, markers_mm: FloatArray, units: str) -> None:
    """Refuse a trial whose visible positions span an implausible extent (module docstring)."""
    by_axis = np.ascontiguousarray(markers_mm.reshape(-1, 3).T)  # (3, n_samples): fast contiguous reductions
    high, low = np.fmax.reduce(by_axis, axis=1), np.fmin.reduce(by_axis, axis=1)  # NaN ignored
    if np.isnan(high).any():
        raise DataError(f"{path}: no visible marker sample in any frame")
    extent = float((high - low).max())
    plausible = f"plausible: {MIN_EXTENT_MM:g} mm to {MAX_EXTENT_MM:g} mm"
    if extent < MIN_EXTENT_MM:
        raise DataError(f"{path}: the markers span only {extent:.3g} mm over the trial (units {units!r}): "
                        f"positions in metres labelled as mm? ({plausible})")
    if extent > MAX_EXTENT_MM:
        raise DataError(f"{path}: the markers span {extent:.3g} mm over the trial (units {units!r}): "
                        f"positions in mm labelled as metres? ({plausible})")


def _read_text(path: Path) -> str:
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            return f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc


def _data_block(path: Path, lines: list[str], first: int, n_cells: int) -> int:
    """Check the data lines from index ``first``; return the index after the last (the first empty line).

    Every data line must have ``n_cells`` cells; the last must end with a line break.
    """
    end = first
    n_commas = n_cells - 1
    for end in range(first, len(lines)):
        line = lines[end]
        if not line.strip():
            break
        if line.count(",") != n_commas:
            truncated = " (the file ends in the middle of this line: truncated?)" if end == len(lines) - 1 else ""
            raise DataError(f"{path}: line {end + 1} has {line.count(',') + 1} cells, expected {n_cells}{truncated}")
    else:
        end = len(lines)
    if end == len(lines) and not lines[-1].endswith("\n"):
        raise DataError(f"{path}: line {end} has no line break: the file ends in the middle of a line (truncated?)")
    for k in range(end, len(lines)):  # after the block: nothing, or another section (not more frames)
        cell = lines[k].split(",", 1)[0].strip()
        if cell:
            try:
                float(cell)
            except ValueError:
                break
            raise DataError(f"{path}: empty line {end + 1} inside the data (frames follow on line {k + 1})")
    return end


def _parse_block(path: Path, lines: list[str], first: int, end: int, what: str) -> np.ndarray:
    if end == first:
        raise DataError(f"{path}: no data line (from line {first + 1})")
    try:
        data = pd.read_csv(io.StringIO("".join(lines[first:end])), header=None)
    except (ValueError, pd.errors.ParserError) as exc:
        raise DataError(f"{path}: unreadable data from line {first + 1} ({exc})") from exc
    try:
        return data.to_numpy(dtype=float)
    except ValueError as exc:
        raise DataError(f"{path}: non-numeric {what} ({exc})") from exc


def _check_frames(path: Path, frames: np.ndarray, first_line: int) -> None:
    steps = np.diff(frames)
    bad = np.flatnonzero(steps != 1)
    if bad.size or np.isnan(frames[0]):
        at = int(bad[0]) + 1 if bad.size else 0
        raise DataError(f"{path}: frame numbers are not consecutive (line {first_line + 1 + at})")


def _vicon_names(path: Path, line3: str) -> tuple[str, ...]:
    """Marker names of a Vicon Trajectories CSV's line 3 (``Subject:Marker`` every third column from the third)."""
    cells = line3.split(",")
    names = [c.split(":")[-1] for c in cells[2::3] if c]
    if not names or any(cells[2 + 3 * i] == "" for i in range(len(names))):
        raise DataError(f"{path}: line 3 should name a marker every third column from the third")
    return _check_names(path, names)


def _wide_names(path: Path, header: list[str]) -> tuple[str, ...]:
    """Marker names of a wide CSV's header cells.

    The header reads ``frame, time_s, <marker>_x_mm, <marker>_y_mm, <marker>_z_mm, ...``.
    """
    if tuple(header[:2]) != WIDE_HEADER:
        raise DataError(f"{path}: line 1 should start with 'frame,time_s', got {','.join(header[:2])[:40]!r}")
    columns = header[2:]
    if not columns or len(columns) % 3:
        raise DataError(f"{path}: line 1: {len(columns)} marker columns, expected three per marker")
    names = []
    for i in range(0, len(columns), 3):
        stem = columns[i].removesuffix("_x_mm")
        want = [f"{stem}_{a}_mm" for a in AXES]
        if columns[i : i + 3] != want:
            raise DataError(f"{path}: line 1, columns {i + 3}-{i + 5} should read {','.join(want)}, "
                            f"got {','.join(columns[i:i + 3])}")
        names.append(stem)
    return _check_names(path, names)


def read_vicon_trajectories(path: Path) -> RecordedTrial:
    """Read a Vicon Nexus "Trajectories" CSV export (see the module docstring)."""
    path = Path(path)
    lines = _read_text(path).splitlines(keepends=True)
    head = [(lines[i] if i < len(lines) else "").rstrip("\r\n") for i in range(5)]
    if head[0].split(",")[0].strip() != "Trajectories":
        raise DataError(f"{path}: line 1 should read 'Trajectories', got {head[0][:40]!r}")
    try:
        rate = float(head[1].split(",")[0])
    except ValueError:
        raise DataError(f"{path}: line 2 should hold the frame rate, got {head[1][:40]!r}") from None
    names = _vicon_names(path, head[2])
    if not rate > 0:
        raise DataError(f"{path}: line 2: frame rate {rate} is not positive")
    expected = 2 + 3 * len(names)
    n_cells = head[3].count(",") + 1 if head[3] else expected
    if n_cells < expected:
        raise DataError(f"{path}: {n_cells} columns, expected {expected} for {len(names)} markers")
    end = _data_block(path, lines, 5, n_cells)
    data = _parse_block(path, lines, 5, end, "marker coordinates")
    xyz = data[:, 2:expected]
    _check_frames(path, data[:, 0], 5)
    markers = xyz.reshape(len(data), len(names), 3)
    _check_scale(path, markers, "mm")
    return RecordedTrial(path=path, rate_hz=rate, markers_mm=markers, marker_names=names)


def read_wide_csv(path: Path) -> RecordedTrial:
    """Read a wide CSV ``frame, time_s, <marker>_x_mm, <marker>_y_mm, <marker>_z_mm, ...`` (module docstring)."""
    path = Path(path)
    lines = _read_text(path).splitlines(keepends=True)
    header = [c.strip() for c in (lines[0].rstrip("\r\n") if lines else "").split(",")]
    names_t = _wide_names(path, header)
    end = _data_block(path, lines, 1, len(header))
    data = _parse_block(path, lines, 1, end, "frame, time or coordinates")
    _check_frames(path, data[:, 0], 1)
    time_s = data[:, 1]
    if len(time_s) < 2:
        raise DataError(f"{path}: {len(time_s)} frame(s); the rate needs at least 2")
    steps = np.diff(time_s)
    step = (time_s[-1] - time_s[0]) / (len(time_s) - 1)
    off = np.flatnonzero(~(np.abs(steps - step) <= 0.01 * step))
    if not step > 0 or off.size:
        at = int(off[0]) if off.size else 0
        raise DataError(f"{path}: time_s is not uniformly increasing (line {at + 3}, frame {int(data[at + 1, 0])}: "
                        f"step {steps[at]:.6g} s, mean step {step:.6g} s)")
    markers = data[:, 2:].reshape(len(data), len(names_t), 3)
    _check_scale(path, markers, "mm")
    return RecordedTrial(path=path, rate_hz=round(1.0 / step, 3), markers_mm=markers, marker_names=names_t)


@dataclass(frozen=True)
class _TrcHeader:
    """What a TRC's five header lines say (module docstring)."""

    values: dict[str, str]
    rate_hz: float
    units: str
    names: tuple[str, ...]
    n_frames: int | None


def _trc_count(path: Path, values: dict[str, str], key: str) -> int:
    text = values[key]
    try:
        count = int(text)
    except ValueError:
        raise DataError(f"{path}: line 3: {key} {text!r} is not a whole number") from None
    if count < 0:
        raise DataError(f"{path}: line 3: {key} {count} is negative")
    return count


def _trc_header(path: Path, lines: list[str]) -> _TrcHeader:
    """Parse and check a TRC's first :data:`TRC_HEADER_LINES` lines (module docstring)."""
    lines = [line.rstrip("\r\n") for line in lines[:TRC_HEADER_LINES]]
    if len(lines) < TRC_HEADER_LINES:
        raise DataError(f"{path}: {len(lines)} line(s): a TRC file has {TRC_HEADER_LINES} header lines (PathFileType, "
                        "the keywords, their values, the marker names, X1/Y1/Z1...) before its data")
    if lines[0].split()[:1] != [TRC_MAGIC]:
        raise DataError(f"{path}: line 1 should start with {TRC_MAGIC!r}, got {lines[0][:40]!r}")
    keys, values = lines[1].split(), lines[2].split()
    if len(values) != len(keys):
        raise DataError(f"{path}: line 3 has {len(values)} value(s) for the {len(keys)} keyword(s) of line 2 "
                        f"({' '.join(keys)[:120]})")
    header = dict(zip(keys, values, strict=True))
    for key in TRC_REQUIRED_KEYS:
        if key not in header:
            raise DataError(f"{path}: line 2 has no {key} keyword (it reads {' '.join(keys)[:120]!r}); "
                            f"a TRC header names {', '.join(TRC_REQUIRED_KEYS)}")
    try:
        rate = float(header["DataRate"])
    except ValueError:
        rate = float("nan")
    if not 0 < rate < float("inf"):
        raise DataError(f"{path}: line 3: DataRate {header['DataRate']!r} is not a positive frame rate (Hz)")
    units = header["Units"]
    if units.lower() not in TRC_UNITS_MM:
        raise DataError(f"{path}: line 3: Units {units!r} is not one of {sorted(TRC_UNITS_MM)}")
    n_markers = _trc_count(path, header, "NumMarkers")
    n_frames = _trc_count(path, header, "NumFrames") if "NumFrames" in header else None
    cells = [c.strip() for c in lines[3].split("\t")]
    if cells[:2] != ["Frame#", "Time"]:
        raise DataError(f"{path}: line 4 should start with 'Frame#<tab>Time' then the marker names, "
                        f"got {lines[3][:40]!r}")
    names = [c for c in cells[2:] if c]
    if len(names) != n_markers:
        raise DataError(f"{path}: line 4 names {len(names)} marker(s), but line 3 says NumMarkers {n_markers}")
    names_t = _check_names(path, names)
    got = [c.upper() for c in lines[4].split("\t") if c.strip()]
    want = [f"{a.upper()}{i}" for i in range(1, n_markers + 1) for a in AXES]
    if got != want:
        at = next((k for k, (g, w) in enumerate(zip(got, want, strict=False)) if g != w), min(len(got), len(want)))
        found = repr(got[at]) if at < len(got) else "nothing"
        expected = repr(want[at]) if at < len(want) else "nothing more"
        raise DataError(f"{path}: line 5 should read X1 Y1 Z1 ... Z{n_markers} (three per marker of line 4): "
                        f"its label {at + 1} is {found}, expected {expected}")
    return _TrcHeader(values=header, rate_hz=rate, units=units.lower(), names=names_t, n_frames=n_frames)


def _trc_header_end(path: Path, raw: bytes) -> int:
    """The offset of the line after the header (the first :data:`TRC_HEADER_LINES` lines) in ``raw``."""
    at = 0
    for _ in range(TRC_HEADER_LINES):
        end = raw.find(b"\n", at)
        if end < 0:
            return len(raw)
        at = end + 1
    return at


def _trc_lines(path: Path, buf: np.ndarray, first_line: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Line boundaries of the data part ``buf`` (bytes after the header) and the data block's lines.

    Returns the start and end offsets of every line (the end at its
    ``\\n``), each line's tab count, and the indices of the block's first
    line (after any empty lines) and of the line after its last (the next
    empty line, or the end). ``first_line`` is the file line number of
    ``buf``'s first line minus 1.
    """
    ends = np.flatnonzero(buf == ord("\n"))
    tail = buf[ends[-1] + 1 :] if ends.size else buf
    if tail.size and np.isin(tail, np.frombuffer(b" \t\r", np.uint8), invert=True).any():
        raise DataError(f"{path}: line {first_line + ends.size + 1} has no line break: the file ends in the "
                        "middle of a line (truncated?)")
    starts = np.r_[0, ends[:-1] + 1] if ends.size else ends
    tabs = np.flatnonzero(buf == ord("\t"))
    n_tabs = np.searchsorted(tabs, ends) - np.searchsorted(tabs, starts)
    spaces = np.flatnonzero((buf == ord(" ")) | (buf == ord("\r")))
    n_spaces = np.searchsorted(spaces, ends) - np.searchsorted(spaces, starts)
    blank = ends - starts == n_tabs + n_spaces  # nothing but tabs and spaces
    filled = np.flatnonzero(~blank)
    if not filled.size:
        raise DataError(f"{path}: no data line (from line {first_line + 1})")
    first = int(filled[0])
    gaps = np.flatnonzero(blank[first:])
    end = first + int(gaps[0]) if gaps.size else len(ends)
    for k in filled[filled > end]:  # after the block: nothing, or another section (not more frames)
        cell = bytes(buf[starts[k] : ends[k]]).split(b"\t", 1)[0].strip()
        try:
            float(cell)
        except ValueError:
            break
        raise DataError(f"{path}: empty line {first_line + end + 1} inside the data "
                        f"(frames follow on line {first_line + int(k) + 1})")
    return starts, ends, n_tabs, first, end


def _trc_cell_error(path: Path, table: pd.DataFrame, lines: np.ndarray, columns: list[str]) -> DataError:
    """The first cell of ``table`` (parsed as text) that is not a number, named by line and column."""
    for c in range(min(table.shape[1], len(columns))):
        text = table[c]
        bad = (pd.to_numeric(text, errors="coerce").isna() & text.notna()).to_numpy()
        if bad.any():
            r = int(np.argmax(bad))
            return DataError(f"{path}: line {lines[r]}, column {c + 1} ({columns[c]}): {text.iloc[r]!r} "
                             "is not a number")
    return DataError(f"{path}: unreadable data from line {lines[0]}")


def read_trc(path: Path) -> RecordedTrial:
    """Read an OpenSim TRC marker file (module docstring): rate from ``DataRate``, positions in mm."""
    path = Path(path)
    raw = _read_bytes(path).removeprefix(b"\xef\xbb\xbf")
    start = _trc_header_end(path, raw)
    try:
        head = raw[:start].decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    header = _trc_header(path, head)
    n_markers = len(header.names)
    n_cells = 2 + 3 * n_markers
    buf = np.frombuffer(raw, np.uint8, offset=start)
    starts, ends, n_tabs, first, end = _trc_lines(path, buf, TRC_HEADER_LINES)
    lines = np.arange(first, end) + TRC_HEADER_LINES + 1  # file line number of each row
    cells = n_tabs[first:end] + 1
    width = max(int(cells.max()), n_cells)
    block = io.BytesIO(raw[start + starts[first] : start + ends[end - 1] + 1])
    # One chunk (low_memory off): a trial's block is small, and pandas then skips joining chunks.
    options: dict[str, Any] = {"sep": "\t", "header": None, "names": range(width), "quoting": csv.QUOTE_NONE,
                               "low_memory": False}
    try:
        data = pd.read_csv(block, dtype=np.float64, **options).to_numpy()
    except (ValueError, pd.errors.ParserError):
        block.seek(0)
        columns = ["Frame#", "Time"] + [f"{n} {a.upper()}" for n in header.names for a in AXES]
        raise _trc_cell_error(path, pd.read_csv(block, dtype=str, **options), lines, columns) from None
    extra = np.flatnonzero(~np.isnan(data[:, n_cells:]).all(axis=1))
    if extra.size:
        r = int(extra[0])
        raise DataError(f"{path}: line {lines[r]} has {cells[r]} cells, expected {n_cells} "
                        f"(Frame#, Time and 3 per marker of line 4)")
    if header.n_frames is not None and header.n_frames != len(data):
        raise DataError(f"{path}: line 3 says NumFrames {header.n_frames}, but the data hold {len(data)} frame(s) "
                        f"(lines {lines[0]}-{lines[-1]})")
    frames = data[:, 0]
    off = np.flatnonzero(np.diff(frames) != 1)
    if off.size or np.isnan(frames[0]):
        r = int(off[0]) + 1 if off.size else 0
        raise DataError(f"{path}: Frame# numbers are not consecutive (line {lines[r]})")
    _check_trc_time(path, data[:, 1], header.rate_hz, lines)
    markers = data[:, 2:n_cells].reshape(len(data), n_markers, 3) * TRC_UNITS_MM[header.units]
    markers[np.isnan(markers).any(axis=2)] = np.nan
    _check_scale(path, markers, header.units)
    return RecordedTrial(path=path, rate_hz=header.rate_hz, markers_mm=markers, marker_names=header.names,
                         header=header.values)


def _check_trc_time(path: Path, time_s: np.ndarray, rate_hz: float, lines: np.ndarray) -> None:
    """The ``Time`` column must follow ``DataRate`` (module docstring); empty times are not checked."""
    shown = np.flatnonzero(~np.isnan(time_s))
    if shown.size < 2:
        return
    elapsed = (shown - shown[0]) / rate_hz
    drift = np.abs(time_s[shown] - time_s[shown[0]] - elapsed)
    off = np.flatnonzero(drift > TRC_TIME_SLACK_S + TRC_TIME_SLACK_SHARE * elapsed)
    if off.size:
        r = int(shown[off[0]])
        raise DataError(f"{path}: line {lines[r]}: Time {time_s[r]:.6g} s, but at DataRate {rate_hz:g} Hz (line 3) "
                        f"that frame is at {time_s[shown[0]] + elapsed[off[0]]:.6g} s: DataRate or the Time column "
                        "is wrong")


def write_trc(path: Path, rate_hz: float, marker_names: tuple[str, ...], markers_mm: FloatArray,
              units: str = "mm", time_decimals: int = 6) -> None:
    """Write markers as an OpenSim TRC file (the synthetic export, tests, benchmarks); NaN samples as empty cells.

    Coordinates are printed to 9 significant digits, which gives back every
    float32 value exactly; ``OrigDataStartFrame`` is 1 and the frames are
    numbered from 1.

    Parameters
    ----------
    markers_mm : array, shape (n_frames, n_markers, 3)
        Positions in mm (NaN where missing); stored in ``units`` (``mm`` or ``m``).
    time_decimals : int
        Decimals of the ``Time`` column (which readers should not use).
    """
    n_frames, n_markers, _ = markers_mm.shape
    rate = repr(float(rate_hz))
    head = [
        f"{TRC_MAGIC}\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        "\t".join([rate, rate, str(n_frames), str(n_markers), units, rate, "1", str(n_frames)]),
        "\t".join(["Frame#", "Time", *(cell for n in marker_names for cell in (n, "", ""))]),
        "\t".join(["", "", *(f"{a.upper()}{i}" for i in range(1, n_markers + 1) for a in AXES)]),
        "",
    ]
    frame = pd.DataFrame(np.asarray(markers_mm, dtype=np.float64).reshape(n_frames, -1) / TRC_UNITS_MM[units])
    frame.insert(0, "time", np.char.mod(f"%.{time_decimals}f", np.arange(n_frames) / rate_hz))
    frame.insert(0, "frame", np.arange(1, n_frames + 1))
    body = frame.to_csv(sep="\t", header=False, index=False, float_format="%.9g", na_rep="", lineterminator="\n")
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write("\n".join(head) + "\n" + body)


def _c3d_labels(path: Path, point: dict[str, Any], n_points: int) -> list[str]:
    """``POINT:LABELS`` continued by ``LABELS2``... for ``n_points`` points, each stripped of a ``Subject:`` prefix."""
    labels: list[str] = []
    for key in ["LABELS"] + [f"LABELS{k}" for k in range(2, 100)]:
        if len(labels) >= n_points or key not in point:
            break
        labels.extend(str(v) for v in point[key])
    if len(labels) < n_points:
        raise DataError(f"{path}: POINT:LABELS names {len(labels)} of the {n_points} points")
    return [label.strip().split(":")[-1].strip() for label in labels[:n_points]]


#: C3D processor types (parameter section byte 4) and parameter data types.
C3D_INTEL, C3D_DEC, C3D_MIPS = 84, 85, 86
_C3D_TYPES = {-1: "S", 1: "i1", 2: "i2", 4: "f4"}
#: Byte order of each processor's integer words (DEC and Intel: little-endian; MIPS: big-endian).
_C3D_ORDER = {C3D_INTEL: "<", C3D_DEC: "<", C3D_MIPS: ">"}


def _int8(byte: int) -> int:
    """A byte read as a signed 8-bit integer."""
    return byte - 256 if byte > 127 else byte


def _c3d_floats(buf: bytes, count: int, offset: int, processor: int) -> np.ndarray:
    """``count`` 32-bit floats of a C3D at byte ``offset``, in the processor's format.

    A DEC (VAX F) float is the IEEE float of four times its value with its two
    16-bit words swapped.
    """
    if processor != C3D_DEC:
        return np.frombuffer(buf, f"{_C3D_ORDER[processor]}f4", count, offset)
    words = np.frombuffer(buf, "<u2", 2 * count, offset).reshape(count, 2)[:, ::-1]
    return np.ascontiguousarray(words).view("<f4").ravel() / np.float32(4.0)


def _c3d_parameters(buf: bytes, processors: tuple[int, ...] = (C3D_INTEL,)
                    ) -> tuple[int, dict[str, dict[str, Any]]] | None:
    """The processor type and the parameters of a C3D, ``{group: {parameter: value}}``; None to defer to ezc3d.

    A parameter's value is a list of str (character data, one string per
    column of its first dimension) or a flat numpy array. Only the
    ``processors`` given are parsed (by default Intel: little-endian words,
    IEEE floats, the files numpy reads directly); None for any other processor
    or a section that does not parse (ezc3d then reads the file and names what
    is wrong).
    """
    if len(buf) < 512 or buf[1] != C3D_MAGIC or buf[0] < 1:
        return None
    start = (buf[0] - 1) * 512
    if len(buf) < start + 4 or buf[start + 3] not in processors or buf[start + 3] not in _C3D_ORDER:
        return None
    processor = buf[start + 3]
    order = _C3D_ORDER[processor]
    end = start + 512 * max(buf[start + 2], 1)
    groups: dict[int, str] = {}
    params: dict[int, dict[str, Any]] = defaultdict(dict)
    at = start + 4
    try:
        while at + 2 <= min(end, len(buf)):
            n_chars, gid = abs(_int8(buf[at])), _int8(buf[at + 1])
            if n_chars == 0:
                break
            name = buf[at + 2 : at + 2 + n_chars].decode("latin-1").upper()
            pointer = at + 2 + n_chars
            offset = int(np.frombuffer(buf, f"{order}i2", 1, pointer)[0])
            body = pointer + 2
            if gid < 0:
                groups[-gid] = name
            elif gid > 0:
                kind = _int8(buf[body])
                n_dims = buf[body + 1]
                dims = list(buf[body + 2 : body + 2 + n_dims])
                data = body + 2 + n_dims
                if kind not in _C3D_TYPES:
                    return None
                count = int(np.prod(dims)) if dims else 1
                if kind == -1:
                    width = dims[0] if dims else 1
                    count = int(np.prod(dims[1:])) if n_dims > 1 else 1
                    raw = buf[data : data + width * count].decode("latin-1")
                    params[gid][name] = [raw[i * width : (i + 1) * width] for i in range(count)]
                elif kind == 4:
                    params[gid][name] = _c3d_floats(buf, count, data, processor)
                else:
                    params[gid][name] = np.frombuffer(buf, f"{order}{_C3D_TYPES[kind]}", count, data)
            if offset == 0:
                break
            at = pointer + offset
    except (ValueError, IndexError):
        return None
    return processor, {groups[g]: p for g, p in params.items() if g in groups}


#: The 16-bit limit of a C3D header's frame numbers.
C3D_HEADER_MAX_FRAME = 0xFFFF


def _declared_frames(frames_param: np.ndarray | None) -> int | None:
    """``POINT:FRAMES`` as a frame count (an integer parameter read as unsigned 16 bits); None when absent."""
    if frames_param is None or not len(frames_param):
        return None
    value = frames_param[0]
    return int(value) & 0xFFFF if frames_param.dtype.kind == "i" else int(value)


def _check_frames_read(path: Path, buf: bytes, n_read: int) -> None:
    """Refuse a C3D that ezc3d read with fewer (or other) frames than the file declares, from its own bytes.

    ezc3d reads a cut file up to where its data end and then reports that
    frame count as the header's and ``POINT:FRAMES``, so the check reads the
    header and the parameter section itself (any processor): the frames the
    header's range declares, ``POINT:FRAMES``, and the frames the point data
    in the file hold (point and analog words per frame, 2 bytes each for
    integer data, 4 for float). A file whose header is at its 16-bit limit but
    whose data hold whole blocks more frames (over 65535 frames) is refused
    too: neither reader can tell its frame count.
    """
    parsed = _c3d_parameters(buf, processors=(C3D_INTEL, C3D_DEC, C3D_MIPS))
    if parsed is None:
        return  # no parameter section this reader parses: ezc3d named any problem it found
    processor, params = parsed
    order = _C3D_ORDER[processor]
    header = np.frombuffer(buf, f"{order}u2", 12, 0)
    n_points, n_analog, first, last, start_block = (int(header[i]) for i in (1, 2, 3, 4, 8))
    scale = float(_c3d_floats(buf, 1, 12, processor)[0])
    header_frames = last - first + 1
    param_frames = _declared_frames(params.get("POINT", {}).get("FRAMES"))
    word_bytes = 4 if scale < 0 else 2
    frame_bytes = word_bytes * (4 * n_points + n_analog)
    data_bytes = len(buf) - (start_block - 1) * 512
    in_file = max(data_bytes, 0) // frame_bytes if frame_bytes else None
    counts = (f"header frames {first}-{last} ({header_frames}), POINT:FRAMES {param_frames}, "
              f"{in_file} frame(s) of point data in the file, {n_read} read")
    # Where the two disagree ezc3d reads POINT:FRAMES (the header cannot count past 65535): a file whose data
    # end before either count is cut.
    expected = max(header_frames, param_frames or 0)
    if n_read < expected or (in_file is not None and in_file < expected):
        raise DataError(f"{path}: the point data end after frame {min(n_read, in_file or n_read)} of {expected} "
                        f"({counts}; the file is truncated?)")
    if in_file is not None and last == C3D_HEADER_MAX_FRAME and data_bytes - expected * frame_bytes >= 512:
        raise DataError(f"{path}: the point data hold more frames than the header and POINT:FRAMES declare "
                        f"({counts}): a recording of more than {C3D_HEADER_MAX_FRAME} frames whose frame count "
                        "the file does not state")


def _c3d_point_block(path: Path, buf: bytes, params: dict[str, dict[str, Any]]) -> np.ndarray | None:
    """The point data (n_frames, n_points, 4) of an Intel float C3D, from the header and ``params``; None for ezc3d.

    The header gives the point count, the analog words per frame, the frame
    range, the scale (negative: float data) and the data start block; a frame
    is ``4 n_points`` point words then the analog words, all float32.
    """
    header = np.frombuffer(buf, "<u2", 12, 0)
    n_points, n_analog, first, last, start_block = (int(header[i]) for i in (1, 2, 3, 4, 8))
    scale = float(np.frombuffer(buf, "<f4", 1, 12)[0])
    point = params.get("POINT", {})
    declared = _declared_frames(point.get("FRAMES"))
    n_frames = last - first + 1
    if not scale < 0 or n_frames < 1 or start_block < 1:
        return None
    if (declared is not None and declared != n_frames) or last == C3D_HEADER_MAX_FRAME:
        return None  # more than 65535 frames or an inconsistent header: ezc3d reads it, then it is checked
    used = point.get("USED")
    if used is not None and len(used) and int(used[0]) != n_points:
        return None
    if n_points == 0:
        return np.empty((n_frames, 0, 4), dtype=np.float32)
    words = 4 * n_points + n_analog
    offset = (start_block - 1) * 512
    available = (len(buf) - offset) // (4 * words)
    if available < n_frames:
        raise DataError(f"{path}: the point data end after frame {max(available, 0)} of {n_frames} "
                        "(the file is truncated?)")
    block = np.frombuffer(buf, "<f4", n_frames * words, offset).reshape(n_frames, words)
    return block[:, : 4 * n_points].reshape(n_frames, n_points, 4)


def _c3d_fast(path: Path, buf: bytes) -> tuple[dict[str, Any], np.ndarray] | None:
    """The ``POINT`` parameters and the point block of a C3D that numpy reads directly; None to defer to ezc3d."""
    parsed = _c3d_parameters(buf)
    if parsed is None:
        return None
    _, params = parsed
    block = _c3d_point_block(path, buf, params)
    return (params.get("POINT", {}), block) if block is not None else None


def _c3d_ezc3d(path: Path) -> tuple[dict[str, Any], np.ndarray]:
    """The ``POINT`` parameters and the point data (n_frames, n_points, 4: x, y, z, residual) as ezc3d reads them."""
    import ezc3d

    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises RuntimeError, IOError, ... for a bad file
        raise DataError(f"{path}: not a readable C3D file ({type(exc).__name__}: {exc})") from exc
    points = c3d["data"]["points"]
    if points.ndim != 3:
        points = np.zeros((4, 0, 0))
    residuals = c3d["data"]["meta_points"]["residuals"]
    block = np.empty((points.shape[2], points.shape[1], 4))
    block[..., :3] = points[:3].transpose(2, 1, 0)
    block[..., 3] = residuals[0].T if residuals.size else 0.0
    point = {k: v["value"] for k, v in c3d["parameters"]["POINT"].items() if isinstance(v, dict) and "value" in v}
    return point, block


def _c3d_units_rate(path: Path, point: dict[str, Any]) -> tuple[str, float]:
    units_value = point.get("UNITS")
    units = str(units_value[0]).strip().lower() if units_value is not None and len(units_value) else "mm"
    if units not in UNITS_MM:
        raise DataError(f"{path}: POINT:UNITS {units!r} is not one of {sorted(UNITS_MM)}")
    rate_value = point.get("RATE")
    rate = float(rate_value[0]) if rate_value is not None and len(rate_value) else float("nan")
    if not rate > 0:
        raise DataError(f"{path}: POINT:RATE {rate} is not a positive frame rate")
    return units, rate


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc


def read_c3d(path: Path, *, use_ezc3d: bool = False) -> RecordedTrial:
    """Read the 3D points of a C3D file (module docstring); analog data ignored.

    Parameters
    ----------
    use_ezc3d : bool
        Read with ezc3d even where numpy reads the file directly (tests compare the two).
    """
    path = Path(path)
    buf = _read_bytes(path)
    fast = None if use_ezc3d else _c3d_fast(path, buf)
    if fast is None:
        fast = _c3d_ezc3d(path)
        _check_frames_read(path, buf, fast[1].shape[0])
    point, block = fast
    n_frames, n_points = block.shape[:2]
    if n_points == 0 or n_frames == 0:
        raise DataError(f"{path}: no 3D points ({n_points} points, {n_frames} frames)")
    names = _check_names(path, _c3d_labels(path, point, n_points))
    units, rate = _c3d_units_rate(path, point)
    markers = block[..., :3].astype(np.float64) * UNITS_MM[units]  # (n_frames, n_points, 3)
    zero = markers == 0.0
    invalid = (block[..., 3] < 0) | (zero[..., 0] & zero[..., 1] & zero[..., 2])
    markers[invalid] = np.nan
    _check_scale(path, markers, units)
    return RecordedTrial(path=path, rate_hz=rate, markers_mm=markers, marker_names=names)


def _c3d_labels_only(path: Path) -> tuple[str, ...]:
    """The point labels of a C3D from its header and parameter section (the point data are not read)."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
            if len(head) == 512 and head[1] == C3D_MAGIC and head[0] >= 2:
                f.seek((head[0] - 1) * 512 + 2)
                n_blocks = (f.read(1) or b"\x01")[0]
                f.seek(0)
                head = f.read((head[0] - 1 + max(n_blocks, 1)) * 512)
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    parsed = _c3d_parameters(head)
    if parsed is not None:
        point = parsed[1].get("POINT", {})
        used = point.get("USED")
        n_points = int(used[0]) if used is not None and len(used) else int(np.frombuffer(head, "<u2", 2, 0)[1])
    else:
        point, block = _c3d_ezc3d(path)
        n_points = block.shape[1]
    return _check_names(path, _c3d_labels(path, point, n_points))


def read_labels(path: Path) -> tuple[str, ...]:
    """The marker labels of a recording, from its header only (the format from the content)."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt == "c3d":
        return _c3d_labels_only(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            head = [f.readline() for _ in range(TRC_HEADER_LINES if fmt == "trc" else 3)]
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    if fmt == "trc":
        return _trc_header(path, [line for line in head if line]).names
    if fmt == "vicon_csv":
        return _vicon_names(path, head[2].rstrip("\r\n"))
    return _wide_names(path, [c.strip() for c in head[0].rstrip("\r\n").split(",")])


def write_c3d(path: Path, rate_hz: float, marker_names: tuple[str, ...], markers_mm: FloatArray,
              units: str = "mm") -> None:
    """Write markers as a C3D file with ezc3d (tests, benchmarks; NaN samples written as invalid).

    ezc3d appends ``.c3d`` to a ``path`` that does not end with it.

    Parameters
    ----------
    markers_mm : array, shape (n_frames, n_markers, 3)
        Positions in mm (NaN where missing); stored in ``units`` (``m``, ``cm`` or ``mm``).
    """
    import ezc3d

    c3d = ezc3d.c3d()
    n_frames, n_markers, _ = markers_mm.shape
    points = np.ones((4, n_markers, n_frames))
    points[:3] = np.transpose(markers_mm, (2, 1, 0)) / UNITS_MM[units]
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(marker_names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["data"]["points"] = points
    residuals = np.zeros((1, n_markers, n_frames))
    residuals[0][np.isnan(points[:3]).any(axis=0)] = -1.0
    c3d["data"]["meta_points"]["residuals"] = residuals
    c3d.write(str(path))


READERS = {"c3d": read_c3d, "trc": read_trc, "vicon_csv": read_vicon_trajectories, "wide_csv": read_wide_csv}
