"""Reading recorded trials in any of the three formats (pipeline.stages.synth.formats)."""

from __future__ import annotations

import shutil
from pathlib import Path

import ezc3d
import numpy as np
import pytest

from pipeline.core.artifacts.raw import read_subject_trials
from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
from pipeline.core.vocabulary.errors import DataError
from pipeline.stages.synth import importer
from pipeline.stages.synth.formats import (
    C3D_DEC,
    C3D_INTEL,
    C3D_MIPS,
    _c3d_fast,
    _c3d_parameters,
    detect_format,
    read_c3d,
    read_labels,
    read_recording,
    write_c3d,
    write_trc,
)
from testkit.pipeline_helpers import REPO, data_overrides, run_stage

UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"
needs_ue_adl = pytest.mark.skipif(not UE_ADL.exists(), reason="shared/data/ue_adl not present")
NAMES = ("RSHO1", "RUAR1", "RHAN1")
UE_ADL_SET = load_markerset(MARKERSET_DIR / "ue_adl.yaml")


def _markers(rng: np.random.Generator, n_frames: int = 40) -> np.ndarray:
    """(n_frames, 3, 3) positions, mm, spread over a few hundred mm."""
    base = np.array([[150.0, -280.0, 1350.0], [180.0, -150.0, 1100.0], [300.0, 200.0, 900.0]])
    return base + rng.normal(0.0, 30.0, (n_frames, len(NAMES), 3))


def _write_wide(path: Path, markers: np.ndarray, rate_hz: float = 100.0, names: tuple[str, ...] = NAMES) -> None:
    header = ["frame", "time_s"] + [f"{n}_{a}_mm" for n in names for a in "xyz"]
    lines = [",".join(header)]
    for i, frame in enumerate(markers):
        cells = ["" if np.isnan(v) else f"{v:.6f}" for v in frame.ravel()]
        lines.append(",".join([str(i), f"{i / rate_hz:.6f}", *cells]))
    path.write_text("\n".join(lines) + "\n")


# --- C3D ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_c3d_round_trip_in_any_unit_gives_mm(tmp_path: Path, rng: np.random.Generator, units: str) -> None:
    markers = _markers(rng)
    path = tmp_path / "trial.c3d"
    write_c3d(path, 100.0, NAMES, markers, units=units)
    assert ezc3d.c3d(str(path))["parameters"]["POINT"]["UNITS"]["value"] == [units]
    trial = read_recording(path)
    assert detect_format(path) == "c3d"
    assert trial.rate_hz == 100.0 and trial.marker_names == NAMES
    np.testing.assert_allclose(trial.markers_mm, markers, rtol=2e-7, atol=0)  # stored as float32


def test_c3d_invalid_residuals_and_zero_samples_are_nan(tmp_path: Path, rng: np.random.Generator) -> None:
    markers = _markers(rng, 10)
    c3d = ezc3d.c3d()
    points = np.ones((4, 3, 10))
    points[:3] = markers.transpose(2, 1, 0)
    points[:3, 1, 4] = 0.0  # an exporter's "occluded"
    residuals = np.zeros((1, 3, 10))
    residuals[0, 2, 7] = -1.0  # invalid, coordinates present
    c3d["parameters"]["POINT"]["RATE"]["value"] = [120.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ("P01:RSHO1", "P01:RUAR1", "RHAN1")
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"]["residuals"] = residuals
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [1200.0]  # analog data: ignored
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ("EMG1",)
    c3d["data"]["analogs"] = np.ones((1, 1, 100))
    c3d.write(str(tmp_path / "t.c3d"))
    trial = read_recording(tmp_path / "t.c3d")
    assert trial.marker_names == NAMES and trial.rate_hz == 120.0  # Subject: prefix stripped
    missing = np.isnan(trial.markers_mm).all(axis=2)
    assert missing.sum() == 2 and missing[4, 1] and missing[7, 2]
    assert not np.isnan(trial.markers_mm).any(axis=2)[~missing].any()


def test_c3d_with_more_than_255_points_reads_labels2(tmp_path: Path, rng: np.random.Generator) -> None:
    names = tuple(f"M{i:03d}" for i in range(300))
    markers = rng.uniform(-500.0, 500.0, (3, 300, 3))
    write_c3d(tmp_path / "big.c3d", 100.0, names, markers)
    assert "LABELS2" in ezc3d.c3d(str(tmp_path / "big.c3d"))["parameters"]["POINT"]
    assert read_recording(tmp_path / "big.c3d").marker_names == names


def test_c3d_without_points_is_refused(tmp_path: Path) -> None:
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["data"]["points"] = np.ones((4, 0, 10))
    c3d.write(str(tmp_path / "empty.c3d"))
    with pytest.raises(DataError, match=r"empty\.c3d: no 3D points"):
        read_recording(tmp_path / "empty.c3d")


def test_c3d_in_metres_labelled_mm_is_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    metres = _markers(rng) / 1000.0
    write_c3d(tmp_path / "m.c3d", 100.0, NAMES, metres)  # values in m, UNITS 'mm'
    with pytest.raises(DataError, match=r"m\.c3d: the markers span only .* mm .*'mm'.*metres labelled as mm"):
        read_recording(tmp_path / "m.c3d")
    write_c3d(tmp_path / "mm.c3d", 100.0, NAMES, _markers(rng) * 1000.0, units="m")  # mm values, UNITS 'm'
    with pytest.raises(DataError, match="mm labelled as metres"):
        read_recording(tmp_path / "mm.c3d")


def test_c3d_duplicate_labels_are_listed(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "d.c3d", 100.0, ("RSHO1", "S:RUAR1", "RUAR1"), _markers(rng))
    with pytest.raises(DataError, match=r"d\.c3d: duplicate marker label\(s\) \['RUAR1'\]"):
        read_recording(tmp_path / "d.c3d")


def test_unreadable_c3d_is_named(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng, 400))
    cut = tmp_path / "cut.c3d"
    cut.write_bytes((tmp_path / "t.c3d").read_bytes()[:1000])
    with pytest.raises(DataError, match=r"cut\.c3d"):
        read_recording(cut)


def _c3d_with_analogs(path: Path, rng: np.random.Generator) -> np.ndarray:
    """A C3D with 3 points (one zero sample, one invalid residual) and 2 analog channels at 10x the point rate."""
    markers = _markers(rng, 10)
    c3d = ezc3d.c3d()
    points = np.ones((4, 3, 10))
    points[:3] = markers.transpose(2, 1, 0)
    points[:3, 1, 4] = 0.0
    residuals = np.zeros((1, 3, 10))
    residuals[0, 2, 7] = -1.0
    c3d["parameters"]["POINT"]["RATE"]["value"] = [120.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ("P01:RSHO1", "P01:RUAR1", "RHAN1")
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"]["residuals"] = residuals
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [1200.0]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ("EMG1", "EMG2")
    c3d["data"]["analogs"] = rng.normal(size=(1, 2, 100))
    c3d.write(str(path))
    return markers


def _c3d_files(folder: Path, rng: np.random.Generator) -> list[Path]:
    many = rng.uniform(-800.0, 800.0, (30, 300, 3))
    many[3, 5] = np.nan
    write_c3d(folder / "many.c3d", 100.0, tuple(f"S:M{i:03d}" for i in range(300)), many)  # LABELS2
    write_c3d(folder / "metres.c3d", 150.0, NAMES, _markers(rng), units="m")
    _c3d_with_analogs(folder / "analogs.c3d", rng)
    return [folder / n for n in ("many.c3d", "metres.c3d", "analogs.c3d")]


def test_c3d_read_directly_equals_ezc3d(tmp_path: Path, rng: np.random.Generator) -> None:
    """The numpy reader of Intel float files gives exactly what ezc3d reads (points, NaN, labels, rate)."""
    for path in _c3d_files(tmp_path, rng):
        assert _c3d_fast(path, path.read_bytes()) is not None, path  # the direct path is taken
        direct, reference = read_c3d(path), read_c3d(path, use_ezc3d=True)
        assert direct.marker_names == reference.marker_names and direct.rate_hz == reference.rate_hz
        assert direct.markers_mm.dtype == reference.markers_mm.dtype == np.float64
        np.testing.assert_array_equal(direct.markers_mm, reference.markers_mm)
        assert read_labels(path) == direct.marker_names


def test_c3d_the_direct_reader_leaves_other_files_to_ezc3d(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng))
    data = bytearray((tmp_path / "t.c3d").read_bytes())
    start = (data[0] - 1) * 512
    for processor in (C3D_DEC, C3D_MIPS):  # other float formats and byte orders
        patched = bytearray(data)
        patched[start + 3] = processor
        assert _c3d_parameters(bytes(patched)) is None
    patched = bytearray(data)
    patched[12:16] = np.float32(0.1).tobytes()  # a positive scale: integer point data
    assert _c3d_fast(tmp_path / "t.c3d", bytes(patched)) is None


def test_c3d_cut_inside_the_point_data_names_the_frame(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng, 400))
    data = (tmp_path / "t.c3d").read_bytes()
    start = (int(np.frombuffer(data, "<u2", 1, 16)[0]) - 1) * 512  # the data start block, header word 9
    (tmp_path / "cut.c3d").write_bytes(data[: start + 300 * 3 * 16 + 20])  # cut inside frame 301 (3 points x 16 bytes)
    with pytest.raises(DataError,
                       match=r"cut\.c3d: the point data end after frame 300 of 400 \(the file is truncated\?\)"):
        read_recording(tmp_path / "cut.c3d")


def test_labels_come_from_the_header_of_every_format(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "t.c3d", 100.0, ("S:RSHO1", "RUAR1", "RHAN1"), _markers(rng))
    _write_wide(tmp_path / "w.csv", _markers(rng))
    assert read_labels(tmp_path / "t.c3d") == NAMES and read_labels(tmp_path / "w.csv") == NAMES
    write_c3d(tmp_path / "d.c3d", 100.0, ("RSHO1", "RUAR1", "RSHO1"), _markers(rng))
    with pytest.raises(DataError, match=r"d\.c3d: duplicate marker label\(s\) \['RSHO1'\]"):
        read_labels(tmp_path / "d.c3d")


@needs_ue_adl
def test_labels_of_a_vicon_export(tmp_path: Path) -> None:
    assert (read_labels(UE_ADL / "ADL001" / "ADL001DR1.csv")
            == read_recording(UE_ADL / "ADL001" / "ADL001DR1.csv").marker_names)


# --- wide CSV ------------------------------------------------------------------------------------------------


def test_wide_csv_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    markers = _markers(rng)
    markers[3, 1] = np.nan
    path = tmp_path / "wide.csv"
    _write_wide(path, markers, rate_hz=150.0)
    path.write_text(path.read_text().replace(",,,,", ",NaN,,NaN,", 1))  # "NaN" or empty: missing
    trial = read_recording(path)
    assert detect_format(path) == "wide_csv"
    assert trial.rate_hz == 150.0 and trial.marker_names == NAMES
    np.testing.assert_allclose(trial.markers_mm, markers, atol=5e-7)
    assert np.isnan(trial.markers_mm).any(axis=2).sum() == 1


def test_wide_csv_needs_uniform_time_and_a_proper_header(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "w.csv"
    _write_wide(path, _markers(rng))
    lines = path.read_text().splitlines()
    lines[6] = lines[6].replace("0.050000", "0.060000", 1)  # frame 5
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"w\.csv: time_s is not uniformly increasing \(line 7, frame 5"):
        read_recording(path)
    lines = path.read_text().splitlines()
    lines[0] = lines[0].replace("RUAR1_y_mm", "RUAR1_y_m")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"w\.csv: line 1, columns 6-8 should read RUAR1_x_mm,RUAR1_y_mm,RUAR1_z_mm"):
        read_recording(path)


def test_wide_csv_duplicate_labels_are_listed(tmp_path: Path, rng: np.random.Generator) -> None:
    _write_wide(tmp_path / "w.csv", _markers(rng), names=("A", "B", "A"))
    with pytest.raises(DataError, match=r"duplicate marker label\(s\) \['A'\]"):
        read_recording(tmp_path / "w.csv")


def _truncate_mid_line(path: Path) -> None:
    text = path.read_text(encoding="utf-8-sig").rstrip("\n")
    path.write_text(text[: text.rindex("\n") + 1 + 30])  # 30 characters into the last line


@needs_ue_adl
def test_csv_cut_in_the_middle_of_a_line_is_an_error(tmp_path: Path, rng: np.random.Generator) -> None:
    vicon = tmp_path / "ADL001DR1.csv"
    shutil.copy(UE_ADL / "ADL001" / "ADL001DR1.csv", vicon)
    _truncate_mid_line(vicon)
    with pytest.raises(DataError, match=r"ADL001DR1\.csv: line 775 has .* cells, expected 149 \(the file ends"):
        read_recording(vicon)
    wide = tmp_path / "w.csv"
    _write_wide(wide, _markers(rng))
    _truncate_mid_line(wide)
    with pytest.raises(DataError, match=r"w\.csv: line 41 has .* cells, expected 11 \(the file ends"):
        read_recording(wide)
    # Cut inside the last cell: the cell count is right, the line break is missing.
    wide.write_text(wide.read_text().rsplit("\n", 1)[0] + "\n" + "39,0.390000,1,2,3,4,5,6,7,8,9.5")
    with pytest.raises(DataError, match=r"w\.csv: line 41 has no line break: .*\(truncated\?\)"):
        read_recording(wide)


@needs_ue_adl
def test_csv_short_row_is_an_error_naming_the_line(tmp_path: Path, rng: np.random.Generator) -> None:
    vicon = tmp_path / "ADL001DR1.csv"
    lines = (UE_ADL / "ADL001" / "ADL001DR1.csv").read_text(encoding="utf-8-sig").splitlines()
    lines[99] = lines[99].rsplit(",", 3)[0]
    vicon.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"ADL001DR1\.csv: line 100 has 146 cells, expected 149"):
        read_recording(vicon)
    wide = tmp_path / "w.csv"
    _write_wide(wide, _markers(rng))
    lines = wide.read_text().splitlines()
    lines[10] += ",1.0"
    wide.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"w\.csv: line 11 has 12 cells, expected 11"):
        read_recording(wide)


@needs_ue_adl
def test_blank_line_inside_the_data_is_an_error(tmp_path: Path) -> None:
    vicon = tmp_path / "ADL001DR1.csv"
    lines = (UE_ADL / "ADL001" / "ADL001DR1.csv").read_text(encoding="utf-8-sig").splitlines()
    lines.insert(200, "")
    vicon.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"ADL001DR1\.csv: empty line 201 inside the data"):
        read_recording(vicon)


# --- OpenSim TRC -------------------------------------------------------------------------------------------


def _trc_lines(path: Path) -> list[str]:
    return path.read_text().split("\n")


def _write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines))
    return path


@pytest.mark.parametrize("units", ["mm", "m"])
def test_trc_round_trip_in_mm_or_m_gives_mm(tmp_path: Path, rng: np.random.Generator, units: str) -> None:
    markers = _markers(rng).astype(np.float32).astype(np.float64)  # a dataset's values
    markers[4, 1] = np.nan
    path = tmp_path / "trial.trc"
    write_trc(path, 150.0, NAMES, markers, units=units)
    assert _trc_lines(path)[2].split("\t")[4] == units
    trial = read_recording(path)
    assert detect_format(path) == "trc" and read_labels(path) == NAMES
    assert trial.rate_hz == 150.0 and trial.marker_names == NAMES
    assert trial.header["Units"] == units and trial.header["OrigDataStartFrame"] == "1"
    if units == "mm":  # nine significant digits give every float32 back
        np.testing.assert_array_equal(trial.markers_mm.astype(np.float32), markers.astype(np.float32))
    else:
        np.testing.assert_allclose(trial.markers_mm, markers, rtol=1e-8, atol=0)
    assert np.isnan(trial.markers_mm).any(axis=2).sum() == 1 and np.isnan(trial.markers_mm[4, 1]).all()


def _opensim_trc(path: Path, rng: np.random.Generator, n_frames: int = 30, start: int = 37,
                 rate: str = "150.00") -> np.ndarray:
    """A TRC as OpenSim and many lab exporters write it: Time to 3 decimals, a tab ending every line,
    an empty line before the data, CRLF line ends, frames numbered from ``start``, blank lines after."""
    markers = _markers(rng, n_frames)
    head = [
        "PathFileType\t4\t(X/Y/Z)\tC:\\data\\P01\\reach_01.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{n_frames}\t3\tmm\t{rate}\t{start}\t{n_frames + start}",
        "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in NAMES),
        "\t\t" + "".join(f"X{i}\tY{i}\tZ{i}\t" for i in range(1, 4)),
        "",
    ]
    rows = [f"{start + i}\t{i / float(rate):.3f}\t" + "".join(f"{v:.5f}\t" for v in frame.ravel())
            for i, frame in enumerate(markers)]
    path.write_bytes(("\r\n".join(head + rows) + "\r\n\r\n\t \t\r\n").encode())
    return markers


def test_trc_time_comes_from_the_data_rate_not_the_time_column(tmp_path: Path, rng: np.random.Generator) -> None:
    markers = _opensim_trc(tmp_path / "t.trc", rng)
    trial = read_recording(tmp_path / "t.trc")
    assert trial.rate_hz == 150.0  # 1 / (0.007 - 0.000) would be 142.9 Hz
    assert trial.header["OrigDataStartFrame"] == "37" and trial.header["OrigNumFrames"] == "67"
    np.testing.assert_allclose(trial.markers_mm, markers, atol=5e-6)
    lines = (tmp_path / "t.trc").read_text().splitlines()
    lines[2] = lines[2].replace("150.00", "100.00", 1)  # DataRate contradicts the Time column
    _write_lines(tmp_path / "wrong_rate.trc", lines + [""])
    with pytest.raises(DataError, match=r"wrong_rate\.trc: line \d+: Time .* at DataRate 100 Hz \(line 3\) .*"
                                        r"DataRate or the Time column is wrong"):
        read_recording(tmp_path / "wrong_rate.trc")


def test_trc_empty_cells_and_rows_cut_short_are_gaps(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "t.trc"
    markers = _markers(rng, 12).astype(np.float32).astype(np.float64)
    write_trc(path, 100.0, NAMES, markers)
    lines = _trc_lines(path)
    row = {i: lines[6 + i].split("\t") for i in range(12)}  # data from line 7 (after an empty line 6)
    row[2][5:8] = ["", "", ""]  # RUAR1 occluded: empty cells
    row[3][2:5] = ["nan", "-nan", "NaN"]  # RSHO1 as C++ streams print NaN
    row[4] = row[4][:5]  # cut after RSHO1: RUAR1 and RHAN1 missing
    row[5] = row[5][:9]  # cut inside RHAN1 (x only): RHAN1 missing whole
    row[6] = row[6][:5] + ["", "", "", "", "", ""]  # trailing empty cells
    row[7][10] = ""  # one coordinate empty: the sample is missing
    for i, cells in row.items():
        lines[6 + i] = "\t".join(cells)
    _write_lines(path, lines)
    got = read_recording(path).markers_mm
    missing = np.isnan(got).any(axis=2)
    expected = np.zeros((12, 3), dtype=bool)
    expected[2, 1] = expected[3, 0] = expected[7, 2] = True
    expected[4, 1:] = expected[5, 2] = expected[6, 1:] = True
    np.testing.assert_array_equal(missing, expected)
    assert np.isnan(got[missing]).all()
    np.testing.assert_array_equal(got[~missing].astype(np.float32), markers[~missing].astype(np.float32))


def test_trc_is_detected_from_its_content(tmp_path: Path, rng: np.random.Generator) -> None:
    _opensim_trc(tmp_path / "looks_like.csv", rng)
    assert detect_format(tmp_path / "looks_like.csv") == "trc"
    assert read_recording(tmp_path / "looks_like.csv").marker_names == NAMES
    assert read_labels(tmp_path / "looks_like.csv") == NAMES
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng))
    (tmp_path / "t.c3d").rename(tmp_path / "c3d_inside.trc")
    assert detect_format(tmp_path / "c3d_inside.trc") == "c3d"
    (tmp_path / "other.trc").write_text("Frame#\tTime\tA\n1\t0\t1\n")
    with pytest.raises(DataError, match=r"other\.trc: not a recording .*an OpenSim TRC file"):
        read_recording(tmp_path / "other.trc")


def _edit(line: int, old: str, new: str):
    """Replace ``old`` by ``new`` once in 1-based line ``line`` of the written TRC."""
    def apply(lines: list[str]) -> list[str]:
        assert old in lines[line - 1], (old, lines[line - 1])
        lines[line - 1] = lines[line - 1].replace(old, new, 1)
        return lines
    return apply


TRC_BAD = {
    "wrong column count": (lambda lines: lines[:8] + [lines[8] + "\t12.5"] + lines[9:],
                           r"line 9 has 12 cells, expected 11 \(Frame#, Time and 3 per marker of line 4\)"),
    "missing DataRate": (lambda lines: [lines[0], lines[1].replace("DataRate\t", "", 1),
                                        lines[2].split("\t", 1)[1], *lines[3:]],
                         r"line 2 has no DataRate keyword \(it reads 'CameraRate NumFrames"),
    "values do not match keys": (_edit(3, "\tmm", ""), r"line 3 has 7 value\(s\) for the 8 keyword\(s\) of line 2"),
    "rate not positive": (_edit(3, "100.0", "0"), r"line 3: DataRate '0' is not a positive frame rate"),
    "units cm": (_edit(3, "\tmm\t", "\tcm\t"), r"line 3: Units 'cm' is not one of \['m', 'mm'\]"),
    "NumMarkers against the names": (_edit(3, "\t3\tmm", "\t4\tmm"),
                                     r"line 4 names 3 marker\(s\), but line 3 says NumMarkers 4"),
    "NumMarkers not a number": (_edit(3, "\t3\tmm", "\tthree\tmm"), r"line 3: NumMarkers 'three' is not a whole"),
    "X/Y/Z line": (_edit(5, "Y2", "Y3"), r"line 5 should read X1 Y1 Z1 ... Z3 .*: its label 5 is 'Y3', "
                                         r"expected 'Y2'"),
    "name line": (_edit(4, "Frame#", "Frame"), r"line 4 should start with 'Frame#<tab>Time'"),
    "non-numeric cell": (lambda lines: lines[:9] + ["\t".join(c if k != 6 else "12,5" for k, c in
                                                               enumerate(lines[9].split("\t")))] + lines[10:],
                         r"line 10, column 7 \(RUAR1 Y\): '12,5' is not a number"),
    "NumFrames against the data": (lambda lines: lines[:-2] + [""], r"line 3 says NumFrames 10, but the data hold "
                                                                    r"9 frame\(s\) \(lines 7-15\)"),
    "frames not consecutive": (_edit(12, "6\t", "7\t"), r"Frame# numbers are not consecutive \(line 12\)"),
    "empty line inside": (lambda lines: lines[:10] + [""] + lines[10:],
                          r"empty line 11 inside the data \(frames follow on line 12\)"),
    "cut mid-line": (lambda lines: lines[:-2] + [lines[-2][:25]],
                     r"line 16 has no line break: the file ends in the middle of a line \(truncated\?\)"),
}


@pytest.mark.parametrize("case", list(TRC_BAD))
def test_bad_trc_is_refused_naming_file_line_and_key(tmp_path: Path, rng: np.random.Generator, case: str) -> None:
    edit, message = TRC_BAD[case]
    path = tmp_path / "bad.trc"
    write_trc(path, 100.0, NAMES, _markers(rng, 10))
    read_recording(path)  # as written: good
    _write_lines(path, edit(_trc_lines(path)))
    with pytest.raises(DataError, match=r"bad\.trc: " + message):
        read_recording(path)


# --- format detection, labels ------------------------------------------------------------------------------


@needs_ue_adl
def test_the_format_comes_from_the_content_not_the_name(tmp_path: Path, rng: np.random.Generator) -> None:
    assert detect_format(UE_ADL / "ADL001" / "ADL001DR1.csv") == "vicon_csv"
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng))
    (tmp_path / "t.c3d").rename(tmp_path / "looks_like.csv")
    assert detect_format(tmp_path / "looks_like.csv") == "c3d"
    _write_wide(tmp_path / "wide.c3d", _markers(rng))
    assert read_recording(tmp_path / "wide.c3d").marker_names == NAMES
    (tmp_path / "other.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(DataError, match=r"other\.csv: not a recording this pipeline reads"):
        read_recording(tmp_path / "other.csv")


def test_missing_labels_are_listed(tmp_path: Path, rng: np.random.Generator) -> None:
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, _markers(rng))
    trial = read_recording(tmp_path / "t.c3d")
    with pytest.raises(DataError, match=r"t\.c3d: no marker\(s\) \['RLAR1', 'STRN'\]"):
        trial.select(("RSHO1", "RLAR1", "STRN"))


# --- the UE-ADL layout ----------------------------------------------------------------------------------------


@needs_ue_adl
def test_ue_adl_layout_accepts_c3d_under_the_same_names(tmp_path: Path) -> None:
    folder = tmp_path / "ue_adl"
    (folder / "ADL002").mkdir(parents=True)
    for name in ("ADL002DR1.csv", "ADL002DR2.csv", "ADL002_static.csv"):
        shutil.copy(UE_ADL / "ADL002" / name, folder / "ADL002" / name)
    for stem in ("ADL002DR1", "ADL002_static"):
        csv = folder / "ADL002" / f"{stem}.csv"
        trial = read_recording(csv)
        write_c3d(csv.with_suffix(".c3d"), trial.rate_hz, trial.marker_names, trial.markers_mm)
        with pytest.raises(DataError, match=f"both {csv} and {csv.with_suffix('.c3d')} are .*: keep one"):
            importer.check_selection(folder, UE_ADL_SET, [2], [12], 2)
        csv.unlink()
    selection = importer.check_selection(folder, UE_ADL_SET, [2], [12], 2)
    assert [p.name for p in selection.trials.values()] == ["ADL002DR1.c3d", "ADL002DR2.csv"]
    assert selection.statics[2].name == "ADL002_static.c3d"
    for stem in ("ADL002DR1", "ADL002_static"):
        from_c3d = read_recording(folder / "ADL002" / f"{stem}.c3d")
        from_csv = read_recording(UE_ADL / "ADL002" / f"{stem}.csv")
        assert from_c3d.marker_names == from_csv.marker_names and from_c3d.rate_hz == from_csv.rate_hz
        np.testing.assert_array_equal(from_c3d.markers_mm, from_csv.markers_mm.astype(np.float32))


@needs_ue_adl
def test_ue_adl_layout_accepts_trc_under_the_same_names(tmp_path: Path) -> None:
    folder = tmp_path / "ue_adl"
    (folder / "ADL002").mkdir(parents=True)
    for stem in ("ADL002DR1", "ADL002_static"):
        trial = read_recording(UE_ADL / "ADL002" / f"{stem}.csv")
        write_trc(folder / "ADL002" / f"{stem}.trc", trial.rate_hz, trial.marker_names, trial.markers_mm)
    selection = importer.check_selection(folder, UE_ADL_SET, [2], [12], 1)
    assert [p.name for p in selection.trials.values()] == ["ADL002DR1.trc"]
    assert selection.statics[2].name == "ADL002_static.trc"
    importer.check_labels(selection, UE_ADL_SET)
    for stem in ("ADL002DR1", "ADL002_static"):
        from_trc = read_recording(folder / "ADL002" / f"{stem}.trc")
        from_csv = read_recording(UE_ADL / "ADL002" / f"{stem}.csv")
        assert from_trc.marker_names == from_csv.marker_names and from_trc.rate_hz == from_csv.rate_hz
        np.testing.assert_array_equal(from_trc.markers_mm, from_csv.markers_mm)  # the CSV's decimals, exactly


@needs_ue_adl
def test_stage_imports_c3d_trials_like_their_csv(tmp_path: Path) -> None:
    folder = tmp_path / "ue_adl"
    (folder / "ADL002").mkdir(parents=True)
    for name in ("ADL002DR1.csv", "ADL002_static.csv"):
        shutil.copy(UE_ADL / "ADL002" / name, folder / "ADL002" / name)
    csv = folder / "ADL002" / "ADL002DR1.csv"
    trial = read_recording(csv)
    write_c3d(csv.with_suffix(".c3d"), trial.rate_hz, trial.marker_names, trial.markers_mm)
    csv.unlink()
    overrides = data_overrides(tmp_path, name="rec") + [
        "dataset=ue_adl", "dataset.name=rec", "dataset.subjects=[2]", "dataset.tasks=[12]", "dataset.reps=1",
        f"dataset.recorded_dir={folder}", "rerun=off",
    ]
    _, ctx = run_stage("synth", overrides, tmp_path / "run")
    (imported,) = read_subject_trials(ctx.raw_dir, 2)
    names = UE_ADL_SET.trial_markers
    np.testing.assert_array_equal(imported.select(names), trial.select(names).astype(np.float32))


def test_c3d_integer_and_dec_files_read_as_the_intel_float_file(tmp_path: Path, rng: np.random.Generator) -> None:
    """Files ezc3d reads (integer data, the DEC processor; built by testkit.c3d_files) give the same trial, and
    the raw header check parses their parameters; ezc3d refuses MIPS files, named as unreadable."""
    from testkit.c3d_files import to_integer, to_processor

    markers = _markers(rng, 60)
    markers[7, 1] = np.nan
    write_c3d(tmp_path / "t.c3d", 100.0, NAMES, markers)
    intel = (tmp_path / "t.c3d").read_bytes()
    reference = read_c3d(tmp_path / "t.c3d")
    for name, data, tol in (("int.c3d", to_integer(intel, 0.05), 0.03), ("dec.c3d", to_processor(intel, C3D_DEC), 0.0),
                            ("decint.c3d", to_processor(to_integer(intel, 0.05), C3D_DEC), 0.03)):
        (tmp_path / name).write_bytes(data)
        assert _c3d_fast(tmp_path / name, data) is None  # read by ezc3d
        trial = read_c3d(tmp_path / name)
        assert trial.marker_names == NAMES and trial.rate_hz == 100.0
        np.testing.assert_allclose(trial.markers_mm, reference.markers_mm, atol=tol)
        assert _c3d_parameters(data, processors=(C3D_INTEL, C3D_DEC)) is not None
    (tmp_path / "mips.c3d").write_bytes(to_processor(intel, C3D_MIPS))
    assert _c3d_parameters((tmp_path / "mips.c3d").read_bytes(), processors=(C3D_MIPS,))[1]["POINT"]["RATE"][0] == 100
    with pytest.raises(DataError, match=r"mips\.c3d: not a readable C3D file .*MIPS"):
        read_recording(tmp_path / "mips.c3d")
