"""Per-sample metrics of a SUMO run, written in chunks so an interrupted run keeps its data.

Files (in the run directory):
- ``timeseries.parquet`` + ``timeseries.csv``: one row per sample, columns ``TS_COLUMNS``;
- ``speeds.parquet`` / ``positions.parquet``: wide tables, ``t`` then one float32 column per
  vehicle id (in order of first appearance; vehicles present at the first sample in road order,
  front first) - speed [m/s] / position along the road [m], NaN while a vehicle is not in the
  simulation; for time-space and velocity-response plots;
- ``roles.parquet``: the same wide layout, int8 per vehicle: its platoon role (ROLE_CODES: 0
  free, 1 platoon leader, 2 member; -1 while it is not in the simulation), from the topology of
  each sample (the pictures of ``platoonctl plot`` colour by it);
- ``vehicles.parquet``: one row per column of the wide tables: vehicle, type, vType, vClass
  (``write_vehicles``, at the run's end).

The vehicle set may change between samples (departures, arrivals): every per-sample aggregate
is over the vehicles present in that sample; a sample without vehicles has n_veh = 0 and NaN
aggregates (no metric is computed from an empty sample).

Hot path: ``sample()`` only copies the state into preallocated (chunk, vehicles) buffers; the
metrics (TTCI, speed SD, VT-Micro, ...) are computed for a whole chunk at once in ``flush()``,
vectorised over samples and vehicles.  Each chunk is appended as a parquet row group and CSV
rows; the wide tables are written by ``close()`` (their columns, all vehicles ever seen, are
known only then), which also closes the parquet footers (also on Ctrl-C).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.speeds import V_RECOVERY_NO_DISTURBANCE_MS
from platoonctl.core.topology import Topology
from platoonctl.metrics.safety import ttci
from platoonctl.metrics.vtmicro import VTMicroModel, default_model, vtmicro_rates

TS_COLUMNS: tuple[str, ...] = (
    "t",  # simulated time [s]
    "n_veh",  # vehicles on the road
    "leader_speed",  # speed of the front vehicle [m/s]
    "speed_mean",  # [m/s]
    "speed_sd",  # SD of speed over vehicles [m/s]
    "speed_min",  # [m/s]
    "dev_max",  # max |v - v_recovery| over vehicles [m/s] (recovery criterion)
    "ttci_mean",  # mean TTCI over vehicles [1/s]
    "ttci_max",  # max TTCI over vehicles [1/s]
    "gap_min",  # smallest bumper-to-bumper gap [m]
    "fuel_mL_s_mean",  # VT-Micro fuel rate per vehicle [mL/s]
    "fuel_mL_s_total",  # summed over vehicles [mL/s]
    "co2_mg_s_mean",  # [mg/s]
    "co2_mg_s_total",
    "nox_mg_s_mean",  # [mg/s]
    "nox_mg_s_total",
    "n_platoons",  # platoons of size >= 2
    "platoon_mean_size",
    "platoon_max_size",
)
_COL = {c: k for k, c in enumerate(TS_COLUMNS)}
#: keys of platoonctl.metrics.vtmicro.vtmicro_rates used here
_RATE_KEYS = ("fuel_mL_s", "co2_mg_s", "nox_mg_s")
_BLOCK_VALUES = 32768
#: vClasses VT-Micro stands for (it was fitted to light-duty vehicles); vehicles of any other
#: vClass (truck, trailer, bus, coach, two-wheelers, rail, ...) are left out of fuel/CO2/NOx
LIGHT_DUTY = frozenset({"passenger", "private", "taxi", "evehicle", "delivery", "emergency",
                        "authority", "army", "vip", "hov", "custom1", "custom2", "ignoring"})
#: folder (in the run directory) of the wide tables' chunks until the run closes
SPILL_DIR = ".wide-chunks"
#: dev_max reference of chunks whose reference never became known [m/s]
PROVISIONAL_V_RECOVERY = V_RECOVERY_NO_DISTURBANCE_MS


@lru_cache(maxsize=1)
def _rates_model() -> VTMicroModel:
    """The default VT-Micro model cut to the pollutants written here (_RATE_KEYS): the same
    coefficient rows, so the same numbers (the product's rows are independent), but 3 of 5
    exponentials and a smaller product per value."""
    m = default_model()
    rows = [m.keys.index(k) for k in _RATE_KEYS]
    coef = m.coef.reshape(len(m.keys), 2, 4, 4)[rows].reshape(-1, 4, 4)
    return VTMicroModel(_RATE_KEYS, coef, m.scale[rows], m.envelope)
#: roles.parquet codes (-1: vehicle not in the simulation)
ROLE_CODES: dict[str, int] = {"free": 0, "lead": 1, "member": 2}
ABSENT_ROLE = -1


def role_codes(topo: Topology | None, n: int) -> NDArray[np.int8]:
    """ROLE_CODES of the ``n`` vehicles of a topology (road order): a platoon's first vehicle
    leads, z >= 2 follows, a vehicle alone (or without a topology) is free."""
    if topo is None or len(topo.z) != n:
        return np.zeros(n, dtype=np.int8)
    z = np.asarray(topo.z)
    lead = (z == 1) & (np.asarray(topo.size) >= 2)
    return np.where(z >= 2, 2, np.where(lead, 1, 0)).astype(np.int8)


#: per-chunk buffer budget (values per (chunk, vehicles) array): large fleets get shorter chunks
_CHUNK_VALUES = 1_000_000


def chunk_metrics(t: NDArray, P: NDArray, V: NDArray, A: NDArray, topo_stats: NDArray,
                  v_recovery: float, length_m: float | NDArray,
                  lane: NDArray | None = None) -> NDArray[np.float64]:
    """(m,) times and (m, n) positions/speeds/accelerations (NaN = vehicle absent) ->
    (m, len(TS_COLUMNS)) rows.  Columns need not be in road order; each row is sorted.
    length_m: vehicle length [m], one value or one per column (the gap uses the leader's).
    lane: (m, n) lane keys of a multi-lane road (None: one lane): each row is sorted in lane
    order (``core.lane_order``) and TTCI and gaps are against the same-lane leader."""
    if lane is not None:
        return _lane_chunk_metrics(t, P, V, A, topo_stats, v_recovery, length_m, lane)
    m, n = P.shape
    out = np.full((m, len(TS_COLUMNS)), np.nan)
    out[:, _COL["t"]] = t
    out[:, _COL["n_platoons"]:_COL["platoon_max_size"] + 1] = topo_stats
    if n == 0 or m == 0:
        out[:, _COL["n_veh"]] = 0
        return out
    present = ~np.isnan(P)
    sorted_rows = present.all() and (n < 2 or bool((P[:, :-1] >= P[:, 1:]).all()))
    L = np.broadcast_to(np.asarray(length_m, dtype=np.float64), (n,))
    if not sorted_rows:  # a vehicle missing (demand over time) or an overlap after a collision
        order = np.argsort(-np.where(present, P, -np.inf), axis=1, kind="stable")
        cnt = np.count_nonzero(present, axis=1)
        k = int(cnt.max())  # present vehicles come first (the stable sort): drop the rest
        if k == 0:
            out[:, _COL["n_veh"]] = 0
            return out
        order = order[:, :k]
        L = L[order]
        # one flat index for the three gathers (np.take_along_axis builds one per array)
        flat = order + np.arange(0, m * n, n)[:, None]
        P, V, A = (np.take(x, flat) for x in (P, V, A))
        present = np.arange(k) < cnt[:, None]
        n = k
    if present.all():  # the usual case: no masking needed
        _fill_dense(out, P, V, A, v_recovery, length_m if np.ndim(length_m) == 0 else L)
        return out
    cnt = present.sum(axis=1)
    out[:, _COL["n_veh"]] = cnt
    with np.errstate(invalid="ignore", divide="ignore"):
        Vz = np.where(present, V, 0.0)
        tt = np.where(present, ttci(np.where(present, P, -np.inf), Vz), 0.0)
        # VT-Micro only for the vehicles present (a chunk's columns include vehicles that
        # entered late or left early), summed per sample
        rows = np.repeat(np.arange(m), cnt)  # = np.nonzero(present)[0]: present come first
        rates = vtmicro_rates(V[present], A[present], _rates_model())
        mean = Vz.sum(axis=1) / cnt
        d = np.where(present, V - mean[:, None], 0.0)
        out[:, _COL["leader_speed"]] = V[:, 0]
        out[:, _COL["speed_mean"]] = mean
        out[:, _COL["speed_sd"]] = np.sqrt((d * d).sum(axis=1) / cnt)
        out[:, _COL["speed_min"]] = np.where(present, V, np.inf).min(axis=1)
        out[:, _COL["dev_max"]] = np.where(present, np.abs(V - v_recovery), -np.inf).max(axis=1)
        out[:, _COL["ttci_mean"]] = tt.sum(axis=1) / cnt
        out[:, _COL["ttci_max"]] = tt.max(axis=1)
        if n > 1:
            lead_len = L[..., :-1]
            gaps = P[:, :-1] - P[:, 1:] - lead_len
            ok = present[:, :-1] & present[:, 1:]
            g = np.where(ok, gaps, np.inf).min(axis=1)
            out[:, _COL["gap_min"]] = np.where(np.isfinite(g), g, np.nan)
        for key in ("fuel_mL_s", "co2_mg_s", "nox_mg_s"):
            tot = np.bincount(rows, weights=rates[key], minlength=m)
            out[:, _COL[key + "_total"]] = tot
            out[:, _COL[key + "_mean"]] = tot / cnt
    empty = cnt == 0
    if empty.any():  # no vehicle: no aggregate (n_veh = 0, platoon stats 0)
        out[np.ix_(empty, range(_COL["leader_speed"], _COL["n_platoons"]))] = np.nan
    return out


def _lane_chunk_metrics(t: NDArray, P: NDArray, V: NDArray, A: NDArray, topo_stats: NDArray,
                        v_recovery: float, length_m: float | NDArray,
                        lane: NDArray) -> NDArray[np.float64]:
    """``chunk_metrics`` on a multi-lane road: rows sorted by (lane, position); the first
    vehicle of each lane has no leader (TTCI 0, no gap)."""
    m, n = P.shape
    out = chunk_metrics(t, P, V, A, topo_stats, v_recovery, length_m)  # lane-free columns
    if n < 2 or m == 0:
        return out
    Ps, Vs, Ks, Ls, present = lane_sorted(P, V, lane, length_m)
    same = present[:, 1:] & present[:, :-1] & (Ks[:, 1:] == Ks[:, :-1])
    with np.errstate(invalid="ignore", divide="ignore"):
        tt = np.zeros_like(Ps)
        d = Ps[:, :-1] - Ps[:, 1:]
        dv = Vs[:, 1:] - Vs[:, :-1]
        tt[:, 1:] = np.where(same & (dv > 0), dv / np.maximum(d, 0.1), 0.0)
        cnt = present.sum(axis=1)
        out[:, _COL["ttci_mean"]] = np.where(cnt > 0, tt.sum(axis=1) / np.maximum(cnt, 1),
                                             np.nan)
        out[:, _COL["ttci_max"]] = np.where(cnt > 0, tt.max(axis=1), np.nan)
        g = np.where(same, d - Ls[:, :-1], np.inf).min(axis=1)
        out[:, _COL["gap_min"]] = np.where(np.isfinite(g), g, np.nan)
        out[:, _COL["leader_speed"]] = np.where(cnt > 0, Vs[:, 0], np.nan)
    return out


#: lane-order sort key: position minus lane key x this [m] (lanes far apart, lane 0 first)
LANE_SORT_OFFSET_M = 1e7


def lane_sorted(P: NDArray, V: NDArray, lane: NDArray, length_m: float | NDArray
                ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Each row in lane order (lane keys ascending, front to back within a lane), absent
    vehicles last: (P, V, lane, length, present), all (m, n)."""
    m, n = P.shape
    present = ~np.isnan(P)
    key = np.where(present, P - np.nan_to_num(lane, nan=0.0) * LANE_SORT_OFFSET_M, -np.inf)
    order = np.argsort(-key, axis=1, kind="stable")
    flat = order + np.arange(0, m * n, n)[:, None]
    L = np.broadcast_to(np.asarray(length_m, dtype=np.float64), (n,))
    return (np.take(P, flat), np.take(V, flat), np.take(lane, flat), L[order],
            np.take(present, flat))


def lane_rows(t: NDArray, P: NDArray, V: NDArray, lane: NDArray,
              length_m: float | NDArray) -> NDArray[np.float64]:
    """Per sample and lane: (t, lane, n_veh, speed_mean, speed_sd, ttci_mean, ttci_max,
    gap_min) rows (``LANE_COLUMNS``) of the lanes with a vehicle in that sample."""
    m, n = P.shape
    if n == 0 or m == 0:
        return np.empty((0, len(LANE_COLUMNS)))
    Ps, Vs, Ks, Ls, present = lane_sorted(P, V, lane, length_m)
    same = np.zeros_like(present)
    same[:, 1:] = present[:, 1:] & present[:, :-1] & (Ks[:, 1:] == Ks[:, :-1])
    tt = np.zeros_like(Ps)
    gap = np.full_like(Ps, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = Ps[:, :-1] - Ps[:, 1:]
        dv = Vs[:, 1:] - Vs[:, :-1]
        tt[:, 1:] = np.where(same[:, 1:] & (dv > 0), dv / np.maximum(d, 0.1), 0.0)
        gap[:, 1:] = np.where(same[:, 1:], d - Ls[:, :-1], np.inf)
    rows, cols = np.nonzero(present)
    keys = Ks[rows, cols].astype(np.int64)
    uk, lk = np.unique(keys, return_inverse=True)
    g = rows * len(uk) + lk  # one group per (sample, lane)
    ng = m * len(uk)
    cnt = np.bincount(g, minlength=ng)
    v = Vs[rows, cols]
    s1 = np.bincount(g, weights=v, minlength=ng)
    s2 = np.bincount(g, weights=v * v, minlength=ng)
    tsum = np.bincount(g, weights=tt[rows, cols], minlength=ng)
    # g is non-decreasing (rows in order, lanes ascending within a row): reduce per run
    first = np.flatnonzero(np.concatenate(([True], g[1:] != g[:-1])))
    tmax = np.zeros(ng)
    tmax[g[first]] = np.maximum.reduceat(tt[rows, cols], first)
    gmin = np.full(ng, np.inf)
    gmin[g[first]] = np.minimum.reduceat(gap[rows, cols], first)
    ok = cnt > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / cnt
        sd = np.sqrt(np.maximum(s2 / cnt - mean * mean, 0.0))
    gi = np.flatnonzero(ok)
    return np.column_stack([t[gi // len(uk)], uk[gi % len(uk)], cnt[gi], mean[gi], sd[gi],
                            tsum[gi] / cnt[gi], tmax[gi],
                            np.where(np.isfinite(gmin[gi]), gmin[gi], np.nan)])


#: columns of ``lanes.csv`` (multi-lane runs): one row per sample and lane
LANE_COLUMNS = ("t", "lane", "n_veh", "speed_mean", "speed_sd", "ttci_mean", "ttci_max",
                "gap_min")


def emission_columns(V: NDArray, A: NDArray, cls: NDArray[np.int64], n_cls: int
                     ) -> tuple[NDArray, NDArray, NDArray]:
    """VT-Micro over the vehicles of an emission class only: ``cls`` (n,) the column's class
    index, -1 = left out.  Returns (m, 3) totals per sample of fuel/CO2/NOx rates, (m,) the
    number of vehicles counted, (n_cls, 3) rate sums per class."""
    m = V.shape[0]
    inc = ~np.isnan(V) & (cls >= 0)[None, :]
    rows, cols = np.nonzero(inc)
    rates = vtmicro_rates(V[inc], A[inc], _rates_model())
    tot = np.stack([np.bincount(rows, weights=rates[k], minlength=m) for k in _RATE_KEYS], 1)
    per = np.stack([np.bincount(cls[cols], weights=rates[k], minlength=n_cls)
                    for k in _RATE_KEYS], 1)
    return tot, inc.sum(axis=1), per


def _fill_dense(out: NDArray, P: NDArray, V: NDArray, A: NDArray, v_recovery: float,
                length_m: float | NDArray) -> None:
    """chunk_metrics for rows with every vehicle present and in road order."""
    m, n = P.shape
    out[:, _COL["n_veh"]] = n
    model = _rates_model()
    # row blocks of ~32k values keep the elementwise temporaries in cache
    rb = max(1, _BLOCK_VALUES // max(n, 1))
    tt = np.empty((m, n))
    tot = np.empty((m, len(_RATE_KEYS)))
    for r0 in range(0, m, rb):
        r1 = min(m, r0 + rb)
        tt[r0:r1] = ttci(P[r0:r1], V[r0:r1])
        rates = vtmicro_rates(V[r0:r1], A[r0:r1], model)  # the agreed interface: dict
        for k, key in enumerate(_RATE_KEYS):
            tot[r0:r1, k] = rates[key].sum(axis=1)
    mean = V.mean(axis=1)
    out[:, _COL["leader_speed"]] = V[:, 0]
    out[:, _COL["speed_mean"]] = mean
    out[:, _COL["speed_sd"]] = V.std(axis=1)
    vmin = V.min(axis=1)
    out[:, _COL["speed_min"]] = vmin
    out[:, _COL["dev_max"]] = np.maximum(V.max(axis=1) - v_recovery, v_recovery - vmin)
    out[:, _COL["ttci_mean"]] = tt.mean(axis=1)
    out[:, _COL["ttci_max"]] = tt.max(axis=1)
    if n > 1:
        if np.ndim(length_m) == 0:
            out[:, _COL["gap_min"]] = (P[:, :-1] - P[:, 1:]).min(axis=1) - length_m
        else:  # per row: the leader's length
            out[:, _COL["gap_min"]] = (P[:, :-1] - P[:, 1:] - length_m[..., :-1]).min(axis=1)
    for k, key in enumerate(("fuel_mL_s", "co2_mg_s", "nox_mg_s")):
        out[:, _COL[key + "_total"]] = tot[:, k]
        out[:, _COL[key + "_mean"]] = tot[:, k] / n


class Recorder:
    def __init__(self, out_dir: Path, v_recovery: float | None, length_m: float, chunk: int = 2000,
                 write_wide: bool = True,
                 length_of: Callable[[str], float] | None = None,
                 vclass_of: Callable[[str], str] | None = None) -> None:
        """``v_recovery`` None: the reference of dev_max is not known yet (the disturbance
        vehicle's speed at the dip's start): computed chunks wait in memory until
        ``set_v_recovery`` (or ``close``, which writes them against PROVISIONAL_V_RECOVERY)."""
        self.out_dir = Path(out_dir)
        self._hold = v_recovery is None
        self.v_recovery = PROVISIONAL_V_RECOVERY if v_recovery is None else float(v_recovery)
        self._held: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self.length_m = length_m
        self.length_of = length_of  # vehicle -> length [m]; None = length_m for all
        self.vclass_of = vclass_of  # vehicle -> SUMO vClass; None = all light-duty
        #: vehicle -> vClass of every vehicle sampled (vclass_of given)
        self.vclass: dict[str, str] = {}
        self._col_vc: list[str] = []
        #: vClass -> summed fuel/CO2/NOx rates over the samples (sum x sample interval =
        #: totals); kept only when the fleet has more than one vClass
        self.vclass_rate_sums: dict[str, NDArray[np.float64]] = {}
        self.chunk = max(1, int(chunk))
        self._chunk_fixed = False
        self.write_wide = write_wide
        self._n = 0
        self._chunks: list[NDArray[np.float64]] = []
        # chunk-local columns: the vehicles seen in the current chunk
        self._col_ids: list[str] = []
        self._col_of: dict[str, int] = {}
        self._col_len: list[float] = []
        self._ids_ref: list[str] | None = None  # the caller reuses this list while it holds
        self._cols = np.zeros(0, dtype=np.int64)
        self._direct = False  # _cols is 0..n-1 over all chunk columns: plain row copies
        self._whole = False  # _direct and the buffers have exactly those columns
        self._block: tuple[int, int] | None = None  # _cols is c0..c1-1: slice copies
        self._t = np.empty(self.chunk)
        self._topo = np.zeros((self.chunk, 3))
        self._P = self._V = self._A = np.empty((self.chunk, 0))
        #: multi-lane runs: lane keys like _P (None until a sample gives lanes), per-lane
        #: rows (LANE_COLUMNS) of the flushed chunks, and the flow detector
        self._K: NDArray | None = None
        self.lane_chunks: list[NDArray[np.float64]] = []
        self.detector_m: float | None = None  # position of the flow detector [m]
        self.crossings: dict[int, int] = {}  # lane key -> vehicles that passed the detector
        self._last_P: NDArray | None = None  # last sample's positions (columns of _col_ids)
        self._last_ids: list[str] = []
        self._writers: dict[str, object] = {}
        self._csv_started = False
        # the wide tables' chunks wait for the end (their columns are every vehicle ever
        # seen): (t, ids, spill file of the float32 speeds and positions) -- on disk, not in
        # memory, so the peak RSS does not grow with the run's length
        self._wide: list[tuple[NDArray, list[str], Path]] = []
        self._seen: dict[str, int] = {}  # every vehicle ever sampled -> wide column
        self.first_pos: dict[str, float] = {}
        self.last_pos: dict[str, float] = {}
        self.closed = False
        # platoon stats (n_platoons, mean size, max size) of the last (topology, ids) pair,
        # the samples' since _topo_k0 (written into _topo when the pair changes or by flush)
        self._topo_key: Topology | None = None
        self._topo_ids: list[str] | None = None
        self._topo_stats = np.zeros(3)
        self._topo_k0 = 0
        # role segments of the chunk: (first sample, chunk columns, ROLE_CODES); the last one
        # lasts until the next change or the chunk's end
        self._roles: list[tuple[int, NDArray[np.int64], NDArray[np.int8]]] = []

    @property
    def vehicle_ids(self) -> list[str]:
        """Every vehicle sampled so far, in order of first appearance."""
        return list(self._seen)

    def _length(self, vid: str) -> float:
        return self.length_m if self.length_of is None else float(self.length_of(vid))

    def _map(self, ids: list[str]) -> None:
        """Chunk-local columns for a new id list (new vehicles get new columns)."""
        col_of = self._col_of
        nc_old = len(self._col_ids)
        for v in ids:
            if v not in col_of:
                col_of[v] = len(self._col_ids)
                self._col_ids.append(v)
                self._col_len.append(self._length(v))
                if self.vclass_of is not None:
                    vc = self.vclass.get(v)
                    if vc is None:
                        vc = self.vclass[v] = self.vclass_of(v)
                    self._col_vc.append(vc)
        nc = len(self._col_ids)
        if not self._chunk_fixed:  # the first sample fixes the chunk length for the fleet
            self._chunk_fixed = True
            self.chunk = max(1, min(self.chunk, max(64, _CHUNK_VALUES // max(nc, 1))))
            self._t = np.empty(self.chunk)
            self._topo = np.zeros((self.chunk, 3))
        if self._P.shape[1] < nc:
            cap = nc if self._P.shape[1] == 0 else max(nc, 2 * self._P.shape[1])
            for name in ("_P", "_V", "_A", *(("_K",) if self._K is not None else ())):
                old = getattr(self, name)
                new = np.full((self.chunk, cap), np.nan)
                new[: self._n, : old.shape[1]] = old[: self._n]
                setattr(self, name, new)
        elif self._n and nc > nc_old:  # new columns of a partly filled chunk: absent so far
            for arr in (self._P, self._V, self._A, *(() if self._K is None else (self._K,))):
                arr[: self._n, nc_old:nc] = np.nan
        self._cols = np.fromiter((col_of[v] for v in ids), dtype=np.int64, count=len(ids))
        self._direct = len(ids) == nc and bool((self._cols == np.arange(nc)).all())
        self._whole = self._direct and self._P.shape[1] == nc  # whole-row copies
        # vehicles left at the front, entered at the back: one block of columns c0..c1
        n = len(ids)
        c0 = int(self._cols[0]) if n else 0
        self._block = (c0, c0 + n) if n and not self._direct and bool(
            (self._cols == np.arange(c0, c0 + n)).all()) else None
        self._ids_ref = ids

    def sample(self, t: float, ids: list[str], pos: NDArray, speed: NDArray, accel: NDArray,
               topo: Topology | None, lane: NDArray | None = None) -> None:
        """Store one sample (cheap: row copies); metrics are computed per chunk.  ``lane``:
        the lane key of each vehicle on a multi-lane road."""
        if lane is not None and self._K is None:
            self._K = np.full(self._P.shape, np.nan)
        if ids is not self._ids_ref:
            self._map(ids)
        k = self._n
        if self._K is not None:
            self._K[k] = np.nan
            if lane is not None and len(ids):
                self._K[k, self._cols] = lane
        self._t[k] = t
        if self._whole:  # P[k] = row: half the cost of P[k, :n] = row
            self._P[k] = pos
            self._V[k] = speed
            self._A[k] = accel
        elif self._direct:
            n = len(ids)
            self._P[k, :n] = pos
            self._V[k, :n] = speed
            self._A[k, :n] = accel
        elif self._block is not None:
            c0, c1 = self._block
            for buf, val in ((self._P, pos), (self._V, speed), (self._A, accel)):
                row = buf[k]
                row[:c0] = np.nan
                row[c0:c1] = val
                row[c1:] = np.nan
        else:
            cols = self._cols
            for buf, val in ((self._P, pos), (self._V, speed), (self._A, accel)):
                buf[k] = np.nan
                buf[k, cols] = val
        if topo is not self._topo_key or ids is not self._topo_ids:
            self._topo_change(k, topo, ids)
        self._n = k + 1
        if self._n == self.chunk:
            self.flush()

    def _topo_change(self, k: int, topo: Topology | None, ids: list[str]) -> None:
        """Samples k0..k-1 had the platoon stats of the last (topology, ids) pair; from k on,
        those of this pair (zeros without a topology of these vehicles)."""
        self._topo[self._topo_k0:k] = self._topo_stats
        self._topo_k0, self._topo_key, self._topo_ids = k, topo, ids
        if self.write_wide:
            codes = role_codes(topo, len(ids))
            last = self._roles[-1] if self._roles else None
            if last is None or last[1] is not self._cols or not np.array_equal(last[2], codes):
                if last is not None and last[0] == k:  # replaced within the same sample
                    self._roles.pop()
                self._roles.append((k, self._cols, codes))
        if topo is not None and len(topo.z) == len(ids):
            leaders = topo.z == 1
            npl = int(np.count_nonzero(leaders))
            self._topo_stats = np.array(
                (npl, float(topo.size[leaders].mean()) if npl else 0.0,
                 int(topo.size.max()) if len(ids) else 0), dtype=np.float64)
        else:
            self._topo_stats = np.zeros(3)

    # -- output
    def flush(self) -> None:
        if self._n == 0:
            return
        m, nc = self._n, len(self._col_ids)
        self._topo[self._topo_k0:m] = self._topo_stats
        self._topo_k0 = 0
        P, V, A = self._P[:m, :nc], self._V[:m, :nc], self._A[:m, :nc]
        lengths: float | NDArray = self.length_m
        if self.length_of is not None and self._col_len:
            lens = np.asarray(self._col_len, dtype=np.float64)
            # one length for all (the shipped scenarios): the scalar path
            lengths = float(lens[0]) if (lens == lens[0]).all() else lens
        K = None if self._K is None else self._K[:m, :nc]
        block = chunk_metrics(self._t[:m], P, V, A, self._topo[:m], self.v_recovery, lengths,
                              K)
        if K is not None:
            self.lane_chunks.append(lane_rows(self._t[:m], P, V, K, lengths))
            self._count_crossings(P, K)
        if self._col_vc and len(set(self._col_vc)) > 1 or (
                self._col_vc and self._col_vc[0] not in LIGHT_DUTY):
            self._emissions_by_class(block, V, A)
        if self._hold:  # dev_max is re-based once the reference is known
            self._held.append((block, np.where(np.isnan(V), -np.inf, V).max(axis=1)
                               if V.shape[1] else np.full(m, np.nan)))
        else:
            self._emit(block)
        self._track(P)
        if self.write_wide:
            self._wide.append((self._t[:m].copy(), list(self._col_ids),
                               self._spill(V.astype(np.float32), P.astype(np.float32),
                                           self._chunk_roles(m, nc))))
        self._n = 0
        # the next chunk starts with the vehicles of the last sample
        ids = self._ids_ref or []
        self._col_ids, self._col_of, self._col_len, self._col_vc = [], {}, [], []
        self._ids_ref = None
        if ids:
            self._map(ids)
        # the current role segment goes on, in the new chunk's columns
        self._roles = [(0, self._cols, self._roles[-1][2])] if ids and self._roles else []

    def _chunk_roles(self, m: int, nc: int) -> NDArray[np.int8]:
        """(m, nc) ROLE_CODES of the chunk's samples (ABSENT_ROLE where a vehicle is not)."""
        R = np.full((m, nc), ABSENT_ROLE, dtype=np.int8)
        segs = self._roles
        for i, (k0, cols, codes) in enumerate(segs):
            k1 = segs[i + 1][0] if i + 1 < len(segs) else m
            if k1 > k0 and len(cols):
                R[k0:k1, cols] = codes
        return R

    def _count_crossings(self, P: NDArray, K: NDArray) -> None:
        """Vehicles passing the flow detector (``detector_m``) in this chunk, by the lane
        they passed it in (a crossing between chunks counts with the first sample after)."""
        x = self.detector_m
        if x is None:
            return
        prev = np.full(P.shape[1], np.nan)
        if self._last_P is not None:
            last = dict(zip(self._last_ids, self._last_P.tolist(), strict=True))
            prev = np.array([last.get(v, np.nan) for v in self._col_ids])
        before = np.vstack([prev[None, :], P[:-1]])
        hit = (before < x) & (P >= x)
        rows, cols = np.nonzero(hit)
        for key in K[rows, cols].astype(np.int64).tolist():
            self.crossings[key] = self.crossings.get(key, 0) + 1
        self._last_P = P[-1].copy()
        self._last_ids = list(self._col_ids)

    def _emissions_by_class(self, block: NDArray, V: NDArray, A: NDArray) -> None:
        """Fuel/CO2/NOx columns of a chunk over the light-duty vehicles only, and the rate
        sums per vClass (a fleet of one light-duty vClass skips this: its totals are the
        time series')."""
        names = sorted(set(self._col_vc))
        light = [vc for vc in names if vc in LIGHT_DUTY]
        idx = {vc: k for k, vc in enumerate(light)}
        cls = np.array([idx.get(vc, -1) for vc in self._col_vc], dtype=np.int64)
        tot, cnt, per = emission_columns(V, A, cls, len(light))
        with np.errstate(invalid="ignore", divide="ignore"):
            for k, key in enumerate(_RATE_KEYS):
                block[:, _COL[key + "_total"]] = np.where(block[:, _COL["n_veh"]] > 0,
                                                          tot[:, k], np.nan)
                block[:, _COL[key + "_mean"]] = np.where(cnt > 0, tot[:, k] / cnt, np.nan)
        for vc, k in idx.items():
            self.vclass_rate_sums[vc] = self.vclass_rate_sums.get(vc, 0.0) + per[k]

    def set_v_recovery(self, v_recovery: float) -> None:
        """The reference of dev_max is now known: re-base the waiting chunks and write them
        (max |v - v_rec| = max(v_max - v_rec, v_rec - v_min), the same numbers as computing
        them against it)."""
        self.v_recovery = float(v_recovery)
        held, self._held, self._hold = self._held, [], False
        for block, vmax in held:
            block[:, _COL["dev_max"]] = np.maximum(vmax - self.v_recovery,
                                                   self.v_recovery - block[:, _COL["speed_min"]])
            self._emit(block)

    def _emit(self, block: NDArray[np.float64]) -> None:
        """Append a computed chunk to the time series files."""
        import pyarrow as pa
        import pyarrow.csv as pcsv

        self._chunks.append(block)
        # Table.from_arrays on contiguous columns: pa.table(dict) is ~100x slower here
        cols = np.ascontiguousarray(block.T)
        table = pa.Table.from_arrays([arrow_column(c) for c in cols], names=list(TS_COLUMNS))
        self._write("timeseries", table)
        with (self.out_dir / "timeseries.csv").open("ab") as f:
            if not self._csv_started:
                f.write((",".join(TS_COLUMNS) + "\n").encode())
                self._csv_started = True
            pcsv.write_csv(table, f, pcsv.WriteOptions(include_header=False))

    def _track(self, P: NDArray) -> None:
        """First and last sampled position of every vehicle of the chunk (vehicle-km)."""
        has = ~np.isnan(P)
        m = P.shape[0]
        cols = np.arange(P.shape[1])
        first = P[has.argmax(axis=0), cols]
        last = P[m - 1 - has[::-1].argmax(axis=0), cols]
        for c, vid in enumerate(self._col_ids):
            if not has[:, c].any():
                continue
            if vid not in self._seen:
                self._seen[vid] = len(self._seen)
                self.first_pos[vid] = float(first[c])
            self.last_pos[vid] = float(last[c])

    def _spill(self, V: NDArray[np.float32], P: NDArray[np.float32],
               R: NDArray[np.int8]) -> Path:
        """Write one chunk's wide arrays to the run directory's spill folder (read back, and
        removed, by ``_write_wide``): ``<n>.npy`` the speeds and positions, ``<n>.roles.npy``
        the roles."""
        folder = self.out_dir / SPILL_DIR
        folder.mkdir(exist_ok=True)
        path = folder / f"{len(self._wide):06d}.npy"
        np.save(path, np.stack([V, P]), allow_pickle=False)
        np.save(path.with_suffix(".roles.npy"), R, allow_pickle=False)
        return path

    def _write_wide(self) -> None:
        import shutil

        import pyarrow as pa

        names = ["t", *self._seen]
        n = len(self._seen)
        for t, ids, spill in self._wide:
            V, P = np.load(spill, mmap_mode="r", allow_pickle=False)
            R = np.load(spill.with_suffix(".roles.npy"), allow_pickle=False)
            cols = np.fromiter((self._seen[v] for v in ids), dtype=np.int64, count=len(ids))
            direct = len(ids) == n and bool((cols == np.arange(n)).all())
            ta = arrow_column(t)
            for name, arr, absent in (("speeds", V, np.nan), ("positions", P, np.nan),
                                      ("roles", R, ABSENT_ROLE)):
                if direct:
                    wide = np.ascontiguousarray(arr.T)
                else:
                    wide = np.full((n, arr.shape[0]), absent, dtype=arr.dtype)
                    wide[cols] = arr.T
                self._write(name, pa.Table.from_arrays([ta, *(arrow_column(c) for c in wide)],
                                                       names=names))
            del V, P
        self._wide.clear()
        shutil.rmtree(self.out_dir / SPILL_DIR, ignore_errors=True)

    def _write(self, name: str, table) -> None:
        import pyarrow.parquet as pq

        w = self._writers.get(name)
        if w is None:
            # float columns: dictionary encoding only costs time (4x) and saves nothing.
            # Wide tables: min/max statistics only for t (per-vehicle ones cost a third of
            # the write), and positions uncompressed (snappy saves < 1 % on them, 25 % on
            # speeds, which keep it)
            kw: dict = {}
            if name in ("speeds", "positions", "roles"):
                kw["write_statistics"] = ["t"]
            if name == "positions":
                kw["compression"] = "none"
            w = pq.ParquetWriter(self.out_dir / f"{name}.parquet", table.schema,
                                 use_dictionary=False, **kw)
            self._writers[name] = w
        w.write_table(table)

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
            if self._held:  # the reference never came (no dip): the provisional one
                self.set_v_recovery(self.v_recovery)
            if self.write_wide and self._seen:
                self._write_wide()
        finally:
            for w in self._writers.values():
                w.close()
            self.closed = True

    def timeseries(self) -> NDArray[np.float64]:
        """All flushed samples, shape (n, len(TS_COLUMNS)) (call after close())."""
        if not self._chunks:
            return np.empty((0, len(TS_COLUMNS)))
        return np.concatenate(self._chunks)

    def vehicle_km(self, light_duty_only: bool = False) -> float:
        """Distance driven between each vehicle's first and last sample, summed [km]
        (``light_duty_only``: the vehicles VT-Micro counts)."""
        vc = self.vclass
        return float(sum(self.last_pos[v] - self.first_pos[v] for v in self.first_pos
                         if not light_duty_only or vc.get(v, "passenger") in LIGHT_DUTY)
                     / 1000.0)


def column(ts: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    return ts[:, _COL[name]]


def string_column(values: list[str]):
    """A pyarrow string array of ``values``, from its buffers (pa.array would import pandas)."""
    import pyarrow as pa

    enc = [v.encode() for v in values]
    off = np.zeros(len(enc) + 1, dtype=np.int32)
    off[1:] = np.cumsum([len(e) for e in enc], dtype=np.int64)
    return pa.Array.from_buffers(pa.string(), len(enc),
                                 [None, pa.py_buffer(off), pa.py_buffer(b"".join(enc))])


def write_vehicles(out_dir: Path, rec: Recorder, types: dict[str, tuple[str, str]]) -> None:
    """``vehicles.parquet``: one row per vehicle of the wide tables, in their column order:
    ``vehicle``, ``type`` (CAV/CHV/AV/HV), ``vtype`` (its own vType), ``vclass``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ids = rec.vehicle_ids
    cols = {"vehicle": ids,
            "type": [types.get(v, ("", ""))[0] for v in ids],
            "vtype": [types.get(v, ("", ""))[1] for v in ids],
            "vclass": [rec.vclass.get(v, "") for v in ids]}
    table = pa.Table.from_arrays([string_column(c) for c in cols.values()], names=list(cols))
    from platoonctl import atomic

    with atomic.replacing(Path(out_dir) / "vehicles.parquet") as tmp:
        pq.write_table(table, tmp)


def numpy_column(col) -> NDArray:
    """The values of a null-free pyarrow numeric (Chunked)Array as numpy, from its buffers
    (``to_numpy`` imports pandas: ~0.4 s on the first call of a process)."""
    chunks = getattr(col, "chunks", [col])
    dtype = _NP_OF.get(str(col.type))
    if dtype is None:
        raise TypeError(f"numpy_column: unsupported type {col.type}")
    parts = [np.frombuffer(c.buffers()[1], dtype=dtype, count=len(c) + c.offset)[c.offset:]
             for c in chunks]
    return np.concatenate(parts) if len(parts) != 1 else parts[0]


_NP_OF = {"double": np.dtype(np.float64), "float": np.dtype(np.float32),
          "int8": np.dtype(np.int8), "int64": np.dtype(np.int64), "int32": np.dtype(np.int32)}


def arrow_column(a: NDArray):
    """``pa.array(a)`` of a 1-D float array (NaN stays a value, no nulls), without pyarrow
    importing pandas: pa.array asks pandas about its argument (~0.4 s and ~40 MB on the
    first call of a process), from_buffers takes the array's bytes as they are."""
    import pyarrow as pa

    a = np.ascontiguousarray(a)
    return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])
