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

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.topology import Topology
from platoonctl.metrics.safety import ttci
from platoonctl.metrics.vtmicro import vtmicro_rates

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
    cnt = present.sum(axis=1)
    out[:, _COL["n_veh"]] = cnt
    with np.errstate(invalid="ignore", divide="ignore"):
        Vz = np.where(present, V, 0.0)
        tt = np.where(present, ttci(np.where(present, P, -np.inf), Vz), 0.0)
        rates = vtmicro_rates(Vz, np.where(present, A, 0.0))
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
        self._col_of: dict[str, int] = {}
        self._t = np.empty(self.chunk)
        self._topo = np.zeros((self.chunk, 3))
        self._P = self._V = self._A = np.empty((self.chunk, 0))
        self._writers: dict[str, object] = {}
        self._csv_started = False
        self.first_pos: NDArray[np.float64] | None = None
        self.last_pos: NDArray[np.float64] | None = None
        self.closed = False
        self._topo_key: Topology | None = None
        self._topo_stats: tuple[int, float, int] = (0, 0.0, 0)

    @property
    def vehicle_ids(self) -> list[str]:
        return list(self._ids or [])

    def sample(self, t: float, ids: list[str], pos: NDArray, speed: NDArray, accel: NDArray,
               topo: Topology | None) -> None:
        """Store one sample (cheap: row copies); metrics are computed per chunk."""
        if self._ids is None:
            self._ids = list(ids)
            self._col_of = {v: k for k, v in enumerate(ids)}
            nv = len(ids)
            self._P, self._V, self._A = (np.empty((self.chunk, nv)) for _ in range(3))
            self.first_pos = np.asarray(pos, dtype=np.float64).copy()
            self.last_pos = self.first_pos.copy()
        k = self._n
        self._t[k] = t
        if ids is self._ids or ids == self._ids:
            self._P[k] = pos
            self._V[k] = speed
            self._A[k] = accel
            self.last_pos = self._P[k]
        else:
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
                self._topo_stats = (npl, float(topo.size[leaders].mean()) if npl else 0.0,
                                    int(topo.size.max()) if len(ids) else 0)
                self._topo_key = topo
            self._topo[k] = self._topo_stats
        else:
            self._topo[k] = 0.0
        self._n = k + 1
        if self._n == self.chunk:
            self.flush()

    # -- output
    def flush(self) -> None:
        if self._n == 0:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        m = self._n
        if self.last_pos is not None and self.last_pos.base is not None:
            self.last_pos = self.last_pos.copy()  # it views the buffer about to be reused
        block = chunk_metrics(self._t[:m], self._P[:m], self._V[:m], self._A[:m],
                              self._topo[:m], self.v_ref, self.length_m)
        self._chunks.append(block)
        table = pa.table({c: block[:, k] for k, c in enumerate(TS_COLUMNS)})
        self._write(pq, "timeseries", table)
        with (self.out_dir / "timeseries.csv").open("a") as f:
            if not self._csv_started:
                f.write(",".join(TS_COLUMNS) + "\n")
                self._csv_started = True
            np.savetxt(f, block, delimiter=",", fmt="%.9g")
        if self.write_wide and self._ids is not None:
            for name, arr in (("speeds", self._V), ("positions", self._P)):
                wide = arr[:m].astype(np.float32)
                cols = {"t": self._t[:m].copy()}
                cols.update({vid: wide[:, j] for j, vid in enumerate(self._ids)})
                self._write(pq, name, pa.table(cols))
        self._n = 0

    def _write(self, pq, name: str, table) -> None:
        w = self._writers.get(name)
        if w is None:
            w = pq.ParquetWriter(self.out_dir / f"{name}.parquet", table.schema)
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
        if self.first_pos is None:
            return 0.0
        return float(np.nansum(self.last_pos - self.first_pos) / 1000.0)


def column(ts: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    return ts[:, _COL[name]]
