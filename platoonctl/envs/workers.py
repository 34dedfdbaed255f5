"""N SUMO episodes side by side: one subprocess per episode slot (libsumo is one simulation
per process), or one Ray actor per slot when a Ray address is given.

The protocol is three messages over a pipe: ``("start", Draw)`` -> the first decision round,
``("step", {agent: action})`` -> the next one with its measured reward, ``("close",)``.  A
worker runs its episodes with ``SumoEpisode`` (the run's own loop) and keeps PS2's baselines
(memory + the shared ``cache`` folder).  Processes are started with the ``spawn`` method (a
fresh interpreter: no forked libsumo or thread state).

``SumoVecEnv`` is what the PPO-CTDE trainer steps (``train/ppo.py``, the analytic
``TopoVecEnv``'s interface): E = workers episodes in lock step, (E, N) arrays padded to the
largest episode's agents (slots in order of first appearance; ``agent_mask`` = the agents on
the road at this round), the reward (E,) and per-episode ``info`` arrays.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.observation import obs_dim
from platoonctl.envs.sumo_config import TRAIN_STREAM, Draw, SumoEnvConfig, draw_episode
from platoonctl.errors import PlatoonctlError

#: the per-episode info keys of a step (each (E,))
INFO_KEYS = ("reward", "r_capacity", "r_stability", "d_flow_pct", "d_sd_pct", "flow",
             "flow_base", "sd_int", "sd_int_base", "n_agents", "join_rate", "round", "t")


# ============================================================================ worker side
class _Server:
    """The worker's state: one ``SumoEpisode`` and the current draw's baseline."""

    def __init__(self, cfg_json: dict[str, Any], work: str, cache: str | None) -> None:
        from platoonctl.envs.sumo_episode import SumoEpisode

        self.cfg = SumoEnvConfig.from_json(cfg_json)
        self.ep = SumoEpisode(self.cfg, Path(work), Path(cache) if cache else None)
        self.base = None
        self.k = 0

    def handle(self, cmd: str, arg: Any) -> dict[str, Any]:
        from platoonctl.envs.sumo_episode import reward_of

        if cmd == "start":
            draw = Draw(**arg)
            self.base = self.ep.baseline(draw)
            d = self.ep.start(draw)
            self.k = 0
            return _payload(d, None)
        if cmd == "step":
            d = self.ep.step(arg)
            self.k += 1
            return _payload(d, reward_of(d, self.base, self.k, self.cfg))
        raise ValueError(f"worker: unknown command {cmd!r}")


def _payload(d: Any, r: dict[str, float] | None) -> dict[str, Any]:
    return {"t": d.t, "agents": d.agents, "obs": d.obs, "done": d.done,
            "n_vehicles": d.n_vehicles, "reward": r}


def _serve(conn: Any, cfg_json: dict[str, Any], work: str, cache: str | None) -> None:
    """A worker process's loop (``spawn`` target)."""
    srv = None
    try:
        srv = _Server(cfg_json, work, cache)
        conn.send(("ready", None))
        while True:
            msg = conn.recv()
            if msg[0] == "close":
                break
            try:
                conn.send(("ok", srv.handle(msg[0], msg[1])))
            except (PlatoonctlError, ValueError) as exc:  # bad input: one line to the parent
                conn.send(("error", str(exc)))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        if srv is not None:
            srv.ep.close()
        conn.close()


# ============================================================================ parent side
class _ProcWorker:
    def __init__(self, cfg: SumoEnvConfig, work: Path, cache: Path | None) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, cfg.to_json(), str(work),
                                                     str(cache) if cache else None), daemon=True)
        self.proc.start()
        child.close()
        self._expect("ready")

    def send(self, cmd: str, arg: Any = None) -> None:
        self.conn.send((cmd, arg))

    def recv(self) -> dict[str, Any]:
        return self._expect("ok")

    def _expect(self, kind: str) -> Any:
        try:
            got, val = self.conn.recv()
        except EOFError:
            raise PlatoonctlError(f"sumo worker {self.proc.pid} died "
                                  f"(exit code {self.proc.exitcode})") from None
        if got == "error":
            raise PlatoonctlError(val)
        if got != kind:
            raise RuntimeError(f"worker: expected {kind!r}, got {got!r}")
        return val

    def close(self) -> None:
        try:
            self.conn.send(("close", None))
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=30)
        if self.proc.is_alive():
            self.proc.terminate()  # our own child, by its handle
            self.proc.join()


class _RayWorker:
    """The same server as a Ray actor (``--ray ADDRESS``)."""

    def __init__(self, cfg: SumoEnvConfig, work: Path, cache: Path | None, ray: Any) -> None:
        actor = ray.remote(_Server)
        self.ray = ray
        self.actor = actor.remote(cfg.to_json(), str(work), str(cache) if cache else None)
        self._ref = None

    def send(self, cmd: str, arg: Any = None) -> None:
        self._ref = self.actor.handle.remote(cmd, arg)

    def recv(self) -> dict[str, Any]:
        try:
            return self.ray.get(self._ref)
        except Exception as exc:  # a RayTaskError wraps the worker's exception
            raise PlatoonctlError(f"sumo worker (ray): {exc}".splitlines()[0]) from None

    def close(self) -> None:
        self.ray.kill(self.actor)


def connect_ray(address: str, n_cpus: int = 2) -> Any:
    """Connect to the Ray cluster at ``address`` (``local``: start one with ``n_cpus``) as
    ``experiment --ray`` does (experiments/executor.py: a TCP probe first, ``ray.init`` with a
    timeout, this checkout shipped to the workers); the module, or one line why not."""
    try:
        import ray
    except ImportError:
        raise PlatoonctlError("ray: not installed (pip install 'platoonctl[ray]'); run "
                              "without --ray for local subprocess workers") from None
    from platoonctl.experiments.executor import ExecOptions, _ray_connect

    if not ray.is_initialized():
        try:
            _ray_connect(ray, ExecOptions(workers=n_cpus, ray_address=address))
        except ValueError as exc:
            raise PlatoonctlError(str(exc)) from None
    return ray


class SumoVecEnv:
    """E = ``workers`` SUMO episodes in lock step (module docstring).  ``rng`` draws the
    episodes (``sumo_config.draw_episode``); ``reset(draws=...)`` runs given ones."""

    def __init__(self, cfg: SumoEnvConfig, workers: int = 2, seed: int | None = None,
                 work: str | Path | None = None, cache: str | Path | None = None,
                 ray_address: str | None = None, stream: int = TRAIN_STREAM) -> None:
        from platoonctl.envs.sumo_episode import check_scenarios

        if workers < 1:
            raise ValueError(f"workers: must be >= 1, got {workers!r}")
        check_scenarios(cfg)  # the run's one-line errors, in this process, before any worker
        self.cfg = cfg
        self.n_episodes = int(workers)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed or 0, stream]))
        self._tmp = None
        if work is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="platoonctl_vec_")
            work = self._tmp.name
        self.work = Path(work)
        self.cache = Path(cache) if cache else self.work / "baselines"
        ray = connect_ray(ray_address, int(workers)) if ray_address else None
        self._workers: list[Any] = []
        try:
            for i in range(self.n_episodes):
                w = self.work / f"w{i}"
                self._workers.append(_RayWorker(cfg, w, self.cache, ray) if ray
                                     else _ProcWorker(cfg, w, self.cache))
        except BaseException:
            self.close()
            raise
        self.dim = obs_dim(cfg.obs_version)
        self.agent_mask: NDArray[np.bool_] = np.zeros((self.n_episodes, 0), bool)
        self.draws: list[Draw] = []
        self.round = 0
        self._slots: list[dict[str, int]] = []
        self._done = np.ones(self.n_episodes, bool)

    # ------------------------------------------------------------------ the trainer's API
    def reset(self, seed: int | None = None,
              draws: list[Draw] | None = None) -> tuple[NDArray[np.float32], dict]:
        if seed is not None:
            self.rng = np.random.default_rng(np.random.SeedSequence([seed, TRAIN_STREAM]))
        self.draws = list(draws) if draws is not None else [
            draw_episode(self.rng, self.cfg) for _ in range(self.n_episodes)]
        if len(self.draws) != self.n_episodes:
            raise ValueError(f"draws: expected {self.n_episodes}, got {len(self.draws)}")
        for w, d in zip(self._workers, self.draws, strict=True):
            w.send("start", asdict(d))
        got = [w.recv() for w in self._workers]
        self._slots = [{} for _ in got]
        self.round = 0
        self._done[:] = False
        obs = self._arrays(got)
        return obs, {"n_agents": self.agent_mask.sum(axis=1)}

    def step(self, actions: NDArray) -> tuple[NDArray[np.float32], NDArray[np.float64],
                                               NDArray[np.bool_], NDArray[np.bool_], dict]:
        if self._done.any():
            raise RuntimeError("step: call reset() first (the episodes have ended)")
        a = np.asarray(actions)
        if a.shape != self.agent_mask.shape:
            raise ValueError(f"actions: expected shape {self.agent_mask.shape}, got {a.shape}")
        mask = self.agent_mask
        for e, w in enumerate(self._workers):
            slots = self._slots[e]
            w.send("step", {v: int(a[e, s] != 0) for v, s in slots.items() if mask[e, s]})
        got = [w.recv() for w in self._workers]
        n_ag = mask.sum(axis=1)
        joins = np.array([(a[e][mask[e]] != 0).sum() for e in range(self.n_episodes)])
        self.round += 1
        obs = self._arrays(got)
        info: dict[str, NDArray] = {k: np.array([g["reward"][k] for g in got], np.float64)
                                    for k in ("reward", "r_capacity", "r_stability",
                                              "d_flow_pct", "d_sd_pct", "flow", "flow_base",
                                              "sd_int", "sd_int_base")}
        info |= {"n_agents": n_ag.astype(np.float64),
                 "join_rate": joins / np.maximum(n_ag, 1),
                 "round": np.full(self.n_episodes, float(self.round)),
                 "t": np.array([g["t"] for g in got], np.float64)}
        done = np.array([bool(g["done"]) for g in got])
        self._done = done.copy()
        return obs, info["reward"], done, np.zeros_like(done), info

    def close(self) -> None:
        for w in self._workers:
            w.close()
        self._workers = []
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __del__(self) -> None:  # a forgotten close still stops the workers
        if getattr(self, "_workers", None) and os.getpid() == getattr(self, "_pid", os.getpid()):
            self.close()

    # ------------------------------------------------------------------ helpers
    def _arrays(self, got: list[dict[str, Any]]) -> NDArray[np.float32]:
        """(E, N, D) observations and the agent mask of this round; new agents get slots."""
        for e, g in enumerate(got):
            slots = self._slots[e]
            for v in g["agents"]:
                if v not in slots:
                    slots[v] = len(slots)
        n = max([len(s) for s in self._slots] + [1])
        obs = np.zeros((self.n_episodes, n, self.dim), np.float32)
        mask = np.zeros((self.n_episodes, n), bool)
        for e, g in enumerate(got):
            if g["done"]:
                continue  # the last round: nobody acts any more
            idx = [self._slots[e][v] for v in g["agents"]]
            if idx:
                obs[e, idx] = g["obs"]
                mask[e, idx] = True
        self.agent_mask = mask
        return obs
