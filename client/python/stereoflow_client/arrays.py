"""Published blobs as numpy arrays, without copying them.

A ``PointCloud`` (``stereoflow.v1.FlowFrame.points``) declares its fields (name, type, offset)
and a stride; :func:`points_array` turns that declaration into a numpy structured dtype and
views the blob through it, so reading 10 000 points costs no Python loop and no copy.
"""

from __future__ import annotations

from typing import Any, Iterable, Optional

import numpy as np

from stereoflow.v1 import common_pb2

_NUMPY_TYPE = {
    common_pb2.PackedField.UINT8: np.dtype("u1"),
    common_pb2.PackedField.INT8: np.dtype("i1"),
    common_pb2.PackedField.UINT16: np.dtype("<u2"),
    common_pb2.PackedField.INT16: np.dtype("<i2"),
    common_pb2.PackedField.UINT32: np.dtype("<u4"),
    common_pb2.PackedField.INT32: np.dtype("<i4"),
    common_pb2.PackedField.FLOAT32: np.dtype("<f4"),
    common_pb2.PackedField.FLOAT64: np.dtype("<f8"),
}


def _dtype(fields: Iterable[Any], stride: int, what: str) -> np.dtype:
    names, formats, offsets = [], [], []
    for f in fields:
        t = _NUMPY_TYPE.get(f.type)
        if t is None:
            raise ValueError(f"{what}: field {f.name} has a type numpy cannot view ({f.type})")
        if f.offset + t.itemsize > stride:
            raise ValueError(f"{what}: field {f.name} at offset {f.offset} exceeds the stride "
                             f"{stride}")
        names.append(f.name)
        formats.append(t)
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": stride})


def points_array(cloud: Any, what: str = "points") -> np.ndarray:
    """The points of a ``PointCloud`` as a read-only numpy structured array, one record per
    point, one named field per declared field (e.g. ``a["x"]``, ``a["y"]``, ``a["z"]``), viewing
    the message's bytes (no copy; the array keeps them alive).

    An empty cloud (no points, or a latest-value reply asked without the blob) gives an array of
    length 0. A blob whose size does not match ``count * point_stride`` raises ``ValueError``.
    """
    stride = cloud.point_stride
    if cloud.count == 0 or not cloud.data:
        if stride == 0:
            return np.zeros(0, dtype=[(f.name, _NUMPY_TYPE.get(f.type, np.dtype("<f4")))
                                      for f in cloud.fields])
        return np.zeros(0, dtype=_dtype(cloud.fields, stride, what))
    if stride == 0 or len(cloud.data) != cloud.count * stride:
        raise ValueError(f"{what}: {len(cloud.data)} bytes for {cloud.count} x {stride}")
    return np.frombuffer(cloud.data, dtype=_dtype(cloud.fields, stride, what), count=cloud.count)


def xyz(cloud: Any) -> np.ndarray:
    """The points' positions as an (N, 3) float64 array (a copy: the fields are interleaved)."""
    a = points_array(cloud)
    if len(a) == 0:
        return np.zeros((0, 3))
    return np.stack([a["x"], a["y"], a["z"]], axis=1).astype(np.float64)


def grid_array(depth_flow: Any) -> Optional[np.ndarray]:
    """The depth-flow grid of a ``DepthFlowFrame`` (asked with ``include_grid``) as a structured
    array viewing its blob, or None when the frame carries no grid."""
    grid = depth_flow.grid
    if grid.count == 0 or not grid.data:
        return None
    return points_array(grid, what="grid")
