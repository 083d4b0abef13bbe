"""C3D files in the formats ezc3d does not write: integer point data, DEC and MIPS processors.

ezc3d writes Intel files with float data only. These builders rewrite such a
file field by field, following the C3D format: the header's words, every
parameter record (its offset word, integer and float values) and the point
data block. :func:`to_integer` turns float point data into scaled 16-bit
integers (``POINT:SCALE`` and the header's scale > 0); :func:`to_processor`
re-encodes the whole file for the DEC processor (little-endian words, VAX F
floats) or MIPS (big-endian words, IEEE floats). The files have no analog
data (the builders refuse one that has).
"""

from __future__ import annotations

import numpy as np

from pipeline.stages.synth.formats import C3D_DEC, C3D_INTEL, C3D_MIPS, _int8

#: Header words holding floats (byte offsets): the scale and the point rate.
_HEADER_FLOATS = (12, 20)


def _encode_floats(values: np.ndarray, processor: int) -> bytes:
    values = np.asarray(values, dtype=np.float32)
    if processor == C3D_MIPS:
        return values.astype(">f4").tobytes()
    if processor == C3D_DEC:
        words = (values * np.float32(4.0)).astype("<f4").view("<u2").reshape(-1, 2)[:, ::-1]
        return np.ascontiguousarray(words).tobytes()
    return values.astype("<f4").tobytes()


def _fields(buf: bytes) -> tuple[int, int, int, list[tuple[int, int, int]]]:
    """Point count, data start block, parameter section start, and every parameter field to re-encode:
    ``(byte offset, kind 2 or 4, count)`` (the records' offset words included)."""
    header = np.frombuffer(buf, "<u2", 12, 0)
    n_points, n_analog, start_block = int(header[1]), int(header[2]), int(header[8])
    start = (buf[0] - 1) * 512
    if buf[start + 3] != C3D_INTEL:
        raise ValueError("the builders start from an Intel file (what ezc3d writes)")
    if n_analog:
        raise ValueError("the builders handle files without analog data")
    fields = []
    at = start + 4
    while True:
        n_chars, gid = abs(_int8(buf[at])), _int8(buf[at + 1])
        if n_chars == 0:
            break
        pointer = at + 2 + n_chars
        offset = int(np.frombuffer(buf, "<i2", 1, pointer)[0])
        fields.append((pointer, 2, 1))  # the offset word itself
        if gid > 0:
            body = pointer + 2
            kind, n_dims = _int8(buf[body]), buf[body + 1]
            dims = list(buf[body + 2 : body + 2 + n_dims])
            if kind in (2, 4):
                fields.append((body + 2 + n_dims, kind, int(np.prod(dims)) if dims else 1))
        if offset == 0:
            break
        at = pointer + offset
    return n_points, start_block, start, fields


def to_integer(buf: bytes, scale: float = 0.05) -> bytes:
    """An Intel float C3D as the same file with scaled 16-bit integer point data (``scale`` units per step).

    Each sample's x, y, z become ``round(v / scale)``; its residual word the
    rounded residual over the scale (negative: invalid, as before).
    """
    n_points, start_block, start, _ = _fields(buf)
    out = bytearray(buf)
    out[12:16] = np.float32(scale).tobytes()
    _set_point_scale(out, start, scale)
    data = (start_block - 1) * 512
    n_frames = int(np.frombuffer(buf, "<u2", 1, 8)[0]) - int(np.frombuffer(buf, "<u2", 1, 6)[0]) + 1
    floats = np.frombuffer(buf, "<f4", 4 * n_points * n_frames, data).reshape(n_frames, n_points, 4)
    ints = np.empty(floats.shape, dtype="<i2")
    ints[..., :3] = np.round(floats[..., :3] / scale)
    ints[..., 3] = np.where(floats[..., 3] < 0, -1, np.round(floats[..., 3] / scale))
    block = ints.tobytes()
    padded = block + b"\0" * (-len(block) % 512)
    return bytes(out[:data]) + padded


def _set_point_scale(out: bytearray, start: int, scale: float) -> None:
    """Write ``scale`` into the ``POINT:SCALE`` parameter (a float) of an Intel file."""
    at = start + 4
    groups: dict[int, str] = {}
    while True:
        n_chars, gid = abs(_int8(out[at])), _int8(out[at + 1])
        if n_chars == 0:
            return
        name = bytes(out[at + 2 : at + 2 + n_chars]).decode("latin-1").upper()
        pointer = at + 2 + n_chars
        offset = int(np.frombuffer(bytes(out[pointer : pointer + 2]), "<i2")[0])
        if gid < 0:
            groups[-gid] = name
        elif name == "SCALE" and groups.get(gid) == "POINT":
            body = pointer + 2
            n_dims = out[body + 1]
            value = body + 2 + n_dims
            out[value : value + 4] = np.float32(scale).tobytes()
            return
        if offset == 0:
            return
        at = pointer + offset


def to_processor(buf: bytes, processor: int) -> bytes:
    """An Intel C3D (float or :func:`to_integer` data) re-encoded for the ``processor`` (DEC or MIPS)."""
    n_points, start_block, start, fields = _fields(buf)
    out = bytearray(buf)
    integer = float(np.frombuffer(buf, "<f4", 1, 12)[0]) > 0
    if processor == C3D_MIPS:
        # Words 2-12 (word 1 is two bytes, the parameter block and 0x50; the floats are re-encoded below).
        out[2:24] = np.frombuffer(buf, "<u2", 11, 2).astype(">u2").tobytes()
    for offset in _HEADER_FLOATS:
        out[offset : offset + 4] = _encode_floats(np.frombuffer(buf, "<f4", 1, offset), processor)
    out[start + 3] = processor
    for at, kind, count in fields:
        if kind == 4:
            out[at : at + 4 * count] = _encode_floats(np.frombuffer(buf, "<f4", count, at), processor)
        elif processor == C3D_MIPS:
            out[at : at + 2 * count] = np.frombuffer(buf, "<i2", count, at).astype(">i2").tobytes()
    data = (start_block - 1) * 512
    first, last = (int(v) for v in np.frombuffer(buf, "<u2", 2, 6))
    n_words = 4 * n_points * (last - first + 1)
    if integer:
        if processor == C3D_MIPS:
            out[data : data + 2 * n_words] = np.frombuffer(buf, "<i2", n_words, data).astype(">i2").tobytes()
    else:
        out[data : data + 4 * n_words] = _encode_floats(np.frombuffer(buf, "<f4", n_words, data), processor)
    return bytes(out)
