"""The project's speed vocabulary: one name per meaning, one default in one place.  Pure.

Three speeds used to share the name ``v_ref``; they are different things:

* ``v_e`` — the analytic model's operating (equilibrium) speed [m/s]: capacity, G_h, the
  analytic spacings and the version-2 observation's speed input are evaluated at it (the
  paper's v_e, SPEC §6).  Training draws it from a ``VeSpec``: one speed or a range on a grid.
* ``v_recovery`` — the reference of a SUMO run's recovery criterion and of ``dev_max``
  [m/s]: by default the disturbance vehicle's measured speed just before its dip
  (``V_RECOVERY_NO_DISTURBANCE_MS`` in a run without a disturbance).
* ``v_measured`` — the v_e the SUMO controller tells a version-2 policy and the oracle
  (``OperatingSpeed``): the front vehicle's speed on the policy's grid, a new value once held
  for 30 s; at equilibrium the mean speed of the road.

Output files keep the names users' scripts read (``v_ref`` columns of evaluate's tables,
``recovery.v_ref_mps`` of summary.json, ``training_args.v_ref*`` of older sidecars).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: the paper's operating speed, the default v_e of every analytic command [m/s]
V_E_DEFAULT_MS = 20.0
#: the generalist's training range of v_e [m/s] and its grid [m/s]
V_E_TRAIN_RANGE_MS = (20.0, 21.5)
V_E_TRAIN_STEP_MS = 0.05
#: the step of the speeds a benchmark or a validation visits across a trained range [m/s]
#: (fine enough for a zone like 21.0-21.3 m/s, where the sumo profile's G_h(PS2) crosses 0)
V_E_BENCH_STEP_MS = 0.1
#: dev_max reference of a run without a disturbance and without --v-recovery [m/s]
V_RECOVERY_NO_DISTURBANCE_MS = 20.0


@dataclass(frozen=True)
class VeSpec:
    """One operating speed (``hi`` None) or a range [lo, hi] drawn uniformly and snapped to a
    grid of ``step`` m/s (0 = continuous)."""

    lo: float
    hi: float | None = None
    step: float = 0.0

    def __post_init__(self) -> None:
        lo, step = float(self.lo), float(self.step)
        hi = lo if self.hi is None else float(self.hi)
        if self.hi is None and not (math.isfinite(lo) and lo > 0):
            raise ValueError(f"v_e: invalid operating speed {lo:g} m/s (need > 0)")
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"v_e: empty or invalid v_e range {lo:g}..{hi:g} m/s "
                             "(need 0 < LO <= HI)")
        if not (math.isfinite(step) and step >= 0):
            raise ValueError(f"v_e step: must be >= 0 [m/s], got {self.step!r}")

    @classmethod
    def of(cls, one: float, rng: tuple[float, float] | list[float] | None,
           step: float) -> VeSpec:
        """From the (one speed, range or None, step) fields configs and sidecars carry."""
        if rng is None:
            return cls(float(one))
        lo, hi = (float(x) for x in rng)
        return cls(lo, hi, float(step))

    @property
    def is_fixed(self) -> bool:
        return self.hi is None

    @property
    def bounds(self) -> tuple[float, float]:
        """(lo, hi) [m/s]; (v, v) for one speed."""
        return (float(self.lo), float(self.lo if self.hi is None else self.hi))

    def draw(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """n speeds: the fixed one, or U[lo, hi] on the grid (rounded to 1e-6 m/s)."""
        if self.is_fixed:
            return np.full(n, float(self.lo))
        lo, hi = self.bounds
        v = rng.uniform(lo, hi, size=n)
        if self.step > 0:
            k = np.round((v - lo) / self.step)
            v = np.round(np.minimum(lo + k * self.step, hi), 6)
        return v

    def snap(self, v: float) -> float:
        """A speed on this spec's grid (``on_grid``); itself for one speed or no grid."""
        g = self.grid()
        return float(v) if g is None else on_grid(v, g[0], g[2])

    def grid(self) -> tuple[float, float, float] | None:
        """(lo, hi, step) of a gridded range; None for one speed or a continuous range."""
        return None if self.is_fixed or self.step <= 0 else (*self.bounds, float(self.step))

    def visited(self, step: float = V_E_BENCH_STEP_MS) -> list[float]:
        """The speeds a benchmark visits: the one speed, or lo, lo + step, ... up to hi (hi
        included), rounded to 1e-6 m/s."""
        if self.is_fixed:
            return [float(self.lo)]
        lo, hi = self.bounds
        n = int(math.floor((hi - lo) / step + 1e-9))
        out = [round(lo + k * step, 6) for k in range(n + 1)]
        return out if abs(out[-1] - hi) < 1e-9 else [*out, round(hi, 6)]

    def describe(self) -> str:
        """For titles and tables: '20 m/s' or 'U[20, 21.5] m/s (grid 0.05)'."""
        if self.is_fixed:
            return f"{self.lo:g} m/s"
        lo, hi = self.bounds
        grid = f" (grid {self.step:g})" if self.step > 0 else ""
        return f"U[{lo:g}, {hi:g}] m/s{grid}"


def on_grid(v: float, lo: float, step: float) -> float:
    """``v`` [m/s] on the grid lo + k step, written as ``VeSpec.draw`` writes its values (k
    rounded half to even, the speed to 1e-6 m/s): a measured speed within step / 2 of a drawn
    v_e gives that v_e bit for bit (the SUMO controller tells a policy its measured speed
    so, what training told it).  Not clipped to a range: a speed beyond it stays beyond."""
    return float(np.round(lo + np.round((float(v) - lo) / step) * step, 6))


#: how long the front vehicle must hold a new speed before it is told as the new v_e [s]
V_E_HOLD_S = 30.0


@dataclass(frozen=True)
class OperatingSpeed:
    """The operating speed v_e the SUMO controller tells a contextual policy (and the oracle)
    from the measured road, one rule for both.

    The equilibrium speed of a single-lane string is its front vehicle's: every follower
    converges to the speed ahead.  The mean speed is not, while platoons form (followers close
    their gaps faster than the front: 22.6 m/s measured on a 20 m/s string) or a disturbance
    passes.  So v_e is the front vehicle's speed on the policy's grid (``snap``), and a new
    value is told only once the front vehicle has held it for ``hold_s`` seconds: a braking
    front (the disturbance) is not told, a new cruising speed is.  The first round tells the
    front vehicle's speed at once.  At equilibrium (every vehicle at the env's v_e) this is
    the env's v_e bit for bit (tests/train/test_one_observation.py)."""

    hold_s: float = V_E_HOLD_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise ValueError(f"v_e hold: must be >= 0 s, got {self.hold_s!r}")

    def next(self, front_mps: float, t_s: float, state: SpeedState) -> float:
        """This round's v_e from the front vehicle's speed already on the grid (``state`` is
        updated in place: the told value and a candidate with the time it was first seen)."""
        if state.v_e is None or front_mps == state.v_e:
            state.v_e, state.candidate = front_mps, None
        elif front_mps != state.candidate:
            state.candidate, state.since_s = front_mps, t_s
        elif t_s - state.since_s >= self.hold_s:
            state.v_e, state.candidate = front_mps, None
        state.held_rounds += int(state.v_e != front_mps)
        return state.v_e


@dataclass
class SpeedState:
    """The per-run state of ``OperatingSpeed`` (the controller owns one per road)."""

    v_e: float | None = None  # the told v_e [m/s] (None: no round yet)
    candidate: float | None = None  # a new front speed not yet held long enough [m/s]
    since_s: float = 0.0  # when the candidate was first seen [s]
    held_rounds: int = 0  # rounds whose front speed differed from the told v_e


def ve_spec_of_training(targs: Mapping[str, object]) -> VeSpec | None:
    """The v_e a policy was trained on, from its sidecar's ``training_args`` (the names of
    today's files, ``v_e*``, or of older ones, ``v_ref*``); None when not recorded or invalid."""

    def get(name: str) -> object:
        new = targs.get(name.replace("v_ref", "v_e"))
        return targs.get(name) if new is None else new

    def num(x: object) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)

    rng, step, one = get("v_ref_range"), get("v_ref_step"), get("v_ref")
    try:
        if isinstance(rng, list | tuple) and len(rng) == 2 and all(num(x) for x in rng):
            return VeSpec(float(rng[0]), float(rng[1]), float(step) if num(step) else 0.0)
        if num(one):
            return VeSpec(float(one))  # type: ignore[arg-type]
    except ValueError:
        return None
    return None
