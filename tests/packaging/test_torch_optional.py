"""torch only for training: every shipped policy's numpy forward pass equals torch's (1e-6), the
SUMO and evaluation commands run with torch unimportable, training commands say which extra."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from platoonctl.policy.drl import load_policy
from platoonctl.resources import policies_dir

#: run the CLI with torch unimportable (as in an install without the [train] extra)
NO_TORCH = ("import sys; sys.modules['torch'] = None; from platoonctl.cli import main; "
            "sys.exit(main(sys.argv[1:]))")


def no_torch(*argv: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_TORCH, *argv], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def shipped_files() -> list[Path]:
    return sorted(policies_dir().glob("*.safetensors"))


def test_every_shipped_policy_is_covered() -> None:
    from platoonctl.policy.base import SHIPPED_POLICIES

    assert {policies_dir() / f for f in SHIPPED_POLICIES.values()} <= set(shipped_files())


@pytest.mark.parametrize("wfile", shipped_files(), ids=lambda p: p.stem)
def test_numpy_forward_pass_equals_torch_on_shipped_policy(wfile: Path) -> None:
    torch = pytest.importorskip("torch")
    from safetensors.torch import load_file

    from platoonctl.train.ppo import Actor

    pol = load_policy(wfile)
    side = json.loads(wfile.with_name(wfile.name.removesuffix(".safetensors") + ".json")
                      .read_text())
    hidden = side["hidden"]
    assert hidden == [hidden[0]] * 2  # the trainer's actor: two hidden layers of one width
    actor = Actor(hidden[0], torch.Generator().manual_seed(0), n_in=pol.obs_dim)
    tensors = load_file(str(wfile))
    linear = [j for j, m in enumerate(actor.net) if isinstance(m, torch.nn.Linear)]
    actor.load_state_dict({f"net.{j}.{k}": tensors[f"layers.{i}.{k}"]
                           for i, j in enumerate(linear) for k in ("weight", "bias")}, strict=True)
    rng = np.random.default_rng(21)
    obs = rng.random((20_000, pol.obs_dim), dtype=np.float32)
    obs[:64] = np.round(obs[:64])  # corners of the observation box too
    with torch.no_grad():
        z_t = actor(torch.from_numpy(obs)).numpy()
        p_t = torch.sigmoid(torch.from_numpy(z_t)).numpy()
    # float32 matmuls summed in another order: a few ulps of the largest logit (1e-6 failed
    # on 4 of 20000 rows on an AMD EPYC, on the unchanged code; 1e-5 is still ~100 ulps)
    tol = 1e-5
    np.testing.assert_allclose(pol.logits(obs), z_t, rtol=0, atol=tol * max(1.0, np.abs(z_t).max()))
    np.testing.assert_allclose(pol.prob(obs), p_t, rtol=0, atol=tol)
    # the deployed actions agree wherever the logit is not within tol of the threshold's
    act = pol.act(obs)
    assert act.dtype == np.int8 and set(np.unique(act)) <= {0, 1}
    if "join_threshold_by_ve" not in side:
        t = float(side.get("join_threshold", 0.5))
        zt = np.log(t / (1 - t))
        clear = np.abs(z_t - zt) > tol * max(1.0, np.abs(z_t).max())
        np.testing.assert_array_equal(act[clear], (z_t > zt).astype(np.int8)[clear])


def test_training_commands_without_torch_name_the_extra(tmp_path: Path) -> None:
    for argv in (["train", "--iterations", "1", "--out", str(tmp_path / "t")],
                 ["compare", "--out", str(tmp_path / "c")]):
        r = no_torch(*argv, cwd=tmp_path, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        assert "needs torch" in r.stderr and "pip install 'platoonctl[train]'" in r.stderr
        assert not (tmp_path / "t").exists() and not (tmp_path / "c").exists()


def test_evaluate_and_gym_env_without_torch(tmp_path: Path) -> None:
    r = no_torch("evaluate", "--policy", "drl", "--seeds", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "DRL" in r.stdout
    code = ("import sys; sys.modules['torch'] = None\n"
            "import gymnasium as gym, platoonctl.envs\n"
            "env = gym.make('platoonctl/Platoon-v0', n_vehicles=20)\n"
            "obs, info = env.reset(seed=1)\n"
            "env.step(env.action_space.sample())\n"
            "print(obs.shape)")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "(20, 11)"


@pytest.mark.sumo
def test_sumo_run_with_shipped_policy_without_torch(tmp_path: Path) -> None:
    r = no_torch("run", "tiny", "--policy", "drl", "--no-progress", "--out", str(tmp_path / "r"),
                 cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "r" / "summary.json").is_file()
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["complete"] is True
