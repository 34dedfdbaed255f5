"""Golden values: the numbers a refactor must not change, on any machine.

Each case runs a real command (SUMO runs, ``analyze``, ``evaluate`` at a fixed seed, a short
``train``) into a temporary folder and records what it wrote as values, not hashes:
``tests/golden/golden.json`` (summaries, column lists, per-column statistics) and
``tests/golden/golden.npz`` beside it (the columns and the policy tensors, compressed).
``--write`` records them, ``--check`` compares and exits 1 naming every value that differs
(case, file, column or key, first row, recorded and got values).

    python tools/golden.py --write tests/golden/golden.json     # before a change
    python tools/golden.py --check tests/golden/golden.json     # after it

How values compare (``TOLERANCE``; issue 27):

* **exact**: integers, booleans, strings that are data (policy names, methods, bins), None, the
  discrete columns (``DISCRETE``: time, vehicle and platoon counts, sequence ids) and every
  summary time (a key ending in ``_s``: SUMO's step grid).  NaN equals NaN.
* **float64**: ``|got - want| <= RTOL * |want| + ATOL * scale`` with RTOL = 1e-9 and ATOL =
  1e-12, ``scale`` the largest recorded magnitude of the column (1 for a single value), so a
  value near 0 in a column of thousands is not held to 1e-9 of itself.  Why this size: the same
  code under another BLAS core type (``OPENBLAS_CORETYPE``) or numpy SIMD dispatch moves the
  last bits only, measured at most 1.6e-15 relative here (emission sums, evaluate's rewards);
  1e-9 leaves six orders of room for that and for another CPU, and is still ~10^6 times finer
  than a real change (a model constant, a formula, a step or a decision that differs moves a
  SUMO or analytic output by 1e-6 relative or far more; a changed platoon moves a count).
* **float32** (SUMO's speeds): the same rule; at 1e-9 it means bit-equal, which SUMO's own
  arithmetic gives on every x86-64 CPU (measured: speeds equal under every dispatch tried).
* **training weights** (float32, after optimisation steps): ``RTOL_WEIGHTS`` = 1e-4 of each
  tensor's largest magnitude; torch's kernel set alone (ATEN_CPU_CAPABILITY=default vs AVX2)
  moves them 2.8e-6 after the 3 short iterations, a changed hyper-parameter by 1e-2 or more.
* A long table (over ``MAX_ROWS`` rows, k = ceil(rows / MAX_ROWS)) keeps its discrete columns
  whole (every row exact) and each float column at every k-th row and the last, plus the sum of
  each block of k consecutive rows and the column's NaN count, min and max.  A block sum
  compares within RTOL of the block's sum of |x| (what RTOL per row allows), so a change of any
  one row by more than k x RTOL relative (2e-8 on the 30000-row case) is caught.
* Keys or columns the record does not have are listed as new, not as a difference (a new output
  is not a changed number); recorded ones that are missing are differences.

``tests/golden/test_golden.py`` checks the SUMO and analytic cases on every test run; the
training case (torch, a few seconds more) is checked by this tool.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORMAT = 2
RTOL, ATOL = 1e-9, 1e-12
RTOL_WEIGHTS = 1e-4
MAX_ROWS = 1500
TOLERANCE = {"rtol": RTOL, "atol_of_column_scale": ATOL, "rtol_weights_of_tensor_scale":
             RTOL_WEIGHTS, "max_rows_stored": MAX_ROWS}

# summary.json keys that describe the run's circumstances, not its numbers
_VOLATILE = {"wall_s", "wall_time_s", "started", "finished", "time", "elapsed_s", "versions",
             "run_dir", "out", "paths", "hostname", "host", "python", "platform",
             "sumo_version", "scenario_path", "sumocfg", "config_hash", "created"}

# columns that are counts, ids or times on SUMO's step grid: compared exactly
DISCRETE = {
    "timeseries": {"t", "n_veh", "n_platoons", "platoon_max_size"},
    "speeds": {"t"},
    "per_sequence": {"v_ref", "p_cav", "seq", "max_size", "n_platoons"},
    # experiment generalization's trials.csv: per method "drl.max_size", ...
    "trials": {"trial", "max_size", "n_platoons"},
}


# ------------------------------------------------------------------ recording what a case wrote

def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten ``obj`` to {dotted key: number, bool, string or None} (volatile keys dropped)."""
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in sorted(obj.items()):
            if k in _VOLATILE or k.endswith(("_s_wall", "_path", "_dir")):
                continue
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}{i}."))
    else:
        out[prefix.rstrip(".")] = obj
    return out


def _block_sums(col: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per block of k rows: the sum of the non-NaN values and of their magnitudes (the
    tolerance's scale; the sum's own rounding is ~1e-16 of it)."""
    x = col.astype(np.float64)
    x = np.where(np.isnan(x), 0.0, x)
    x = np.r_[x, np.zeros(-len(x) % k)].reshape(-1, k)
    return x.sum(axis=1), np.abs(x).sum(axis=1)


def _stats(col: np.ndarray) -> dict[str, Any]:
    """Whole-column facts of a long column: NaN count, min, max."""
    x = col.astype(np.float64)
    ok = ~np.isnan(x)
    return {"nan": int((~ok).sum()),
            "min": float(x[ok].min()) if ok.any() else None,
            "max": float(x[ok].max()) if ok.any() else None}


def _rows(n: int, stride: int) -> np.ndarray:
    return np.unique(np.r_[np.arange(0, n, stride), n - 1]) if n else np.arange(0)


def _table(frame, family: str, arrays: dict[str, np.ndarray], key: str) -> dict[str, Any]:
    """A table's record: columns in order, which compare exactly (stored whole: they compress
    to almost nothing), and the float columns' (strided) data in ``arrays`` under
    ``key/column``."""
    n = len(frame)
    stride = max(1, math.ceil(n / MAX_ROWS))
    exact = _exact_columns(frame, family)
    entry: dict[str, Any] = {"kind": "table", "rows": n, "stride": stride,
                             "columns": list(map(str, frame.columns)), "exact": sorted(exact)}
    if stride > 1:
        entry["stats"] = {}
    for name in frame.columns:
        col = _as_array(frame[name])
        long_float = stride > 1 and str(name) not in exact
        arrays[f"{key}/{name}"] = col[_rows(n, stride)] if long_float else col
        if long_float:
            entry["stats"][str(name)] = _stats(col)
            arrays[f"{key}/{name}#blocksum"] = _block_sums(col, stride)[0]
    return entry


def _exact_columns(frame, family: str) -> set[str]:
    discrete = DISCRETE.get(family, set())
    return {str(c) for c in frame.columns
            if frame[c].dtype.kind not in "fc" or str(c).rsplit(".", 1)[-1] in discrete}


def compare_frames(got, want, family: str, where: str) -> list[str]:
    """Two whole tables (a pre-recorded CSV and today's), by the rules above: same columns in
    order, same rows, discrete columns exactly, floats within the tolerance."""
    if list(map(str, got.columns)) != list(map(str, want.columns)):
        return [f"{where}: columns {list(got.columns)}, recorded {list(want.columns)}"]
    if len(got) != len(want):
        return [f"{where}: {len(got)} rows, recorded {len(want)}"]
    exact = _exact_columns(want, family)
    bad: list[str] = []
    for name in want.columns:
        g, w = (_as_array(f[name]) for f in (got, want))
        bad += compare_column(str(name), g, w, str(name) in exact, where)
    return bad


def _as_array(series) -> np.ndarray:
    col = series.to_numpy()
    return np.array([str(v) for v in col]) if col.dtype == object else col


def _read_parquet(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pandas()


def _read_csv(path: Path):
    import pyarrow.csv as pcsv

    # Arrow's parser rounds correctly: each text gives back the float it was written from
    return pcsv.read_csv(path).to_pandas()


def run_outputs(out: Path, key: str, arrays: dict[str, np.ndarray] | None) -> dict[str, Any]:
    """A run folder's record; ``arrays`` None: only what a check compares from the record
    (the summary's values; the tables it reads from the files themselves)."""
    summary = json.loads((out / "summary.json").read_text())
    rec: dict[str, Any] = {"summary.json": {"kind": "values", "values": flatten(summary)}}
    if arrays is None:
        return rec
    return rec | {
        "timeseries.parquet": _table(_read_parquet(out / "timeseries.parquet"), "timeseries",
                                     arrays, f"{key}/timeseries.parquet"),
        # the CSV holds the same table as text: checked against the parquet's record
        "timeseries.csv": {"kind": "table", "same_as": "timeseries.parquet"},
        "speeds.parquet": _table(_read_parquet(out / "speeds.parquet"), "speeds", arrays,
                                 f"{key}/speeds.parquet"),
    }


# ------------------------------------------------------------------ the cases

def _cli(*argv: str) -> None:
    from platoonctl.cli import main

    rc = main([str(a) for a in argv])
    if rc != 0:
        raise SystemExit(f"golden: platoonctl {' '.join(map(str, argv))} exited {rc}")


RUNS: dict[str, tuple[str, ...]] = {
    # name: platoonctl run arguments (the scenario first); no FCD, no progress bar
    "run_tiny_ps2": ("tiny", "--policy", "ps2"),
    "run_tiny_drl": ("tiny", "--policy", "drl"),
    "run_tiny_ps1_paper": ("tiny", "--policy", "ps1", "--dynamics", "paper"),
    "run_p10_ps2_sumo": ("paper_p10", "--policy", "ps2", "--end", "300",
                         "--sample-interval", "0.1"),
    "run_p10_drl_paper": ("paper_p10", "--policy", "drl", "--dynamics", "paper", "--end", "300"),
}


class Case:
    """What one case wrote: its record (JSON side), its arrays (npz side) and the folder, so a
    check can read the files the record points at."""

    def __init__(self, name: str, out: Path) -> None:
        self.name, self.out = name, out
        self.arrays: dict[str, np.ndarray] = {}
        self.record: dict[str, Any] = {}


def run_case(name: str, work: Path, *, record: bool = True) -> Case:
    """One SUMO run; ``record`` False: for a check only (the tables are not re-recorded)."""
    case = Case(name, work / name)
    _cli("run", *RUNS[name], "--out", case.out, "--fcd-period", "0", "--no-progress", "--no-plots")
    case.record = run_outputs(case.out, name, case.arrays if record else None)
    return case


def analyze_case(work: Path) -> Case:
    import contextlib

    case = Case("analyze_sumo", work / "analyze")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        _cli("analyze", "--json", "--seeds", "3", "--n", "200", "--v-ref", "20.87",
             "--model", "sumo")
    case.record = {"results": {"kind": "values",
                               "values": flatten(json.loads(buf.getvalue())["results"])}}
    return case


def evaluate_case(work: Path) -> Case:
    case = Case("evaluate_drl_sumo", work / "evaluate")
    _cli("evaluate", "--policy", "drl", "--seeds", "3", "--n", "200", "--v-ref", "20.87",
         "--model", "sumo", "--out", case.out)
    case.record = {"per_sequence.csv": _table(_read_csv(case.out / "per_sequence.csv"),
                                              "per_sequence", case.arrays,
                                              "evaluate_drl_sumo/per_sequence.csv")}
    return case


def train_case(work: Path) -> Case:
    from safetensors.numpy import load_file

    case = Case("train_short", work / "train")
    _cli("train", "--iterations", "3", "--n", "120", "--episodes-per-iter", "8", "--seed", "5",
         "--out", case.out, "--no-progress", "--threads", "1")
    weights = sorted(case.out.glob("*.safetensors"))
    if not weights:
        raise SystemExit(f"golden: train wrote no .safetensors under {case.out}")
    tensors = load_file(str(weights[0]))
    for name, t in tensors.items():
        case.arrays[f"train_short/weights/{name}"] = t
    case.record = {"weights": {"kind": "tensors", "names": sorted(tensors)}}
    return case


def all_cases(work: Path, *, training: bool = True, record: bool = True) -> list[Case]:
    cases = [run_case(name, work, record=record) for name in RUNS]
    cases += [analyze_case(work), evaluate_case(work)]
    if training:
        cases.append(train_case(work))
    return cases


# ------------------------------------------------------------------ comparing

def close(got: np.ndarray, want: np.ndarray, scale: float, rtol: float = RTOL,
          atol: float = ATOL) -> np.ndarray:
    """Elementwise: equal NaN/inf placement, else |got - want| <= rtol |want| + atol scale."""
    g, w = np.asarray(got, np.float64), np.asarray(want, np.float64)
    finite = np.isfinite(g) & np.isfinite(w)
    same_special = ~finite & ((np.isnan(g) & np.isnan(w)) | (g == w))
    with np.errstate(invalid="ignore"):
        ok = np.abs(g - w) <= rtol * np.abs(w) + atol * scale
    return np.where(finite, ok, same_special)


def _scale(want: np.ndarray) -> float:
    w = np.abs(np.asarray(want, np.float64))
    w = w[np.isfinite(w)]
    return float(w.max()) if w.size and w.max() > 0 else 1.0


def _show(v: Any) -> str:
    return repr(v.item() if isinstance(v, np.generic) else v)


def compare_values(got: dict[str, Any], want: dict[str, Any], where: str) -> tuple[list[str],
                                                                                   list[str]]:
    """(differences, new keys) of two flattened value dicts."""
    bad: list[str] = []
    for key, w in want.items():
        if key not in got:
            bad.append(f"{where}: {key} missing (recorded {w!r})")
            continue
        g = got[key]
        if _is_float(w) and _is_float(g) and not key.endswith("_s"):
            if not close(np.array([g]), np.array([w]), 1.0)[0]:
                bad.append(f"{where}: {key} = {g!r}, recorded {w!r} "
                           f"(rel {_rel(g, w):.1e})")
        elif not _same(g, w):
            bad.append(f"{where}: {key} = {g!r}, recorded {w!r} (exact)")
    return bad, [f"{where}: {k}" for k in got if k not in want]


def _is_float(v: Any) -> bool:
    return isinstance(v, float)


def _same(g: Any, w: Any) -> bool:
    if isinstance(g, float) and isinstance(w, float) and math.isnan(g) and math.isnan(w):
        return True
    return type(g) is type(w) and g == w or (_num(g) and _num(w) and g == w)


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _rel(g: float, w: float) -> float:
    return abs(g - w) / max(abs(w), 1e-300)


def compare_column(name: str, got: np.ndarray, want: np.ndarray, exact: bool,
                   where: str) -> list[str]:
    """The first differing row of one column (exact or within the tolerance), as a message."""
    if got.shape != want.shape:
        return [f"{where}: {name} has {len(got)} stored rows, recorded {len(want)}"]
    numeric = got.dtype.kind in "biuf" and want.dtype.kind in "biuf"
    if not numeric:
        ok, how = got.astype(str) == want.astype(str), "exact"
    elif exact or "f" not in (got.dtype.kind + want.dtype.kind):
        # a CSV reads an all-integer column as int: the same numbers as the recorded floats
        g, w = got.astype(np.float64), want.astype(np.float64)
        ok, how = (g == w) | (np.isnan(g) & np.isnan(w)), "exact"
    else:
        ok, how = close(got, want, _scale(want)), "tolerance"
    if ok.all():
        return []
    i = int(np.flatnonzero(~ok)[0])
    return [f"{where}: {name} differs in {int((~ok).sum())} stored rows ({how}); first at "
            f"stored row {i}: {_show(got[i])}, recorded {_show(want[i])}"]


def compare_long(name: str, col: np.ndarray, want_stats: dict[str, Any],
                 want_blocks: np.ndarray, k: int, where: str) -> list[str]:
    """A long float column's block sums (every row counts) and NaN count, min, max."""
    bad: list[str] = []
    got = _stats(col)
    if got["nan"] != want_stats["nan"]:
        bad.append(f"{where}: {name} has {got['nan']} NaN, recorded {want_stats['nan']}")
    for key in ("min", "max"):
        g, w = got[key], want_stats[key]
        if (g is None) != (w is None) or (g is not None and not close(
                np.array([g]), np.array([w]), abs(w))[0]):
            bad.append(f"{where}: {name} {key} {g!r}, recorded {w!r}")
    sums, mags = _block_sums(col, k)
    if sums.shape != want_blocks.shape:
        return [*bad, f"{where}: {name} has {len(sums)} blocks, recorded {len(want_blocks)}"]
    ok = np.abs(sums - want_blocks) <= RTOL * mags + ATOL * k * _scale(col)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        bad.append(f"{where}: {name}: the sum of rows {i * k}..{i * k + k - 1} is "
                   f"{sums[i]!r}, recorded {want_blocks[i]!r} ({int((~ok).sum())} blocks "
                   "differ)")
    return bad


def _compare_table(case: Case, fname: str, want: dict[str, Any], arrays,
                   where: str) -> tuple[list[str], list[str]]:
    src = want.get("same_as", fname)
    rec = case_record(arrays, want, src)
    path = case.out / fname
    frame = _read_csv(path) if fname.endswith(".csv") else _read_parquet(path)
    bad: list[str] = []
    cols = list(map(str, frame.columns))
    if len(frame) != rec["rows"]:
        bad.append(f"{where}: {len(frame)} rows, recorded {rec['rows']}")
    missing = [c for c in rec["columns"] if c not in cols]
    if missing:
        bad.append(f"{where}: columns missing: {', '.join(missing)}")
    if [c for c in cols if c in rec["columns"]] != [c for c in rec["columns"] if c in cols]:
        bad.append(f"{where}: column order differs")
    if bad:
        return bad, []
    rows, stride = _rows(len(frame), rec["stride"]), rec["stride"]
    for name in rec["columns"]:
        col = _as_array(frame[name])
        long_float = name in rec.get("stats", {})
        bad += compare_column(name, col[rows] if long_float else col, rec["arrays"][name],
                              name in rec["exact"], where)
        if long_float:
            bad += compare_long(name, col, rec["stats"][name], rec["blocks"][name], stride,
                                where)
    return bad, [f"{where}: column {c}" for c in cols if c not in rec["columns"]]


def case_record(arrays, want: dict[str, Any], src: str) -> dict[str, Any]:
    rec = want["_tables"][src]
    key = f"{want['_key']}/{src}"
    return {**rec, "arrays": {c: arrays[f"{key}/{c}"] for c in rec["columns"]},
            "blocks": {c: arrays[f"{key}/{c}#blocksum"] for c in rec.get("stats", {})}}


def compare(case: Case, want: dict[str, Any], arrays) -> tuple[list[str], list[str]]:
    """(differences, new outputs) of one case against its record."""
    bad: list[str] = []
    new: list[str] = []
    ctx = {"_tables": {f: e for f, e in want.items() if e.get("kind") == "table"
                       and "same_as" not in e}, "_key": case.name}
    for fname, entry in sorted(want.items()):
        where = f"{case.name}/{fname}"
        if entry["kind"] == "values":
            got = case.record.get(fname, {}).get("values", {})
            b, n = compare_values(got, entry["values"], where)
        elif entry["kind"] == "table":
            b, n = _compare_table(case, fname, {**entry, **ctx}, arrays, where)
        else:
            b, n = _compare_tensors(case, entry, arrays, where), []
        bad += b
        new += n
    new += [f"{case.name}/{f}" for f in case.record if f not in want]
    return bad, new


def _compare_tensors(case: Case, entry: dict[str, Any], arrays, where: str) -> list[str]:
    bad = []
    for name in entry["names"]:
        key = f"{case.name}/weights/{name}"
        if key not in case.arrays:
            bad.append(f"{where}: tensor {name} missing")
            continue
        g, w = case.arrays[key], arrays[key]
        if g.shape != w.shape:
            bad.append(f"{where}: {name} shape {g.shape}, recorded {w.shape}")
            continue
        dev = float(np.abs(g.astype(np.float64) - w.astype(np.float64)).max())
        if dev > RTOL_WEIGHTS * _scale(w):
            bad.append(f"{where}: {name} max |diff| {dev:.3e} > {RTOL_WEIGHTS} x "
                       f"{_scale(w):.3e}")
    return bad


# ------------------------------------------------------------------ the record on disk

def npz_path(json_path: Path) -> Path:
    return json_path.with_suffix(".npz")


def write(cases: Iterable[Case], json_path: Path) -> None:
    import hashlib
    import os

    cases = list(cases)
    arrays = {k: v for c in cases for k, v in c.arrays.items()}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    doc = {"format": FORMAT, "tolerance": TOLERANCE,
           "npz_sha256": hashlib.sha256(data).hexdigest(),
           "cases": {c.name: c.record for c in cases}}
    json_path.parent.mkdir(parents=True, exist_ok=True)
    for path, blob in ((npz_path(json_path), data),
                       (json_path, (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(blob)
        os.replace(tmp, path)


def load(json_path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    doc = json.loads(json_path.read_text())
    if doc.get("format") != FORMAT:
        raise SystemExit(f"golden: {json_path} is not a format-{FORMAT} record")
    with np.load(npz_path(json_path), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return doc, arrays


def check(cases: Iterable[Case], doc: dict[str, Any],
          arrays: dict[str, np.ndarray]) -> tuple[list[str], list[str]]:
    bad: list[str] = []
    new: list[str] = []
    for case in cases:
        if case.name not in doc["cases"]:
            new.append(case.name)
            continue
        b, n = compare(case, doc["cases"][case.name], arrays)
        bad += b
        new += n
    return bad, new


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", type=Path, metavar="JSON",
                      help="record the values here (and in the .npz beside it)")
    mode.add_argument("--check", type=Path, metavar="JSON", help="compare with this record")
    ap.add_argument("--no-training", action="store_true", help="leave the training case out")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="platoonctl-golden-") as tmp:
        cases = all_cases(Path(tmp), training=not args.no_training,
                          record=args.write is not None)
        if args.write:
            write(cases, args.write)
            print(f"golden: {len(cases)} cases written to {args.write} and "
                  f"{npz_path(args.write)}")
            return 0
        doc, arrays = load(args.check)
        bad, new = check(cases, doc, arrays)
    for b in bad:
        print(f"golden: differs: {b}")
    for n in new:
        print(f"golden: new (not in the record): {n}")
    print(f"golden: {len(cases)} cases, {len(bad)} values differ from {args.check} "
          f"(rtol {RTOL:g}, atol {ATOL:g} x column scale; weights {RTOL_WEIGHTS:g})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
