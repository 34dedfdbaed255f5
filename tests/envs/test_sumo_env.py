"""The SUMO env (platoonctl.envs): PettingZoo and Gymnasium checks without skips, real libsumo
on small scenarios, the measured reward's pairing with PS2, same seed -> same bytes, the run's
one-line errors, the subprocess workers."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from platoonctl.envs.sumo_config import Draw, SumoEnvConfig
from platoonctl.errors import PlatoonctlError

TINY = SumoEnvConfig(scenarios=("tiny",), rounds=3, round_s=15.0)
#: vehicles enter (a flow over three edges) during the rounds
MULTI = SumoEnvConfig(scenarios=("multi_edge",), rounds=4, round_s=25.0, end_s=160.0)


@pytest.fixture
def strict_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.mark.parametrize("cfg", [TINY, MULTI], ids=["tiny", "multi_edge"])
def test_parallel_api_test_passes(cfg, tmp_path: Path, strict_warnings) -> None:
    from pettingzoo.test import parallel_api_test

    from platoonctl.envs.sumo_parallel import SumoParallelEnv

    env = SumoParallelEnv(cfg, seed=3, work=tmp_path)
    try:
        parallel_api_test(env, num_cycles=50)  # any warning fails (no skips)
    finally:
        env.close()


def test_check_env_passes_on_the_registered_id(tmp_path: Path, strict_warnings) -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import platoonctl.envs  # noqa: F401  (registers platoonctl/Sumo-v0)

    env = gym.make("platoonctl/Sumo-v0", cfg=TINY, work=str(tmp_path))
    try:
        check_env(env.unwrapped)  # render and close checks included
    finally:
        env.close()


def _episode(env, seed: int, policy) -> tuple[list[bytes], list[float], list[list[str]]]:
    obs, _ = env.reset(seed=seed)
    seen, rewards, agents = [b"".join(obs[a].tobytes() for a in env.agents)], [], []
    while env.agents:
        acts = {a: policy(a, obs[a]) for a in env.agents}
        obs, r, *_ = env.step(acts)
        seen.append(b"".join(obs[a].tobytes() for a in sorted(obs)))
        rewards.append(next(iter(r.values())))
        agents.append(sorted(obs))
    return seen, rewards, agents


def test_same_seed_gives_the_same_bytes(tmp_path: Path) -> None:
    """Two envs in one process, the same seed and actions: identical observation bytes and
    rewards (deterministic on one machine; nothing is compared across machines)."""
    from platoonctl.envs.sumo_parallel import SumoParallelEnv

    def alternate(a: str, o: np.ndarray) -> int:
        return int(o[0] > 0.5)

    runs = []
    for i in range(2):
        env = SumoParallelEnv(MULTI, work=tmp_path / f"e{i}")
        try:
            runs.append(_episode(env, 11, alternate))
        finally:
            env.close()
    assert runs[0] == runs[1]
    assert any(r != 0.0 for r in runs[0][1])  # not a trivial episode


def test_ps2_actions_score_exactly_zero(tmp_path: Path) -> None:
    """Every agent joining with PS2 as the fallback is the baseline run itself."""
    from platoonctl.envs.sumo_parallel import SumoParallelEnv

    env = SumoParallelEnv(TINY, work=tmp_path)
    try:
        _, rewards, _ = _episode(env, 5, lambda a, o: 1)
        _, leave, _ = _episode(env, 5, lambda a, o: 0)
    finally:
        env.close()
    assert rewards == [0.0] * TINY.rounds
    assert leave != rewards  # the actions do reach SUMO


@pytest.mark.parametrize("kw, match", [
    ({"scenarios": ("no_such_scenario",)}, "no_such_scenario: scenario file not found"),
    ({"scenarios": ("flows_mixed",)}, "vTypes without a platoonctl type"),
    ({"scenarios": ("flows_mixed",), "type_map": "passenger=XX"}, "unknown type 'XX'"),
])
def test_bad_scenario_or_type_map_is_the_runs_error(kw, match, tmp_path: Path, capsys) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sumo"))
    from _sumo_helpers import cli

    from platoonctl.envs.sumo_parallel import SumoParallelEnv

    with pytest.raises(PlatoonctlError, match=match) as exc:
        SumoParallelEnv(SumoEnvConfig(**kw), work=tmp_path)
    # platoonctl run says the same, and train --env sumo too (one line, exit 2)
    scen = kw["scenarios"][0]
    tm = ["--type-map", kw["type_map"]] if "type_map" in kw else []
    for argv in (["run", scen, *tm, "--no-progress", "--out", str(tmp_path / "r")],
                 ["train", "--env", "sumo", "--scenario", scen, *tm, "--out",
                  str(tmp_path / "t")]):
        rc = cli(*argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
        assert str(exc.value) in lines[0], (lines[0], str(exc.value))
    assert not (tmp_path / "t").exists() and not (tmp_path / "t.partial").exists()


def test_workers_step_side_by_side_and_agree(tmp_path: Path) -> None:
    """Two spawned workers on the same draw give the same rewards and observations; on
    another draw, other ones."""
    from platoonctl.envs.workers import SumoVecEnv

    env = SumoVecEnv(TINY, workers=2, seed=1, work=tmp_path)
    try:
        same = [Draw("tiny", 7, 49), Draw("tiny", 7, 49)]
        obs, _ = env.reset(draws=same)
        assert np.array_equal(obs[0], obs[1]) and env.agent_mask.any()
        rs = []
        for k in range(TINY.rounds):
            obs, r, term, trunc, info = env.step(env.agent_mask.astype(np.int8) * (k % 2))
            assert r[0] == r[1] and not trunc.any()
            rs.append(r.copy())
        assert term.all() and not env.agent_mask.any()
        env.reset(draws=[Draw("tiny", 7, 49), Draw("tiny", 8, 50)])
        r2 = [env.step(env.agent_mask.astype(np.int8) * (k % 2))[1] for k in range(TINY.rounds)]
        assert [r[0] for r in r2] == [r[0] for r in rs]  # the same draw again: same rewards
        assert any(a[1] != b[1] for a, b in zip(r2, rs, strict=True))
    finally:
        env.close()
