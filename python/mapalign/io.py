"""Optional readers of point files into (N, 3) float64 arrays: PCD (ascii, binary) and PLY (ascii,
binary little-endian), the x, y, z fields only. Anything else raises ValueError with the reason."""

import os

import numpy as np

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def read_cloud(path):
    """The x, y, z of a .pcd or .ply file as an (N, 3) float64 array."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".pcd", ".ply"):
        raise ValueError(f"{path}: unknown extension (expected .pcd or .ply)")
    with open(path, "rb") as f:
        data = f.read()
    return _read_pcd(data, path) if ext == ".pcd" else _read_ply(data, path)


def _xyz(rows, names, path):
    try:
        return np.stack([np.asarray(rows[n], dtype=np.float64) for n in ("x", "y", "z")], axis=1)
    except (KeyError, ValueError) as e:
        raise ValueError(f"{path}: no x, y, z fields ({', '.join(names)})") from e


def _read_pcd(data, path):
    header = {}
    pos = 0
    while "DATA" not in header:
        end = data.find(b"\n", pos)
        if end < 0:
            raise ValueError(f"{path}: PCD header without a DATA line")
        line = data[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if line and not line.startswith("#"):
            key, _, rest = line.partition(" ")
            header[key.upper()] = rest.split()
    try:
        names = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
        n = int(header["POINTS"][0]) if "POINTS" in header else \
            int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    except (KeyError, ValueError, IndexError) as e:
        raise ValueError(f"{path}: malformed PCD header") from e
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise ValueError(f"{path}: PCD FIELDS, SIZE, TYPE and COUNT disagree")
    kind = header["DATA"][0].lower()
    if kind == "ascii":
        text = data[pos:].decode("ascii", "replace").split("\n")
        values = np.array([l.split() for l in text if l.strip()][:n], dtype=np.float64)
        if values.ndim != 2 or values.shape[0] != n or values.shape[1] < sum(counts):
            raise ValueError(f"{path}: {values.shape[0] if values.ndim == 2 else 0} ascii rows, "
                             f"header says {n}")
        col = np.cumsum([0] + counts)
        rows = {name: values[:, col[i]] for i, name in enumerate(names)}
        return _xyz(rows, names, path)
    if kind == "binary":
        try:
            dtype = np.dtype([(name, "<" + _PCD_TYPES[(t.upper(), s)], (c,) if c > 1 else ())
                              for name, s, t, c in zip(names, sizes, types, counts)])
        except KeyError as e:
            raise ValueError(f"{path}: unknown PCD field type {e}") from e
        if len(data) - pos < n * dtype.itemsize:
            raise ValueError(f"{path}: truncated: {n} points need {n * dtype.itemsize} bytes")
        rows = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
        return _xyz(rows, names, path)
    raise ValueError(f"{path}: PCD DATA {kind} is not read here (ascii and binary are)")


def _read_ply(data, path):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    body = data.index(b"\n", end) + 1
    lines = data[:end].decode("ascii", "replace").split("\n")
    fmt, n, props, in_vertex, before = None, 0, [], False, 0
    for line in lines:
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            in_vertex = w[1] == "vertex"
            if in_vertex:
                n = int(w[2])
            elif not props:
                before += 1  # an element before the vertices
        elif w[0] == "property" and in_vertex:
            if w[1] == "list":
                raise ValueError(f"{path}: list properties in the vertex element")
            if w[1] not in _PLY_TYPES:
                raise ValueError(f"{path}: unknown PLY type {w[1]}")
            props.append((w[2], _PLY_TYPES[w[1]]))
    if before:
        raise ValueError(f"{path}: elements before the vertices are not read here")
    names = [p[0] for p in props]
    if fmt == "ascii":
        text = data[body:].decode("ascii", "replace").split("\n")
        values = np.array([l.split() for l in text[:n]], dtype=np.float64)
        if values.shape != (n, len(props)):
            raise ValueError(f"{path}: {values.shape[0]} vertex rows, header says {n}")
        return _xyz({name: values[:, i] for i, name in enumerate(names)}, names, path)
    if fmt == "binary_little_endian":
        dtype = np.dtype([(name, "<" + t) for name, t in props])
        if len(data) - body < n * dtype.itemsize:
            raise ValueError(f"{path}: truncated: {n} vertices need {n * dtype.itemsize} bytes")
        return _xyz(np.frombuffer(data, dtype=dtype, count=n, offset=body), names, path)
    raise ValueError(f"{path}: PLY format {fmt} is not read here (ascii, binary_little_endian are)")
