"""The local observation of a connected vehicle (SPEC §7), shared by SUMO and training.

Two versions (``OBS_VERSIONS``); one function, ``build_observations``, builds both for the
analytic training env, the evaluation and the SUMO controller.

* **version 1** (the paper's 11 fields, below), dim 11;
* **version 2** (dim 16) = version 1 + the context a connected vehicle knows or can observe:
  ``v_e`` (the operating speed it is told, encoded (v_e - 15) / 10 clipped to [0, 1]) and
  ``mix_CAV, mix_CHV, mix_AV, mix_HV``: the shares of the four types among the vehicles within
  communication range of it (front-to-front distance < ``comm_range_m`` ahead or behind, itself
  included) -- a local estimate of the traffic mix.  The distances are the measured
  front-to-front ones in SUMO (``spacing_m``; 0 for the road's first vehicle, never read) and,
  in the analytic model, the equilibrium spacing of each vehicle's current pattern: under a
  calibrated profile the profile's (``core.equilibrium``, what SUMO measures at equilibrium; the
  training env, the evaluation and BC pass it as ``spacing_m``), in the paper's model
  v_e T + s0 + L (its capacity pair spacing; ``spacing_m`` None).  v_e is the one the env drew
  on its grid; the SUMO controller tells the front vehicle's held speed snapped to that grid
  (``core.speeds.OperatingSpeed``), which at equilibrium is the same number (``sumo.decision.told_v_e``).  So for the same road at
  equilibrium, training and SUMO build the same observation (tests/train/
  test_one_observation.py).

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

#: the newest observation version this platoonctl builds (and the default of new policies)
OBS_VERSION = 2
#: every version the loader and ``build_observations`` know
OBS_VERSIONS: tuple[int, ...] = (1, 2)
#: the paper's 11 fields (version 1; the first 11 fields of every version)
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
#: context fields version 2 appends
CONTEXT_FIELDS: tuple[str, ...] = ("v_e", "mix_CAV", "mix_CHV", "mix_AV", "mix_HV")
FIELDS_BY_VERSION: dict[int, tuple[str, ...]] = {1: OBS_FIELDS, 2: OBS_FIELDS + CONTEXT_FIELDS}
#: v_e encoding: (v_e - VE_LO) / (VE_HI - VE_LO), clipped to [0, 1] [m/s]
VE_LO_MS, VE_HI_MS = 15.0, 25.0
#: s0 + L of the analytic spacing (ModelParams defaults: 2 m + 5 m)
STANDSTILL_PLUS_LENGTH_M = 7.0
OBS_LOW = np.zeros(OBS_DIM, dtype=np.float32)
OBS_HIGH = np.ones(OBS_DIM, dtype=np.float32)

#: (field index of Y, field index of Z, offset) for the four neighbours, in field order
_NEIGHBOURS = ((3, 4, +2), (5, 6, +1), (7, 8, -1), (9, 10, -2))


def encode_type(types: NDArray[np.integer]) -> NDArray[np.float32]:
    return ((np.asarray(types, dtype=np.float32) + 1.0) / 4.0).astype(np.float32)


def encode_z(z: NDArray[np.integer]) -> NDArray[np.float32]:
    return (np.minimum(np.asarray(z), Z_CLIP) / Z_CLIP).astype(np.float32)


def obs_dim(version: int) -> int:
    """Width of an observation of this version; ValueError for an unknown version."""
    check_version(version)
    return len(FIELDS_BY_VERSION[version])


def check_version(version: object) -> int:
    if isinstance(version, bool) or version not in OBS_VERSIONS:
        known = ", ".join(map(str, OBS_VERSIONS))
        raise ValueError(f"obs_version: unknown observation version {version!r} (known: {known})")
    return int(version)  # type: ignore[call-overload]


def encode_ve(v_e: NDArray[np.floating] | float) -> NDArray[np.float32]:
    v = np.asarray(v_e, dtype=np.float64)
    return np.clip((v - VE_LO_MS) / (VE_HI_MS - VE_LO_MS), 0.0, 1.0).astype(np.float32)


def local_mix(
    types: NDArray[np.int8], spacing_m: NDArray[np.float64], comm_range_m: float
) -> NDArray[np.float32]:
    """(E, N, 4) shares of CAV, CHV, AV, HV among the vehicles within ``comm_range_m`` of each
    vehicle (front-to-front distance, ahead or behind, itself included).  ``spacing_m[:, j]`` is
    the distance of vehicle j to the one ahead (column 0 ignored)."""
    E, N = types.shape
    sp = np.asarray(spacing_m, dtype=np.float64).copy()
    sp[:, 0] = 0.0
    x = np.cumsum(sp, axis=1)  # distance behind the front vehicle, non-decreasing
    span = float(x[:, -1].max(initial=0.0)) + 2.0 * comm_range_m + 1.0
    flat = (x + span * np.arange(E)[:, None]).ravel()
    r = comm_range_m * (1.0 - 1e-12)  # strictly below the range
    lo = np.searchsorted(flat, flat - r, side="left")
    hi = np.searchsorted(flat, flat + r, side="right")
    onehot = np.zeros((E * N + 1, 4), dtype=np.int64)
    onehot[1 + np.arange(E * N), types.ravel()] = 1
    csum = np.cumsum(onehot, axis=0)
    counts = (csum[hi] - csum[lo]).astype(np.float64)
    return (counts / counts.sum(axis=1, keepdims=True)).reshape(E, N, 4).astype(np.float32)


def analytic_spacing(headway_s: NDArray[np.floating], v_e: NDArray | float) -> NDArray:
    """Equilibrium front-to-front spacing v_e T + s0 + L of each vehicle's pattern [m] in the
    paper's model (a calibrated profile's: ``core.equilibrium``)."""
    v = np.asarray(v_e, dtype=np.float64)
    v = v[:, None] if v.ndim == 1 else v
    return v * np.asarray(headway_s, dtype=np.float64) + STANDSTILL_PLUS_LENGTH_M


def build_observations(
    types: NDArray[np.integer],
    z: NDArray[np.integer],
    headway_s: NDArray[np.floating],
    out: NDArray[np.float32] | None = None,
    *,
    version: int = 1,
    v_e: float | NDArray[np.floating] | None = None,
    spacing_m: NDArray[np.floating] | None = None,
    comm_range_m: float = 300.0,
) -> NDArray[np.float32]:
    """(E, N) types, platoon positions and headways -> (E, N, D) float32 observations, D =
    ``obs_dim(version)``.

    Version 2 needs ``v_e`` (the operating speed [m/s]; a scalar or one per row (E,));
    ``spacing_m`` (E, N) are front-to-front distances to the vehicle ahead (SUMO: measured; a
    calibrated profile: ``core.equilibrium.equilibrium_spacings``), None = the paper's analytic
    equilibrium spacing of the current patterns at v_e; ``comm_range_m`` is the
    radius of the local mix estimate.  Rows of H vehicles are computed too (cheaper than
    gathering); callers pick C rows.
    """
    version = check_version(version)
    t = np.asarray(types)
    zz = np.asarray(z)
    hw = np.asarray(headway_s, dtype=np.float64)
    if t.ndim == 1:
        one = None if out is None else out[None]
        vr = v_e if v_e is None or np.ndim(v_e) == 0 else np.asarray(v_e)[None]
        sp1 = None if spacing_m is None else np.asarray(spacing_m)[None]
        return build_observations(t[None], zz[None], hw[None], one, version=version, v_e=vr,
                                  spacing_m=sp1, comm_range_m=comm_range_m)[0]
    t = check_types(t)
    E, N = t.shape
    if zz.shape != (E, N) or hw.shape != (E, N):
        raise ValueError(f"z/headway_s: shapes {zz.shape}, {hw.shape} do not match types {(E, N)}")
    if zz.size and zz.min() < 0:
        raise ValueError("z: platoon positions must be >= 0")
    dim = obs_dim(version)
    if out is not None and (out.shape != (E, N, dim) or out.dtype != np.float32):
        raise ValueError(f"out: need a float32 array of shape {(E, N, dim)}")
    ctx = _context(t, hw, version, v_e, spacing_m, comm_range_m)
    y = encode_type(t)
    ze = encode_z(zz)
    obs = np.zeros((E, N, dim), dtype=np.float32) if out is None else out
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
    if ctx is not None:
        obs[:, :, OBS_DIM:] = ctx
    return obs


def _context(t: NDArray[np.int8], hw: NDArray[np.float64], version: int,
             v_e: float | NDArray | None, spacing_m: NDArray | None,
             comm_range_m: float) -> NDArray[np.float32] | None:
    """The version-2 context fields (E, N, 5), None for version 1."""
    if version == 1:
        return None
    E, N = t.shape
    if v_e is None:
        raise ValueError("v_e (alias v_ref): observation version 2 needs the operating speed [m/s]")
    v = np.asarray(v_e, dtype=np.float64)
    if v.shape not in ((), (E,)) or not (np.isfinite(v).all() and (v > 0).all()):
        raise ValueError(f"v_e (alias v_ref): need a positive speed [m/s] or one per row ({E},), "
                         f"got {v_e!r}")
    if not (np.isfinite(comm_range_m) and comm_range_m >= 0):
        raise ValueError(f"comm_range_m: must be a finite number >= 0 [m], got {comm_range_m!r}")
    if spacing_m is None:
        sp = analytic_spacing(hw, v if v.ndim else float(v))
    else:
        sp = np.asarray(spacing_m, dtype=np.float64)
        if sp.shape != (E, N):
            raise ValueError(f"spacing_m: shape {sp.shape} does not match types {(E, N)}")
        if N > 1 and (np.isnan(sp[:, 1:]).any() or (sp[:, 1:] < 0).any()):
            raise ValueError("spacing_m: distances must be >= 0 and not NaN")
    ctx = np.empty((E, N, 5), dtype=np.float32)
    ctx[:, :, 0] = encode_ve(v)[:, None] if v.ndim else encode_ve(v)
    ctx[:, :, 1:] = local_mix(t, sp, float(comm_range_m))
    return ctx


def observe(types: NDArray[np.integer], topo: Topology, **context: object) -> NDArray[np.float32]:
    """Observations of every vehicle given the current topology (``context``: the keyword
    arguments of ``build_observations``: version, v_e, spacing_m, comm_range_m)."""
    return build_observations(types, topo.z, topo.headway_s, **context)  # type: ignore[arg-type]


def type_csum(types: NDArray[np.integer]) -> NDArray[np.int64]:
    """(N + 1, 4) running counts of CAV, CHV, AV, HV along one road (row 0 = none): the part
    of the local mix that depends on the types alone (``road_context``)."""
    t = check_types(np.asarray(types)[None])[0]
    onehot = np.zeros((t.size + 1, 4), dtype=np.int64)
    onehot[1 + np.arange(t.size), t] = 1
    return np.cumsum(onehot, axis=0)


def road_context(csum: NDArray[np.int64], spacing_m: NDArray[np.float64], v_e: float,
                 comm_range_m: float,
                 windows: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None,
                 ) -> NDArray[np.float32]:
    """The context fields (N, 5) of one road's version-2 observations -- v_e and the local
    mix -- equal to the ones ``build_observations`` writes (the same float operations, tested),
    without its batch and checks: the SUMO controller recomputes only these every round while
    the topology, and so the first 11 fields, stays the same.  ``csum`` = ``type_csum(types)``;
    ``windows`` = ``mix_windows(spacing_m, comm_range_m)`` if the caller has them."""
    n = len(spacing_m)
    ctx = np.empty((n, 5), dtype=np.float32)
    ctx[:, 0] = np.float32(min(max((float(v_e) - VE_LO_MS) / (VE_HI_MS - VE_LO_MS), 0.0), 1.0))
    if n == 0:
        return ctx
    lo, hi = mix_windows(spacing_m, comm_range_m) if windows is None else windows
    counts = (csum[hi] - csum[lo]).astype(np.float64)
    ctx[:, 1:] = counts / counts.sum(axis=1, keepdims=True)
    return ctx


def mix_windows(spacing_m: NDArray[np.float64],
                comm_range_m: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(lo, hi): the vehicles within ``comm_range_m`` of vehicle i (as ``local_mix`` counts
    them) are the road rows lo[i]:hi[i]; the local mix is a function of these and the types."""
    sp = np.array(spacing_m, dtype=np.float64)
    if sp.size:
        sp[0] = 0.0
    x = np.cumsum(sp)
    r = comm_range_m * (1.0 - 1e-12)  # strictly below the range, as local_mix
    return np.searchsorted(x, x - r, side="left"), np.searchsorted(x, x + r, side="right")


def obs_context(policy: object, v_e: float | None, spacing_m: NDArray | None = None,
                comm_range_m: float = 300.0) -> dict[str, object]:
    """Keyword arguments of ``build_observations`` for a policy (duck-typed: its
    ``obs_version``, 1 if it has none): {} for version 1, else the version, the operating speed
    v_e, the measured front-to-front distances (None = analytic) and the range of the local mix.
    The SUMO controller calls this with its told v_e and the measured spacings."""
    version = check_version(int(getattr(policy, "obs_version", 1)))
    if version == 1:
        return {}
    if v_e is None:
        raise ValueError("v_e (alias v_ref): observation version 2 needs the operating speed [m/s]")
    return {"version": version, "v_e": float(v_e), "spacing_m": spacing_m,
            "comm_range_m": float(comm_range_m)}
