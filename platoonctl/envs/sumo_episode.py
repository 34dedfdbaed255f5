"""One SUMO episode that stops at its decision rounds: ``platoonctl run``'s own phases and loop.

The episode is ``sumo.runner``'s run: ``plan_run`` (the run's checks and one-line errors),
``write_inputs`` (derived vTypes, SUMO's own check), the adapter, the ``PlatoonController``
and ``simulate`` (the hot loop).  Two things differ from a run: the recorder is the reward's
``WindowMeter`` (no tables are written), and the policy is ``HeldPolicy``: each C vehicle
keeps the action its agent chose at the last decision round; a vehicle without one (warm-up,
entered since) acts as ``fallback``.  The controller still runs every control interval, as
in a run (range checks, observations, topology, commands).

``simulate`` runs in a thread; a listener called after every step hands the state of each
decision round to the caller and waits for the agents' actions.  libsumo is one simulation
per process: one ``SumoEpisode`` is live per process at a time (parallel envs: ``workers``).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.types import IS_CONNECTED
from platoonctl.envs.sumo_config import Draw, SumoEnvConfig, is_paper_scenario, scenario_path
from platoonctl.envs.sumo_measure import Window, WindowMeter, round_reward
from platoonctl.errors import PlatoonctlError
from platoonctl.policy.base import Policy, resolve_policy
from platoonctl.sumo.controller import PlatoonController
from platoonctl.sumo.run_types import LoopResult, RunConfig

#: decision times are compared in integer milliseconds
_MS = 1000


class EpisodeOver(Exception):
    """Raised by the listener to leave the run loop (the episode's last round, or an abort)."""


class HeldPolicy:
    """The controller's policy inside the env: the held action of each C vehicle (set per
    decision round by ``hold``), ``fallback`` for the others.  It records the observations
    of its last call: the ones a decision round hands to the agents.

    Between two decision rounds the actions are a function of the observations (and the
    vehicle ids, fixed until a reorder, which the controller re-plans anyway), so the
    controller may skip rounds whose inputs repeat, as for any deterministic policy; when the
    agents change the held actions, ``PlatoonController.replan`` makes it decide again."""

    deterministic = True
    path = None
    identity = None

    def __init__(self, fallback: Policy, obs_version: int) -> None:
        self.fallback = fallback
        self.obs_version = obs_version
        self.name = "env"
        self.label = f"env (fallback {fallback.label})"
        self.scheme = fallback.scheme
        self.trained_on = getattr(fallback, "trained_on", None)  # its v_e grid (version 2)
        self.held: dict[str, int] = {}
        self.ctrl: PlatoonController | None = None
        self.last_ids: list[str] = []
        self.last_obs: NDArray[np.float32] = np.zeros((0, 0), np.float32)

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        ctrl = self.ctrl
        assert ctrl is not None
        rows = np.flatnonzero(IS_CONNECTED[ctrl.types])
        ids = ctrl.ids
        vids = [ids[i] for i in rows]
        held = self.held
        got = [held.get(v, -1) for v in vids]
        a = np.asarray(got, dtype=np.int8)
        miss = a < 0
        if miss.any():
            a[miss] = np.asarray(self.fallback.act(obs[miss]), dtype=np.int8)
        self.last_ids, self.last_obs = vids, obs
        return a


@dataclass
class Decision:
    """The state of one decision round (after the round's window, if any, has closed)."""

    t: float
    agents: list[str]  # the C vehicles on the road (road order), the disturbance vehicle out
    obs: NDArray[np.float32]  # (len(agents), D)
    window: Window | None  # the round that just ended (None at the first decision)
    done: bool  # the episode's last decision (or the road emptied / the run ended)
    n_vehicles: int = 0
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class Baseline:
    """PS2 on a draw: its windows, and the C vehicles present at its decision rounds."""

    windows: list[Window]
    agents: list[str]

    @property
    def sd_total(self) -> float:
        return float(sum(w.sd_int for w in self.windows))

    def to_json(self) -> dict[str, Any]:
        return {"windows": [w.to_list() for w in self.windows], "agents": self.agents}

    @classmethod
    def of(cls, d: dict[str, Any]) -> Baseline:
        return cls([Window.of(w) for w in d["windows"]], list(d["agents"]))


def check_scenarios(cfg: SumoEnvConfig) -> None:
    """Every scenario of ``cfg`` read and checked as ``run`` does (one-line PlatoonctlError /
    ValueError), before any simulation; also the fallback policy."""
    from platoonctl.sumo.runner import plan_run

    fb = resolve_policy(cfg.fallback, cfg.dynamics)
    if fb.name not in ("ps1", "ps2", "none") and fb.obs_version != cfg.obs_version:
        raise PlatoonctlError(f"fallback: policy {fb.label} reads observation version "
                              f"{fb.obs_version}, the env's agents version {cfg.obs_version}")
    for s in cfg.scenarios:
        plan_run(_run_config(cfg, Draw(s, None, 1), scenario_path(s)), policy=fb)


def _run_config(cfg: SumoEnvConfig, draw: Draw, path: Path) -> RunConfig:
    return RunConfig(scenario=path, policy="ps2", dynamics=cfg.dynamics, seed=draw.sumo_seed,
                     end_s=cfg.end_s, fcd_period_s=0.0, sample_interval_s=cfg.sample_interval_s,
                     control_interval_s=cfg.control_interval_s,
                     disturbance_decel=draw.decel if draw.decel is not None else 1.0,
                     type_map=cfg.type_map, unmapped=cfg.unmapped)


class SumoEpisode:
    """Runs episodes of one process (one at a time).  ``work`` holds the redrawn scenarios
    and each episode's run folder (SUMO's log and the derived vTypes)."""

    def __init__(self, cfg: SumoEnvConfig, work: Path, cache: Path | None = None) -> None:
        self.cfg = cfg
        self.work = Path(work)
        self.cache = cache
        self.fallback = resolve_policy(cfg.fallback, cfg.dynamics)
        self._baselines: dict[str, Baseline] = {}
        self._thread: threading.Thread | None = None
        self._to_sim: queue.Queue = queue.Queue()
        self._from_sim: queue.Queue = queue.Queue()
        self._policy: HeldPolicy | None = None
        self._n = 0
        #: the last run's loop: wall and thread CPU time of ``simulate`` [s] (waits for the
        #: caller's actions excluded) and simulation steps (tools/bench_sumo_env.py)
        self.timing: dict[str, float] = {}

    # ------------------------------------------------------------------ the draw's inputs
    def scenario_of(self, draw: Draw) -> Path:
        """The draw's scenario file: a paper scenario redrawn with its type seed (cached)."""
        p = scenario_path(draw.scenario)
        if draw.type_seed is None or not is_paper_scenario(draw.scenario):
            return p
        from platoonctl.sumo.scenario import ScenarioSpec, write_scenario

        meta = json.loads(((p if p.is_dir() else p.parent) / "scenario.json").read_text())
        spec = dict(meta["spec"], seed=draw.type_seed, sumo_seed=draw.sumo_seed)
        d = self.work / "scenarios" / f"{Path(draw.scenario).name}_t{draw.type_seed}"
        cfg_file = d / "scenario.sumocfg"
        if not cfg_file.is_file():
            write_scenario(d, ScenarioSpec(**spec))
        return cfg_file

    def decision_times_ms(self, end_s: float) -> list[int]:
        """The K + 1 decision times [ms]: the last at the run's end."""
        end = round(end_s * _MS)
        step = round(self.cfg.round_s * _MS)
        return [end - (self.cfg.rounds - k) * step for k in range(self.cfg.rounds + 1)]

    # ------------------------------------------------------------------ the baseline
    def baseline(self, draw: Draw) -> Baseline:
        """PS2's windows on ``draw`` (memory, then the ``cache`` folder, then a run; a live
        episode is closed first: one simulation per process)."""
        key = draw.key(self.cfg)
        b = self._baselines.get(key)
        if b is None and self.cache is not None:
            f = self.cache / f"{key}.json"
            if f.is_file():
                b = Baseline.of(json.loads(f.read_text()))
        if b is None:
            self.close()
            b = self._run_baseline(draw)
            if self.cache is not None:
                from platoonctl import atomic

                self.cache.mkdir(parents=True, exist_ok=True)
                atomic.write_json(self.cache / f"{key}.json", b.to_json())
        self._baselines[key] = b
        return b

    def _run_baseline(self, draw: Draw) -> Baseline:
        ps2 = resolve_policy("ps2")
        seen: dict[str, None] = {}
        windows: list[Window] = []
        sim = self._setup(draw, ps2)
        times = self.decision_times_ms(sim["plan"].end_s)
        meter = sim["meter"]
        state = {"k": 0}

        def listener(t: float) -> None:
            k = state["k"]
            ctrl = sim["ctrl"]
            if k > len(times) - 1 or round(t * _MS) < times[k]:
                return
            if k > 0:
                windows.append(meter.close())
            else:
                meter.close()
            c = IS_CONNECTED[ctrl.types]
            if k < len(times) - 1:  # agents act at rounds 0..K-1
                    seen.update(dict.fromkeys(v for v, ci in zip(ctrl.ids, c, strict=True)
                                          if ci and v != ctrl.leader_id))
            state["k"] = k + 1
            if k == len(times) - 1:
                raise EpisodeOver

        self._simulate(sim, listener)
        while len(windows) < self.cfg.rounds:  # the road emptied early: nothing measured
            windows.append(meter.close())
        return Baseline(windows, list(seen))

    # ------------------------------------------------------------------ the agents' episode
    def start(self, draw: Draw) -> Decision:
        """Start ``draw`` (closing a live episode first); returns its first decision round."""
        self.close()
        pol = HeldPolicy(self.fallback, self.cfg.obs_version)
        sim = self._setup(draw, pol)
        pol.ctrl = sim["ctrl"]
        self._policy = pol
        self._to_sim, self._from_sim = queue.Queue(), queue.Queue()
        self._thread = threading.Thread(target=self._episode, args=(sim,), daemon=True)
        self._thread.start()
        return self._receive()

    def step(self, actions: dict[str, int]) -> Decision:
        """Hold ``actions`` (agent -> 0/1) for the next round; its decision round."""
        if self._thread is None:
            raise RuntimeError("step: no episode is running (call start)")
        self._to_sim.put(("act", actions))
        return self._receive()

    def close(self) -> None:
        """End the live episode, if any (SUMO closed before this returns)."""
        th = self._thread
        if th is None:
            return
        if th.is_alive():
            self._to_sim.put(("abort", None))
            th.join()
        self._thread = None

    def _receive(self) -> Decision:
        kind, val = self._from_sim.get()
        if kind == "error":
            self._thread = None
            raise val
        if val.done:
            assert self._thread is not None
            self._thread.join()
            self._thread = None
        return val

    def _episode(self, sim: dict[str, Any]) -> None:
        times = self.decision_times_ms(sim["plan"].end_s)
        meter = sim["meter"]
        pol = self._policy
        assert pol is not None
        state = {"k": 0, "sent_done": False, "wait_s": 0.0}

        def decide(t: float, done: bool) -> None:
            k = state["k"]
            win = meter.close()
            d = self._decision(t, sim["ctrl"], pol, win if k > 0 else None, done)
            state["k"] = k + 1
            self._from_sim.put(("ok", d))
            if done:
                state["sent_done"] = True
                raise EpisodeOver
            t_wait = time.perf_counter()
            kind, actions = self._to_sim.get()
            state["wait_s"] += time.perf_counter() - t_wait
            if kind == "abort":
                raise EpisodeOver
            pol.held.update({str(a): int(v) for a, v in actions.items()})
            sim["ctrl"].replan()  # the rule changed: decide at the next control round

        def listener(t: float) -> None:
            k = state["k"]
            if k < len(times) and round(t * _MS) >= times[k]:
                decide(t, k == len(times) - 1)

        try:
            res = self._simulate(sim, listener)
            self.timing["loop_s"] -= state["wait_s"]
            if not state["sent_done"]:  # ended before the last round (road emptied)
                self._from_sim.put(("ok", self._decision(res.t_end, sim["ctrl"], pol,
                                                         meter.close(), True)))
        except BaseException as exc:  # to the caller's thread
            self._from_sim.put(("error", exc))

    @staticmethod
    def _decision(t: float, ctrl: PlatoonController, pol: HeldPolicy, win: Window | None,
                  done: bool) -> Decision:
        ids = ctrl.ids
        present = set(ids)
        keep = [i for i, v in enumerate(pol.last_ids) if v in present and v != ctrl.leader_id]
        agents = [pol.last_ids[i] for i in keep]
        obs = (pol.last_obs[keep].astype(np.float32, copy=True) if keep
               else np.zeros((0, pol.last_obs.shape[1] if pol.last_obs.ndim == 2 else 0),
                             np.float32))
        return Decision(round(t, 3), agents, obs, win, done, len(ids))

    # ------------------------------------------------------------------ one run's set-up
    def _setup(self, draw: Draw, policy: Any) -> dict[str, Any]:
        from platoonctl.sumo.runner import make_run_dir, plan_run, sumo_args, write_inputs

        path = self.scenario_of(draw)
        rc = _run_config(self.cfg, draw, path)
        plan = plan_run(rc, policy=policy)
        self._n += 1
        out = make_run_dir(rc, plan, self.work / "runs" / f"ep{self._n % 4}")
        args = sumo_args(rc, plan, out)
        check = write_inputs(rc, plan, out, args)
        check.wait()
        sd_from = 0.0
        if self.cfg.sd_from_disturbance and plan.disturbance is not None:
            sd_from = plan.disturbance.start_s
        return {"rc": rc, "plan": plan, "out": out, "args": args, "policy": policy,
                "meter": WindowMeter(self.cfg.exclude_k, sd_from), "ctrl": None}

    def _simulate(self, sim: dict[str, Any], listener) -> LoopResult:
        """Start SUMO, build the controller (``sim['ctrl']``, filled in before the loop) and
        run the loop until its end or an ``EpisodeOver``; SUMO is closed on return."""
        from platoonctl.sumo.adapter import SUMO_ERRORS
        from platoonctl.sumo.events import EventPlayer, parse_events
        from platoonctl.sumo.runner import _adapter, simulate

        rc, plan, out = sim["rc"], sim["plan"], sim["out"]
        adapter = _adapter(rc, plan, None, out)
        res = LoopResult()
        try:
            adapter.start(sim["args"], stderr_path=out / "sumo.stderr")
            if sim["ctrl"] is None:
                sim["ctrl"] = PlatoonController(adapter, plan.policy, plan.ccfg,
                                                catalog=plan.catalog)
            if isinstance(sim["policy"], HeldPolicy):
                sim["policy"].ctrl = sim["ctrl"]
            listeners = [listener]
            events = parse_events(plan.scenario.meta, "scenario.json")  # as the run plays them
            if events:
                res.events = EventPlayer(adapter, events)
                listeners.insert(0, res.events)
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                simulate(rc, plan, adapter, sim["ctrl"], sim["meter"], res, listeners, None)
            except EpisodeOver:
                pass
            # CPU time of this thread: the waits for the caller's actions cost none
            self.timing = {"loop_s": time.perf_counter() - t0,
                           "loop_cpu_s": time.thread_time() - c0,
                           "steps": round(res.t_end * _MS) / plan.step_ms}
        except SUMO_ERRORS as exc:
            raise PlatoonctlError(f"sumo: {exc}") from None
        finally:
            adapter.close()
        return res


def reward_of(d: Decision, base: Baseline, k: int, cfg: SumoEnvConfig) -> dict[str, float]:
    """The reward of round k (1-based: the window ``d`` closed) against PS2's."""
    assert d.window is not None
    return round_reward(d.window, base.windows[k - 1], base.sd_total, cfg.rounds, cfg.reward)
