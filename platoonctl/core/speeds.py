"""The project's speed vocabulary: one name per meaning, one default in one place.  Pure.

Three speeds used to share the name ``v_ref``; they are different things:

* ``v_e`` — the analytic model's operating (equilibrium) speed [m/s]: capacity, G_h, the
  analytic spacings and the version-2 observation's speed input are evaluated at it (the
  paper's v_e, SPEC §6).  Training draws it from a ``VeSpec``: one speed or a range on a grid.
* ``v_recovery`` — the reference of a SUMO run's recovery criterion and of ``dev_max``
  [m/s]: by default the disturbance vehicle's measured speed just before its dip
  (``V_RECOVERY_NO_DISTURBANCE_MS`` in a run without a disturbance).
* ``v_measured`` — the measured mean speed of the vehicles on the road [m/s]: what the SUMO
  controller tells a version-2 policy as its v_e.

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
    v_e gives that v_e bit for bit (the SUMO controller tells a policy its measured mean speed
    so, what training told it).  Not clipped to a range: a speed beyond it stays beyond."""
    return float(np.round(lo + np.round((float(v) - lo) / step) * step, 6))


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
