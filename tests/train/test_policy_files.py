"""Policy files: safetensors + JSON sidecar, numpy inference, bad files -> PolicyError / exit 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from platoonctl.errors import PolicyError
from platoonctl.policy.drl import load_policy, paths, save_policy

ROOT = Path(__file__).resolve().parents[2]


def random_layers(rng, sizes=(11, 16, 16, 1)):
    w = [rng.normal(size=(o, i)).astype(np.float32) for i, o in zip(sizes[:-1], sizes[1:], strict=True)]
    b = [rng.normal(size=o).astype(np.float32) for o in sizes[1:]]
    return w, b


def test_numpy_actor_matches_torch_actor(tmp_path):
    torch = pytest.importorskip("torch")
    from platoonctl.train.ppo import Actor, Args, export

    gen = torch.Generator().manual_seed(3)
    actor = Actor(32, gen)
    obs = np.random.default_rng(0).random((500, 11), dtype=np.float32)
    with torch.no_grad():  # make the output matter: spread logits around 0
        actor.net[-1].weight.mul_(300.0)
        actor.net[-1].bias -= actor(torch.from_numpy(obs)).median()
    export(actor, Args(), tmp_path / "p", {})
    pol = load_policy(tmp_path / "p.safetensors")
    with torch.no_grad():
        pt = torch.sigmoid(actor(torch.from_numpy(obs))).numpy()
    np.testing.assert_allclose(pol.prob(obs), pt, atol=1e-5)
    np.testing.assert_array_equal(pol.act(obs), (pt > 0.5).astype(np.int8))
    assert pol.act(obs).dtype == np.int8 and 0 < pol.act(obs).mean() < 1
    side = json.loads((tmp_path / "p.json").read_text())
    assert side["obs_version"] == 1 and side["hidden"] == [32, 32] and "git_sha" in side


def test_round_trip_and_loading_by_any_name(tmp_path):
    w, b = random_layers(np.random.default_rng(1))
    save_policy(tmp_path / "x", w, b, {"note": "t"})
    for name in ("x", "x.json", "x.safetensors"):
        pol = load_policy(tmp_path / name)
        for a, c in zip(pol.weights, w, strict=True):
            np.testing.assert_array_equal(a, c)
    assert pol.meta["note"] == "t" and pol.scheme.value == "ps2"
    save_policy(tmp_path / "drl_ve20.87", w, b, {})  # a dotted stem
    assert (tmp_path / "drl_ve20.87.json").exists()
    for name in ("drl_ve20.87", "drl_ve20.87.json", "drl_ve20.87.safetensors"):
        load_policy(tmp_path / name)
    with pytest.raises(ValueError, match="obs"):
        pol.act(np.zeros((3, 10), np.float32))


def make_bad(tmp_path: Path, kind: str) -> Path:
    w, b = random_layers(np.random.default_rng(2))
    stem = tmp_path / kind
    save_policy(stem, w, b, {})
    wpath, jpath = paths(stem)
    side = json.loads(jpath.read_text())
    if kind == "other_version":
        side["obs_version"] = 99
        jpath.write_text(json.dumps(side))
    elif kind == "corrupted":
        data = wpath.read_bytes()
        wpath.write_bytes(data[: len(data) // 2])
    elif kind == "garbage_json":
        jpath.write_text("{not json")
    elif kind == "shape_mismatch":
        side["hidden"] = [16, 8]
        jpath.write_text(json.dumps(side))
    elif kind == "wrong_input":
        w2, b2 = random_layers(np.random.default_rng(2), (10, 16, 1))
        from safetensors.numpy import save_file

        save_file({"layers.0.weight": w2[0], "layers.0.bias": b2[0],
                   "layers.1.weight": w2[1], "layers.1.bias": b2[1]}, str(wpath))
        side["hidden"] = [16]
        jpath.write_text(json.dumps(side))
    elif kind == "missing_weights":
        wpath.unlink()
    return wpath


KINDS = ["other_version", "corrupted", "garbage_json", "shape_mismatch", "wrong_input",
         "missing_weights"]


@pytest.mark.parametrize("kind", KINDS)
def test_bad_files_raise_policy_error(tmp_path, kind):
    with pytest.raises(PolicyError):
        load_policy(make_bad(tmp_path, kind))


@pytest.mark.parametrize("kind", ["other_version", "corrupted", "shape_mismatch"])
def test_bad_policy_file_exits_2_via_cli(tmp_path, kind):
    bad = make_bad(tmp_path, kind)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "platoonctl", "evaluate", "--policy", str(bad),
                        "--seeds", "2", "--n", "20"], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "policy" in p.stderr
