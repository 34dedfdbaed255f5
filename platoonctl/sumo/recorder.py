"""Per-sample metrics of a SUMO run, written in chunks so an interrupted run keeps its data.

Files (in the run directory):
- ``timeseries.parquet`` + ``timeseries.csv``: one row per sample, columns ``TS_COLUMNS``;
- ``speeds.parquet`` / ``positions.parquet``: wide tables, ``t`` then one float32 column per
  vehicle id (road order at the first sample, front first) - speed [m/s] / lane position [m],
  for time-space and velocity-response plots.

Hot path: ``sample()`` only copies the state into preallocated (chunk, vehicles) buffers; the
metrics (TTCI, speed SD, VT-Micro, ...) are computed for a whole chunk at once in ``flush()``,
vectorised over samples and vehicles.  Each chunk is appended as a parquet row group and CSV
rows; ``close()`` flushes the partial chunk and closes the parquet footers (also on Ctrl-C).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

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
    "dev_max",  # max |v - v_ref| over vehicles [m/s] (recovery criterion)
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


@lru_cache(maxsize=1)
def _rates_model() -> VTMicroModel:
    """The default VT-Micro model cut to the pollutants written here (_RATE_KEYS): the same
    coefficient rows, so the same numbers (the product's rows are independent), but 3 of 5
    exponentials and a smaller product per value."""
    m = default_model()
    rows = [m.keys.index(k) for k in _RATE_KEYS]
    coef = m.coef.reshape(len(m.keys), 2, 4, 4)[rows].reshape(-1, 4, 4)
    return VTMicroModel(_RATE_KEYS, coef, m.scale[rows], m.envelope)
#: per-chunk buffer budget (values per (chunk, vehicles) array): large fleets get shorter chunks
_CHUNK_VALUES = 1_000_000


def chunk_metrics(t: NDArray, P: NDArray, V: NDArray, A: NDArray, topo_stats: NDArray,
                  v_ref: float, length_m: float) -> NDArray[np.float64]:
    """(m,) times and (m, n) positions/speeds/accelerations (NaN = vehicle absent) ->
    (m, len(TS_COLUMNS)) rows.  Columns need not be in road order; each row is sorted."""
    m, n = P.shape
    out = np.full((m, len(TS_COLUMNS)), np.nan)
    out[:, _COL["t"]] = t
    out[:, _COL["n_platoons"]:_COL["platoon_max_size"] + 1] = topo_stats
    if n == 0 or m == 0:
        out[:, _COL["n_veh"]] = 0
        return out
    present = ~np.isnan(P)
    sorted_rows = present.all() and (n < 2 or bool((P[:, :-1] >= P[:, 1:]).all()))
    if not sorted_rows:  # rare: a vehicle missing or an overlap after a collision
        order = np.argsort(-np.where(present, P, -np.inf), axis=1, kind="stable")
        P, V, A = (np.take_along_axis(x, order, axis=1) for x in (P, V, A))
        present = np.take_along_axis(present, order, axis=1)
    if present.all():  # the usual case: no masking needed
        _fill_dense(out, P, V, A, v_ref, length_m)
        return out
    cnt = present.sum(axis=1)
    out[:, _COL["n_veh"]] = cnt
    with np.errstate(invalid="ignore", divide="ignore"):
        Vz = np.where(present, V, 0.0)
        tt = np.where(present, ttci(np.where(present, P, -np.inf), Vz), 0.0)
        rates = vtmicro_rates(Vz, np.where(present, A, 0.0), _rates_model())
        mean = Vz.sum(axis=1) / cnt
        d = np.where(present, V - mean[:, None], 0.0)
        out[:, _COL["leader_speed"]] = V[:, 0]
        out[:, _COL["speed_mean"]] = mean
        out[:, _COL["speed_sd"]] = np.sqrt((d * d).sum(axis=1) / cnt)
        out[:, _COL["speed_min"]] = np.where(present, V, np.inf).min(axis=1)
        out[:, _COL["dev_max"]] = np.where(present, np.abs(V - v_ref), -np.inf).max(axis=1)
        out[:, _COL["ttci_mean"]] = tt.sum(axis=1) / cnt
        out[:, _COL["ttci_max"]] = tt.max(axis=1)
        if n > 1:
            gaps = P[:, :-1] - P[:, 1:] - length_m
            ok = present[:, :-1] & present[:, 1:]
            g = np.where(ok, gaps, np.inf).min(axis=1)
            out[:, _COL["gap_min"]] = np.where(np.isfinite(g), g, np.nan)
        for key in ("fuel_mL_s", "co2_mg_s", "nox_mg_s"):
            tot = np.where(present, rates[key], 0.0).sum(axis=1)
            out[:, _COL[key + "_total"]] = tot
            out[:, _COL[key + "_mean"]] = tot / cnt
    return out


def _fill_dense(out: NDArray, P: NDArray, V: NDArray, A: NDArray, v_ref: float,
                length_m: float) -> None:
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
    out[:, _COL["dev_max"]] = np.maximum(V.max(axis=1) - v_ref, v_ref - vmin)
    out[:, _COL["ttci_mean"]] = tt.mean(axis=1)
    out[:, _COL["ttci_max"]] = tt.max(axis=1)
    if n > 1:
        out[:, _COL["gap_min"]] = (P[:, :-1] - P[:, 1:]).min(axis=1) - length_m
    for k, key in enumerate(("fuel_mL_s", "co2_mg_s", "nox_mg_s")):
        out[:, _COL[key + "_total"]] = tot[:, k]
        out[:, _COL[key + "_mean"]] = tot[:, k] / n


class Recorder:
    def __init__(self, out_dir: Path, v_ref: float, length_m: float, chunk: int = 2000,
                 write_wide: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.v_ref = v_ref
        self.length_m = length_m
        self.chunk = max(1, int(chunk))
        self.write_wide = write_wide
        self._n = 0
        self._chunks: list[NDArray[np.float64]] = []
        self._ids: list[str] | None = None
        self._ids_ref: list[str] | None = None
        self._col_of: dict[str, int] = {}
        self._t = np.empty(self.chunk)
        self._topo = np.zeros((self.chunk, 3))
        self._P = self._V = self._A = np.empty((self.chunk, 0))
        self._writers: dict[str, object] = {}
        self._csv_started = False
        self.first_pos: NDArray[np.float64] | None = None
        self.last_pos: NDArray[np.float64] | None = None
        #: buffer row holding the latest positions (-1: last_pos is current); resolved lazily,
        #: so the per-sample path does not build a row view every time
        self._last_row = -1
        self.closed = False
        self._topo_key: Topology | None = None
        self._topo_stats = np.zeros(3)  # (n_platoons, mean size, max size) of _topo_key

    @property
    def vehicle_ids(self) -> list[str]:
        return list(self._ids or [])

    def sample(self, t: float, ids: list[str], pos: NDArray, speed: NDArray, accel: NDArray,
               topo: Topology | None) -> None:
        """Store one sample (cheap: row copies); metrics are computed per chunk."""
        if self._ids is None:
            self._ids = list(ids)
            self._ids_ref = ids  # the caller reuses this list while the order holds
            self._col_of = {v: k for k, v in enumerate(ids)}
            nv = len(ids)
            self.chunk = max(1, min(self.chunk, max(64, _CHUNK_VALUES // max(nv, 1))))
            self._t = np.empty(self.chunk)
            self._topo = np.zeros((self.chunk, 3))
            self._P, self._V, self._A = (np.empty((self.chunk, nv)) for _ in range(3))
            self.first_pos = np.asarray(pos, dtype=np.float64).copy()
            self.last_pos = self.first_pos.copy()
        k = self._n
        self._t[k] = t
        if ids is self._ids_ref or ids == self._ids:
            self._P[k] = pos
            self._V[k] = speed
            self._A[k] = accel
            self._last_row = k
        else:
            self._sync_last()
            cols = np.array([self._col_of.get(v, -1) for v in ids], dtype=np.int64)
            ok = cols >= 0
            for buf, val in ((self._P, pos), (self._V, speed), (self._A, accel)):
                buf[k] = np.nan
                buf[k, cols[ok]] = np.asarray(val)[ok]
            last = self.last_pos.copy()
            last[cols[ok]] = np.asarray(pos)[ok]
            self.last_pos = last
        if topo is not None and len(topo.z) == len(ids):
            if topo is not self._topo_key:
                leaders = topo.z == 1
                npl = int(np.count_nonzero(leaders))
                self._topo_stats = np.array(
                    (npl, float(topo.size[leaders].mean()) if npl else 0.0,
                     int(topo.size.max()) if len(ids) else 0), dtype=np.float64)
                self._topo_key = topo
            self._topo[k] = self._topo_stats
        else:
            self._topo[k] = 0.0
        self._n = k + 1
        if self._n == self.chunk:
            self.flush()

    def _sync_last(self) -> None:
        if self._last_row >= 0:
            self.last_pos = self._P[self._last_row].copy()
            self._last_row = -1

    # -- output
    def flush(self) -> None:
        if self._n == 0:
            return
        import pyarrow as pa
        import pyarrow.csv as pcsv

        m = self._n
        self._sync_last()  # before the buffer is reused
        block = chunk_metrics(self._t[:m], self._P[:m], self._V[:m], self._A[:m],
                              self._topo[:m], self.v_ref, self.length_m)
        self._chunks.append(block)
        # Table.from_arrays on contiguous columns: pa.table(dict) is ~100x slower here
        cols = np.ascontiguousarray(block.T)
        table = pa.Table.from_arrays([pa.array(c) for c in cols], names=list(TS_COLUMNS))
        self._write("timeseries", table)
        with (self.out_dir / "timeseries.csv").open("ab") as f:
            if not self._csv_started:
                f.write((",".join(TS_COLUMNS) + "\n").encode())
                self._csv_started = True
            pcsv.write_csv(table, f, pcsv.WriteOptions(include_header=False))
        if self.write_wide and self._ids is not None:
            t = pa.array(self._t[:m].copy())
            names = ["t", *self._ids]
            for name, arr in (("speeds", self._V), ("positions", self._P)):
                wide = np.ascontiguousarray(arr[:m].T, dtype=np.float32)
                self._write(name, pa.Table.from_arrays([t, *(pa.array(c) for c in wide)],
                                                       names=names))
        self._n = 0

    def _write(self, name: str, table) -> None:
        import pyarrow.parquet as pq

        w = self._writers.get(name)
        if w is None:
            # float columns: dictionary encoding only costs time (4x) and saves nothing.
            # Wide tables: min/max statistics only for t (per-vehicle ones cost a third of
            # the write), and positions uncompressed (snappy saves < 1 % on them, 25 % on
            # speeds, which keep it)
            kw: dict = {}
            if name in ("speeds", "positions"):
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
        finally:
            for w in self._writers.values():
                w.close()
            self.closed = True

    def timeseries(self) -> NDArray[np.float64]:
        """All flushed samples, shape (n, len(TS_COLUMNS)) (call after close())."""
        if not self._chunks:
            return np.empty((0, len(TS_COLUMNS)))
        return np.concatenate(self._chunks)

    def vehicle_km(self) -> float:
        self._sync_last()
        if self.first_pos is None:
            return 0.0
        return float(np.nansum(self.last_pos - self.first_pos) / 1000.0)


def column(ts: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    return ts[:, _COL[name]]
