"""docs/examples/sb3_sumo.py: Stable-Baselines3 PPO trains on the SUMO env's Gymnasium face
(a short run: a few rollouts of real libsumo episodes of the tiny scenario)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_sb3_example_trains_on_the_gymnasium_face(tmp_path: Path) -> None:
    import stable_baselines3  # noqa: F401  (the [test] extra installs it)

    r = subprocess.run([sys.executable, str(ROOT / "docs" / "examples" / "sb3_sumo.py"),
                        "--steps", "32", "--n-steps", "16", "--out", str(tmp_path / "sb3")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((tmp_path / "sb3" / "result.json").read_text())
    assert res["steps"] >= 32 and isinstance(res["sb3_return"], float)
    assert (tmp_path / "sb3" / "sb3_ppo.zip").is_file()
