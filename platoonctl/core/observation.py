"""The 11-dim local observation of a connected vehicle (SPEC §7), shared by SUMO and training.

o_i = (Y_i, Z_i, dT_i, Y_{i+2}, Z_{i+2}, Y_{i+1}, Z_{i+1}, Y_{i-1}, Z_{i-1}, Y_{i-2}, Z_{i-2})

i-1, i-2 are the two vehicles ahead and i+1, i+2 the two behind (index 0 = front of road).

Encoding (OBS_VERSION 1), every field in [0, 1]:

| field | meaning | encoding |
|---|---|---|
| Y | vehicle type | (code + 1) / 4: CAV 0.25, CHV 0.5, AV 0.75, HV 1.0; missing neighbour 0 |
| Z | position in platoon | min(Z, Z_CLIP) / Z_CLIP, Z_CLIP = 32; 0 = not in a platoon or missing |
| dT | own time headway | headway / DT_SCALE, DT_SCALE = 2 s; 0 for the first vehicle of the road |

Missing neighbours (beyond either end of the sequence) are padded with Y = 0, Z = 0.
The observation of vehicle i depends only on vehicles i-2 .. i+2 (locality).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.topology import Topology
from platoonctl.core.types import check_types

OBS_VERSION = 1
OBS_DIM = 11
Z_CLIP = 32
DT_SCALE_S = 2.0

OBS_FIELDS: tuple[str, ...] = (
    "Y_i",
    "Z_i",
    "dT_i",
    "Y_i+2",
    "Z_i+2",
    "Y_i+1",
    "Z_i+1",
    "Y_i-1",
    "Z_i-1",
    "Y_i-2",
    "Z_i-2",
)
OBS_LOW = np.zeros(OBS_DIM, dtype=np.float32)
OBS_HIGH = np.ones(OBS_DIM, dtype=np.float32)

#: (field index of Y, field index of Z, offset) for the four neighbours, in field order
_NEIGHBOURS = ((3, 4, +2), (5, 6, +1), (7, 8, -1), (9, 10, -2))


def encode_type(types: NDArray[np.integer]) -> NDArray[np.float32]:
    return ((np.asarray(types, dtype=np.float32) + 1.0) / 4.0).astype(np.float32)


def encode_z(z: NDArray[np.integer]) -> NDArray[np.float32]:
    return (np.minimum(np.asarray(z), Z_CLIP) / Z_CLIP).astype(np.float32)


def build_observations(
    types: NDArray[np.integer],
    z: NDArray[np.integer],
    headway_s: NDArray[np.floating],
    out: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """(E, N) types, platoon positions and headways -> (E, N, 11) float32 observations.

    Rows of H vehicles are computed too (cheaper than gathering); callers pick C rows.
    """
    t = np.asarray(types)
    zz = np.asarray(z)
    hw = np.asarray(headway_s, dtype=np.float64)
    if t.ndim == 1:
        one = None if out is None else out[None]
        return build_observations(t[None], zz[None], hw[None], one)[0]
    t = check_types(t)
    E, N = t.shape
    if zz.shape != (E, N) or hw.shape != (E, N):
        raise ValueError(f"z/headway_s: shapes {zz.shape}, {hw.shape} do not match types {(E, N)}")
    if zz.size and zz.min() < 0:
        raise ValueError("z: platoon positions must be >= 0")
    if out is not None and (out.shape != (E, N, OBS_DIM) or out.dtype != np.float32):
        raise ValueError(f"out: need a float32 array of shape {(E, N, OBS_DIM)}")
    y = encode_type(t)
    ze = encode_z(zz)
    obs = np.zeros((E, N, OBS_DIM), dtype=np.float32) if out is None else out
    if out is not None:
        obs.fill(0.0)
    obs[:, :, 0] = y
    obs[:, :, 1] = ze
    obs[:, :, 2] = np.clip(np.nan_to_num(hw, nan=0.0) / DT_SCALE_S, 0.0, 1.0)
    for fy, fz, off in _NEIGHBOURS:
        if abs(off) >= N:
            continue
        if off > 0:  # behind: vehicle i+off exists for i < N - off
            obs[:, : N - off, fy] = y[:, off:]
            obs[:, : N - off, fz] = ze[:, off:]
        else:
            obs[:, -off:, fy] = y[:, : N + off]
            obs[:, -off:, fz] = ze[:, : N + off]
    return obs


def observe(types: NDArray[np.integer], topo: Topology) -> NDArray[np.float32]:
    """Observations of every vehicle given the current topology."""
    return build_observations(types, topo.z, topo.headway_s)
