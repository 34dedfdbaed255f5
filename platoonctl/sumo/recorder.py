"""Per-sample metrics of a SUMO run, written in chunks so an interrupted run keeps its data.

Files (in the run directory):
- ``timeseries.parquet`` + ``timeseries.csv``: one row per sample, columns ``TS_COLUMNS``;
- ``speeds.parquet`` / ``positions.parquet``: wide tables, ``t`` then one float32 column per
  vehicle id (road order at the first sample, front first) - speed [m/s] / lane position [m],
  for time-space and velocity-response plots.

Each chunk of ``chunk`` samples is appended as a parquet row group and CSV rows; ``close()``
flushes the partial chunk and closes the parquet footers (also on Ctrl-C).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.topology import Topology
from platoonctl.metrics.safety import speed_sd, ttci
from platoonctl.metrics.vtmicro import vtmicro_rates

TS_COLUMNS: tuple[str, ...] = (
    "t",  # simulated time [s]
    "n_veh",  # vehicles on the road
    "leader_speed",  # [m/s]
    "speed_mean",  # [m/s]
    "speed_sd",  # SD of speed over vehicles [m/s]
    "speed_min",  # [m/s]
    "dev_max",  # max |v - v_ref| over vehicles [m/s] (recovery criterion)
    "ttci_mean",  # mean TTCI over vehicles [1/s]
    "ttci_max",  # max TTCI over vehicles [1/s]
    "gap_min",  # smallest bumper-to-bumper gap [m]
    "fuel_mL_s_mean",  # VT-Micro fuel rate per vehicle [mL/s]
    "fuel_mL_s_total",  # summed over vehicles [mL/s]
    "co2_mg_s_mean",
    "co2_mg_s_total",
    "nox_mg_s_mean",
    "nox_mg_s_total",
    "n_platoons",  # platoons of size >= 2
    "platoon_mean_size",
    "platoon_max_size",
)
_COL = {c: k for k, c in enumerate(TS_COLUMNS)}


class Recorder:
    def __init__(self, out_dir: Path, v_ref: float, length_m: float, chunk: int = 2000,
                 write_wide: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.v_ref = v_ref
        self.length_m = length_m
        self.chunk = max(1, int(chunk))
        self.write_wide = write_wide
        self._buf = np.empty((self.chunk, len(TS_COLUMNS)))
        self._n = 0
        self._chunks: list[NDArray[np.float64]] = []
        self._ids: list[str] | None = None
        self._col_of: dict[str, int] = {}
        self._spd: NDArray[np.float32] | None = None
        self._pos: NDArray[np.float32] | None = None
        self._writers: dict[str, object] = {}
        self._csv_started = False
        self.first_pos: NDArray[np.float64] | None = None
        self.last_pos: NDArray[np.float64] | None = None
        self.closed = False

    @property
    def vehicle_ids(self) -> list[str]:
        return list(self._ids or [])

    def sample(self, t: float, ids: list[str], pos: NDArray, speed: NDArray, accel: NDArray,
               topo: Topology | None) -> None:
        if self._ids is None:
            self._ids = list(ids)
            self._col_of = {v: k for k, v in enumerate(ids)}
            nv = len(ids)
            self._spd = np.full((self.chunk, nv), np.nan, dtype=np.float32)
            self._pos = np.full((self.chunk, nv), np.nan, dtype=np.float32)
            self.first_pos = np.asarray(pos, dtype=np.float64).copy()
            self.last_pos = self.first_pos.copy()
        row = self._buf[self._n]
        n = len(ids)
        row[_COL["t"]] = t
        row[_COL["n_veh"]] = n
        if n:
            tt = ttci(pos, speed)
            rates = vtmicro_rates(speed, accel)
            gaps = pos[:-1] - pos[1:] - self.length_m
            row[_COL["leader_speed"]] = speed[0]
            row[_COL["speed_mean"]] = speed.mean()
            row[_COL["speed_sd"]] = speed_sd(speed)
            row[_COL["speed_min"]] = speed.min()
            row[_COL["dev_max"]] = np.abs(speed - self.v_ref).max()
            row[_COL["ttci_mean"]] = tt.mean()
            row[_COL["ttci_max"]] = tt.max()
            row[_COL["gap_min"]] = gaps.min() if n > 1 else np.nan
            for key in ("fuel_mL_s", "co2_mg_s", "nox_mg_s"):
                tot = rates[key].sum()
                row[_COL[key + "_total"]] = tot
                row[_COL[key + "_mean"]] = tot / n
        else:
            row[2:] = np.nan
        if topo is not None and len(topo.z) == n:
            leaders = topo.z == 1
            npl = int(leaders.sum())
            row[_COL["n_platoons"]] = npl
            row[_COL["platoon_mean_size"]] = topo.size[leaders].mean() if npl else 0.0
            row[_COL["platoon_max_size"]] = topo.size.max() if n else 0
        else:
            row[_COL["n_platoons"]] = row[_COL["platoon_mean_size"]] = 0
            row[_COL["platoon_max_size"]] = 0
        if self.write_wide:
            if ids == self._ids:
                self._spd[self._n] = speed
                self._pos[self._n] = pos
            else:
                cols = np.array([self._col_of.get(v, -1) for v in ids])
                ok = cols >= 0
                self._spd[self._n] = np.nan
                self._pos[self._n] = np.nan
                self._spd[self._n, cols[ok]] = speed[ok]
                self._pos[self._n, cols[ok]] = pos[ok]
        if ids == self._ids:
            self.last_pos = np.asarray(pos, dtype=np.float64).copy()
        else:
            for vid, p in zip(ids, pos, strict=True):
                c = self._col_of.get(vid)
                if c is not None:
                    self.last_pos[c] = p
        self._n += 1
        if self._n == self.chunk:
            self.flush()

    # -- output
    def flush(self) -> None:
        if self._n == 0:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        block = self._buf[: self._n].copy()
        self._chunks.append(block)
        table = pa.table({c: block[:, k] for k, c in enumerate(TS_COLUMNS)})
        self._write(pq, "timeseries", table)
        with (self.out_dir / "timeseries.csv").open("a") as f:
            if not self._csv_started:
                f.write(",".join(TS_COLUMNS) + "\n")
                self._csv_started = True
            np.savetxt(f, block, delimiter=",", fmt="%.9g")
        if self.write_wide and self._ids is not None:
            t = block[:, 0]
            for name, arr in (("speeds", self._spd), ("positions", self._pos)):
                cols = {"t": t}
                cols.update({vid: arr[: self._n, k] for k, vid in enumerate(self._ids)})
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
        """All samples so far (flushed and buffered), shape (n, len(TS_COLUMNS))."""
        parts = [*self._chunks, self._buf[: self._n]]
        return np.concatenate(parts) if parts else np.empty((0, len(TS_COLUMNS)))

    def vehicle_km(self) -> float:
        if self.first_pos is None:
            return 0.0
        return float(np.nansum(self.last_pos - self.first_pos) / 1000.0)


def column(ts: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    return ts[:, _COL[name]]
