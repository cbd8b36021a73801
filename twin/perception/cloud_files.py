"""Point cloud file parsers (PLY, PCD, XYZ) that cannot crash or balloon the process.

Uploads are untrusted: open3d's PLY reader (RPly) aborts the whole process on a header line of
about 1 kB, and it allocates whatever point count a header declares. These readers are plain
numpy: every header is checked against fixed limits and every declared count against the
bytes actually present *before* anything is allocated, so the largest array a file can make is
``MAX_POINTS`` × 3 float64 (120 MB) and never more than its own size allows.

Supported: PLY ``ascii`` / ``binary_little_endian`` / ``binary_big_endian`` (the ``vertex``
element's scalar ``x``, ``y``, ``z``; other elements are skipped), PCD ``ascii`` / ``binary``
(``binary_compressed`` is refused: re-save with ``binary``), and text XYZ files (``.xyz``,
``.xyzn``, ``.xyzrgb``, ``.pts``: the first three columns of each row).
"""

from __future__ import annotations

import io
import re

import numpy as np

from twin.perception.errors import PerceptionError

MAX_POINTS = 5_000_000  # points in one cloud file (documented in docs/server.md)
MAX_HEADER_BYTES = 64 * 1024
MAX_HEADER_LINE = 1024  # bytes; RPly aborted the process on ~1,030
MAX_PROPERTIES = 256  # per PLY element / PCD fields
MAX_ELEMENTS = 64  # PLY elements
MAX_TEXT_ROW = 4096  # bytes of one text row (ASCII PLY/PCD, XYZ)
LZF_MAX_RATIO = 90  # LZF expands at most 264 bytes from 3

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8"}
PCD_TYPES.update({(k, s): f"{k.lower()}{s}" for k in "IU" for s in (1, 2, 4, 8)})
_COUNT = re.compile(r"[0-9]{1,12}")


def parse_cloud(data: bytes, suffix: str, name: str) -> np.ndarray:
    """The (N, 3) float64 points of a cloud file's bytes; ``suffix`` picks the format."""
    if suffix == ".ply":
        return parse_ply(data, name)
    if suffix == ".pcd":
        return parse_pcd(data, name)
    return parse_xyz(data, name, skip_count_line=suffix == ".pts")


def _unreadable(name: str, fmt: str, why: str) -> PerceptionError:
    return PerceptionError(f"{name} holds no points: it is not a readable {fmt} cloud ({why})")


def _header_lines(data: bytes, end: re.Pattern, name: str, fmt: str) -> tuple[list[str], int]:
    """The header's text lines (up to and including the one ``end`` matches); body offset."""
    lines, pos = [], 0
    while True:
        nl = data.find(b"\n", pos, pos + MAX_HEADER_LINE + 2)
        if nl < 0:
            if len(data) - pos > MAX_HEADER_LINE:
                raise _unreadable(name, fmt, f"a header line is over {MAX_HEADER_LINE} bytes")
            raise _unreadable(name, fmt, "the header never ends")
        raw = data[pos:nl].rstrip(b"\r")
        if len(raw) > MAX_HEADER_LINE:
            raise _unreadable(name, fmt, f"a header line is over {MAX_HEADER_LINE} bytes")
        pos = nl + 1
        if pos > MAX_HEADER_BYTES:
            raise _unreadable(name, fmt, f"the header is over {MAX_HEADER_BYTES // 1024} kB")
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise _unreadable(name, fmt, "the header is not ASCII text") from None
        lines.append(line)
        if end.match(line):
            return lines, pos


def _count(text: str, what: str, name: str, fmt: str) -> int:
    if not _COUNT.fullmatch(text):
        raise _unreadable(name, fmt, f"{what} {text[:40]!r} is not a count")
    return int(text)


def _check_points(n: int, name: str) -> None:
    if n > MAX_POINTS:
        raise PerceptionError(
            f"{name} declares {n:,} points; the studio takes at most {MAX_POINTS:,} per cloud "
            "(downsample it, e.g. a 2 mm voxel grid)"
        )


def _short(name: str, n: int, unit: str, need: int, have: int) -> PerceptionError:
    return PerceptionError(
        f"{name} declares {n:,} {unit} ({need:,} bytes) but holds only {have:,} bytes of data: "
        "the file is truncated or its header is wrong"
    )


def _xyz_columns(records: np.ndarray, fields: tuple[str, str, str]) -> np.ndarray:
    out = np.empty((len(records), 3), np.float64)
    for i, f in enumerate(fields):
        out[:, i] = records[f]
    return out


def _longest_row(data: bytes, offset: int, chunk: int = 1 << 24) -> int:
    """The longest line from ``offset`` on, in bytes (scanned in chunks: no copy of ``data``)."""
    view = np.frombuffer(data, np.uint8)
    longest, line_start = 0, offset
    for at in range(offset, len(data), chunk):
        ends = np.flatnonzero(view[at : at + chunk] == 10) + at
        if len(ends):
            longest = max(longest, int(ends[0]) - line_start, int(np.diff(ends).max(initial=1)) - 1)
            line_start = int(ends[-1]) + 1
    return max(longest, len(data) - line_start)


def _loadtxt(data: bytes, offset: int, rows: int, cols: tuple[int, int, int], name: str):
    """``rows`` text rows from ``offset`` (at most), columns ``cols``, as float64 (M, 3).

    Rows over ``MAX_TEXT_ROW`` bytes are refused first: numpy's text reader keeps every field
    of a row, so one 20 MB row would cost 280 MB.
    """
    if _longest_row(data, offset) > MAX_TEXT_ROW:
        raise PerceptionError(f"{name}: a point row is over {MAX_TEXT_ROW} bytes")
    stream = io.BytesIO(data)
    stream.seek(offset)
    text = io.TextIOWrapper(stream, encoding="ascii", errors="strict")
    try:
        arr = np.loadtxt(text, dtype=np.float64, usecols=cols, max_rows=rows, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise PerceptionError(f"{name}: a point row is not numbers ({first})") from None
    return arr.reshape(-1, 3)


# -- PLY ------------------------------------------------------------------------------------
_PLY_END = re.compile(r"end_header$")


def parse_ply(data: bytes, name: str) -> np.ndarray:
    """The vertices (x, y, z) of a PLY file."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise _unreadable(name, "PLY", "it does not start with 'ply'")
    lines, body = _header_lines(data, _PLY_END, name, "PLY")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, ...]]]] = []
    for line in lines[1:-1]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            if len(elements) >= MAX_ELEMENTS:
                raise _unreadable(name, "PLY", f"over {MAX_ELEMENTS} elements")
            elements.append((words[1], _count(words[2], "element count", name, "PLY"), []))
        elif words[0] == "property" and elements:
            props = elements[-1][2]
            types = words[2:4] if len(words) == 5 and words[1] == "list" else words[1:2]
            if len(words) not in (3, 5) or any(t not in PLY_TYPES for t in types):
                raise _unreadable(name, "PLY", f"property line {line[:80]!r} is not supported")
            if len(props) >= MAX_PROPERTIES:
                raise _unreadable(name, "PLY", f"over {MAX_PROPERTIES} properties")
            props.append(tuple(words[1:]))
        else:
            raise _unreadable(name, "PLY", f"header line {line[:80]!r} is not PLY")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _unreadable(name, "PLY", f"format {fmt!r} is not ascii or binary")
    index = next((i for i, e in enumerate(elements) if e[0] == "vertex"), None)
    if index is None:
        raise _unreadable(name, "PLY", "it has no vertex element")
    _, n, props = elements[index]
    _check_points(n, name)
    if any(p[0] == "list" for p in props):
        raise _unreadable(name, "PLY", "vertex properties must be scalars, not lists")
    names = [p[1] for p in props]
    if not {"x", "y", "z"} <= set(names) or len(set(names)) != len(names):
        raise _unreadable(name, "PLY", "the vertex element needs one x, y and z property")
    if fmt == "ascii":
        return _ply_ascii(data, body, elements[:index], n, names, name)
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body
    for ename, count, eprops in elements[:index]:
        if any(p[0] == "list" for p in eprops):
            raise _unreadable(name, "PLY", f"element {ename!r} before the vertices holds lists")
        offset += count * sum(np.dtype(PLY_TYPES[p[0]]).itemsize for p in eprops)
    dtype = np.dtype([(p[1], order + PLY_TYPES[p[0]]) for p in props])
    need = n * dtype.itemsize
    if offset + need > len(data):
        raise _short(name, n, "vertices", need, max(len(data) - offset, 0))
    records = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
    return _xyz_columns(records, ("x", "y", "z"))


def _ply_ascii(data: bytes, body: int, before, n: int, names: list[str], name: str):
    min_row = 2 * len(names)  # one digit and a separator per value
    if n * min_row > len(data) - body:
        raise _short(name, n, "vertices", n * min_row, len(data) - body)
    if sum(count for _, count, _ in before) > MAX_POINTS:
        raise _unreadable(name, "PLY", f"over {MAX_POINTS:,} rows before the vertices")
    pos = body
    for _, count, _ in before:  # one line per element instance
        if count > len(data) - pos:
            raise _short(name, count, "rows", count, len(data) - pos)
        for _ in range(count):
            nl = data.find(b"\n", pos)
            if nl < 0:
                raise _unreadable(name, "PLY", "the data ends before the vertices")
            pos = nl + 1
    cols = (names.index("x"), names.index("y"), names.index("z"))
    points = _loadtxt(data, pos, n, cols, name) if n else np.zeros((0, 3))
    if len(points) != n:
        raise PerceptionError(
            f"{name} declares {n:,} vertices but holds {len(points):,} rows: it is truncated"
        )
    return points


# -- PCD ------------------------------------------------------------------------------------
_PCD_END = re.compile(r"DATA\s")
_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS")


def parse_pcd(data: bytes, name: str) -> np.ndarray:
    """The x, y, z fields of a PCD file (ascii or binary)."""
    lines, body = _header_lines(data, _PCD_END, name, "PCD")
    head: dict[str, list[str]] = {}
    for line in lines:
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if words[0] == "DATA" or words[0] in _PCD_KEYS:
            head[words[0]] = words[1:]
        else:
            raise _unreadable(name, "PCD", f"header line {line[:80]!r} is not PCD")
    fields = head.get("FIELDS", [])
    if not 3 <= len(fields) <= MAX_PROPERTIES or not {"x", "y", "z"} <= set(fields):
        raise _unreadable(name, "PCD", "FIELDS must list x, y and z")
    named = [f for f in fields if f != "_"]  # "_" pads are unnamed
    if len(set(named)) != len(named):
        raise _unreadable(name, "PCD", "FIELDS repeats a name")
    counts = [_count(c, "COUNT", name, "PCD") for c in head.get("COUNT", ["1"] * len(fields))]
    sizes = [_count(s, "SIZE", name, "PCD") for s in head.get("SIZE", [])]
    types = head.get("TYPE", [])
    if not len(sizes) == len(types) == len(counts) == len(fields):
        raise _unreadable(name, "PCD", "FIELDS, SIZE, TYPE and COUNT differ in length")
    if any((t, s) not in PCD_TYPES for t, s in zip(types, sizes, strict=True)):
        raise _unreadable(name, "PCD", "a field's TYPE/SIZE is not I/U 1-8 or F 4/8")
    if any(not 1 <= c <= 4096 for c in counts):
        raise _unreadable(name, "PCD", "a field's COUNT is not within 1..4096")
    width = _count((head.get("WIDTH") or ["0"])[0], "WIDTH", name, "PCD")
    height = _count((head.get("HEIGHT") or ["1"])[0], "HEIGHT", name, "PCD")
    n = _count((head.get("POINTS") or [str(width * height)])[0], "POINTS", name, "PCD")
    _check_points(n, name)
    if width * height != n:
        raise _unreadable(name, "PCD", f"WIDTH × HEIGHT = {width * height} but POINTS = {n}")
    mode = (head.get("DATA") or [""])[0]
    for f in ("x", "y", "z"):
        if counts[fields.index(f)] != 1:
            raise _unreadable(name, "PCD", f"field {f} must have COUNT 1")
    if mode == "ascii":
        starts = np.cumsum([0, *counts[:-1]])
        cols = tuple(int(starts[fields.index(f)]) for f in ("x", "y", "z"))
        min_row = 2 * sum(counts)
        if n * min_row > len(data) - body:
            raise _short(name, n, "points", n * min_row, len(data) - body)
        points = _loadtxt(data, body, n, cols, name) if n else np.zeros((0, 3))
        if len(points) != n:
            raise PerceptionError(
                f"{name} declares {n:,} points but holds {len(points):,} rows: it is truncated"
            )
        return points
    if mode == "binary":
        spec = []
        for i, (f, t, s, c) in enumerate(zip(fields, types, sizes, counts, strict=True)):
            label = f if f != "_" else f"_pad{i}"
            spec.append((label, "<" + PCD_TYPES[(t, s)], (c,) if c > 1 else ()))
        dtype = np.dtype(spec)
        need = n * dtype.itemsize
        if body + need > len(data):
            raise _short(name, n, "points", need, len(data) - body)
        records = np.frombuffer(data, dtype=dtype, count=n, offset=body)
        return _xyz_columns(records, ("x", "y", "z"))
    if mode == "binary_compressed":
        return _pcd_compressed(data, body, n, fields, types, sizes, counts, name)
    raise _unreadable(name, "PCD", f"DATA {mode!r} is not ascii or binary")


def _pcd_compressed(data, body, n, fields, types, sizes, counts, name) -> np.ndarray:
    """binary_compressed: uint32 compressed and raw sizes, then LZF of the fields one by one."""
    if len(data) - body < 8:
        raise _short(name, n, "points", 8, len(data) - body)
    packed, raw = np.frombuffer(data, "<u4", 2, body).tolist()
    widths = [s * c for s, c in zip(sizes, counts, strict=True)]
    if raw != n * sum(widths):
        raise _unreadable(name, "PCD", f"{raw} uncompressed bytes do not fit {n} points")
    if body + 8 + packed > len(data):
        raise _short(name, n, "points", packed, len(data) - body - 8)
    if raw > LZF_MAX_RATIO * packed + 64:  # a 3-byte back reference copies at most 264 bytes
        raise _unreadable(name, "PCD", f"{packed} compressed bytes cannot hold {raw} bytes")
    flat = lzf_decompress(data[body + 8 : body + 8 + packed], raw, name)
    out = np.empty((n, 3), np.float64)
    starts = np.cumsum([0, *widths[:-1]]) * n
    for i, f in enumerate(("x", "y", "z")):
        k = fields.index(f)
        dtype = "<" + PCD_TYPES[(types[k], sizes[k])]
        out[:, i] = np.frombuffer(flat, dtype, n, int(starts[k]))
    return out


def lzf_decompress(src: bytes, size: int, name: str) -> bytearray:
    """LZF (liblzf) decompression into exactly ``size`` bytes; any overrun is refused."""
    out = bytearray(size)
    ip = op = 0
    end = len(src)
    bad = _unreadable(name, "PCD", "its compressed data is corrupt")
    while ip < end:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:  # a literal run of ctrl + 1 bytes
            length = ctrl + 1
            if ip + length > end or op + length > size:
                raise bad
            out[op : op + length] = src[ip : ip + length]
            ip += length
            op += length
            continue
        length = ctrl >> 5  # a back reference
        if length == 7:
            if ip >= end:
                raise bad
            length += src[ip]
            ip += 1
        if ip >= end:
            raise bad
        ref = op - ((ctrl & 0x1F) << 8) - src[ip] - 1
        ip += 1
        length += 2
        if ref < 0 or op + length > size:
            raise bad
        stop = op + length
        while op < stop:  # overlapping copies repeat [ref, op): double the run each time
            chunk = min(stop - op, op - ref)
            out[op : op + chunk] = out[ref : ref + chunk]
            op += chunk
    if op != size:
        raise bad
    return out


# -- XYZ ------------------------------------------------------------------------------------
def parse_xyz(data: bytes, name: str, *, skip_count_line: bool = False) -> np.ndarray:
    """The first three columns of a whitespace-separated text file (one point a row)."""
    rows = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
    _check_points(rows - (1 if skip_count_line else 0), name)
    start = 0
    if skip_count_line:  # .pts: the first line may be the point count
        nl = data.find(b"\n")
        first = data[: nl if nl >= 0 else len(data)].split()
        if len(first) == 1:
            start = nl + 1 if nl >= 0 else len(data)
    if not data[start:].strip():
        return np.zeros((0, 3))
    return _loadtxt(data, start, rows, (0, 1, 2), name)
