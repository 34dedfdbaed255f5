"""Golden digests: the numbers a refactor must not change, as one JSON of hashes.

Each case runs a real command (SUMO runs, ``analyze``, ``evaluate`` at a fixed seed, a short
``train``) into a temporary folder and reduces what it wrote to sha256 digests of the
numbers: the time series CSV as written, the parquet table's columns, the summary's numbers
(paths, times and versions left out), the policy weights' tensors. ``--write`` records them,
``--check`` compares with a recorded file and exits 1 naming every case that differs.

    python tools/golden.py --write tests/golden/digests.json     # before a change
    python tools/golden.py --check tests/golden/digests.json     # after it

``tests/golden/test_golden.py`` checks the SUMO and analytic cases on every test run; the training
case (torch, a few seconds more) is checked by this tool.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# summary.json keys that describe the run's circumstances, not its numbers
_VOLATILE = {"wall_s", "wall_time_s", "started", "finished", "time", "elapsed_s", "versions",
             "run_dir", "out", "paths", "hostname", "host", "python", "platform",
             "sumo_version", "scenario_path", "sumocfg", "config_hash", "created"}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _numbers(obj, prefix: str = "") -> dict[str, object]:
    """Flatten ``obj`` to {dotted key: number or bool} (strings and volatile keys dropped)."""
    out: dict[str, object] = {}
    if isinstance(obj, dict):
        for k, v in sorted(obj.items()):
            if k in _VOLATILE or k.endswith(("_s_wall", "_path", "_dir")):
                continue
            out.update(_numbers(v, f"{prefix}{k}."))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{prefix}{i}."))
    elif isinstance(obj, bool | int | float) or obj is None:
        out[prefix.rstrip(".")] = obj
    return out


def _parquet_digest(path: Path) -> str:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    h = hashlib.sha256()
    for name in table.column_names:
        h.update(name.encode())
        col = table.column(name).to_numpy(zero_copy_only=False)
        h.update(col.tobytes() if col.dtype != object else repr(col.tolist()).encode())
    return h.hexdigest()


def _run_digest(out: Path) -> dict[str, str]:
    summary = json.loads((out / "summary.json").read_text())
    return {
        "timeseries.csv": _sha((out / "timeseries.csv").read_bytes()),
        "timeseries.parquet": _parquet_digest(out / "timeseries.parquet"),
        "speeds.parquet": _parquet_digest(out / "speeds.parquet"),
        "summary.json": _sha(json.dumps(_numbers(summary), sort_keys=True).encode()),
    }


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


def run_case(name: str, work: Path) -> dict[str, str]:
    out = work / name
    _cli("run", *RUNS[name], "--out", out, "--fcd-period", "0", "--no-progress")
    return _run_digest(out)


def analyze_case(work: Path) -> dict[str, str]:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        _cli("analyze", "--json", "--seeds", "3", "--n", "200", "--v-ref", "20.87",
             "--model", "sumo")
    return {"results": _sha(json.dumps(json.loads(buf.getvalue())["results"],
                                       sort_keys=True).encode())}


def evaluate_case(work: Path) -> dict[str, str]:
    out = work / "evaluate"
    _cli("evaluate", "--policy", "drl", "--seeds", "3", "--n", "200", "--v-ref", "20.87",
         "--model", "sumo", "--out", out)
    return {"per_sequence.csv": _sha((out / "per_sequence.csv").read_bytes())}


def train_case(work: Path) -> dict[str, str]:
    import torch

    out = work / "train"
    _cli("train", "--iterations", "3", "--n", "120", "--episodes-per-iter", "8", "--seed", "5",
         "--out", out, "--no-progress", "--threads", "1")
    h = hashlib.sha256()
    from safetensors.torch import load_file

    weights = sorted(out.glob("*.safetensors"))
    if not weights:
        raise SystemExit(f"golden: train wrote no .safetensors under {out}")
    for name, t in sorted(load_file(str(weights[0])).items()):
        h.update(name.encode())
        h.update(t.to(torch.float64).numpy().tobytes())
    return {"weights": h.hexdigest()}


def all_cases(work: Path, *, training: bool = True) -> dict[str, dict[str, str]]:
    cases = {name: run_case(name, work) for name in RUNS}
    cases["analyze_sumo"] = analyze_case(work)
    cases["evaluate_drl_sumo"] = evaluate_case(work)
    if training:
        cases["train_short"] = train_case(work)
    return cases


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", type=Path, metavar="JSON", help="record the digests here")
    mode.add_argument("--check", type=Path, metavar="JSON", help="compare with this record")
    ap.add_argument("--no-training", action="store_true", help="leave the training case out")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="platoonctl-golden-") as tmp:
        got = all_cases(Path(tmp), training=not args.no_training)
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        print(f"golden: {len(got)} cases written to {args.write}")
        return 0
    want = json.loads(args.check.read_text())
    bad = [f"{case}/{k}" for case, d in got.items() for k, v in d.items()
           if want.get(case, {}).get(k) != v]
    for b in bad:
        print(f"golden: differs: {b}")
    print(f"golden: {len(got)} cases, {len(bad)} digests differ from {args.check}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
