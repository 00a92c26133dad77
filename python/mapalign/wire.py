"""The wire format of proto/mapalign/v1/mapalign.proto, done for the caller: point bytes
(little-endian float32 x, y, z), ~64 KiB chunks, the FNV-1a 64 checksum, row-major poses."""

import numpy as np

BYTES_PER_POINT = 12
DEFAULT_CHUNK_POINTS = 65536 // BYTES_PER_POINT  # as the C++ client (proto/convert.h)
RECENTRE_THRESHOLD = 1000.0  # [m] as core/cloud/io.h: farther bounding-box centres are recentred

_FNV_OFFSET = 14695981039346656037
_FNV_PRIME = 1099511628211
_MASK = (1 << 64) - 1


def fnv1a64(data, h=_FNV_OFFSET):
    """FNV-1a 64 of `data` (bytes), continuing from `h` (the checksum of a stream's point bytes)."""
    for b in data:
        h = ((h ^ b) * _FNV_PRIME) & _MASK
    return h


def as_points(points):
    """An (N, 3) float64 array of the finite rows of `points` (anything numpy reads as N x 3), and
    how many rows were dropped as NaN / Inf. Raises ValueError for another shape."""
    a = np.asarray(points, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {a.shape}")
    finite = np.isfinite(a).all(axis=1)
    return a[finite], int((~finite).sum())


def recentre(points):
    """(points - offset, offset): the offset is the rounded bounding-box centre when that is over
    RECENTRE_THRESHOLD from the origin (float32 keeps ~1 mm only near it), else zero."""
    if len(points) == 0:
        return points, np.zeros(3)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    if np.linalg.norm(centre) > RECENTRE_THRESHOLD:
        offset = np.round(centre)
        return points - offset, offset
    return points, np.zeros(3)


def point_bytes(points):
    """The points as the wire's bytes (little-endian float32 triples)."""
    return np.ascontiguousarray(points, dtype="<f4").tobytes()


def chunks(data, chunk_points=DEFAULT_CHUNK_POINTS):
    """The point bytes in slices of `chunk_points` whole points."""
    step = max(1, int(chunk_points)) * BYTES_PER_POINT
    for i in range(0, len(data), step):
        yield data[i:i + step]


def matrix_to_wire(T):
    """16 row-major numbers of a 4x4 matrix. Raises ValueError for another shape."""
    m = np.asarray(T, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"a pose must be 4x4, got shape {m.shape}")
    return [float(x) for x in m.reshape(16)]


def matrix_from_wire(values):
    """The 4x4 matrix of 16 row-major numbers."""
    return np.array(list(values), dtype=np.float64).reshape(4, 4)


def translate(offset):
    """The 4x4 translation by `offset`."""
    T = np.eye(4)
    T[:3, 3] = offset
    return T
