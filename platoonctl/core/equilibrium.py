"""The road at equilibrium under a calibrated model profile: each vehicle's front-to-front
spacing, as the SUMO controller measures it.  Pure numpy.

At equilibrium at v_e every vehicle keeps its current pattern's equilibrium front-to-front
spacing behind the vehicle ahead: the profile's ``spacings(v_e)`` (what SUMO's own laws settle
at; ``experiment validate`` (b) measures it).  The SUMO controller hands exactly this quantity
(``spacing_front_to_front``: front bumper to front bumper, 0 for the road's first vehicle) to
the policy's observation (the local mix) and to ``build_topology``'s range check, both from
the road as the previous round's topology left it.  The analytic side (training env,
evaluation, oracle, difference credit) builds the same array here, so that for the same road
state it sees what the controller sees:

* ``spacing_table(profile, v_e)``: (E, 6) the six patterns' spacings at each row's v_e;
* ``equilibrium_spacings(pattern, table)``: (E, N) the spacing of each vehicle's pattern;
* ``loose_patterns(types)`` / ``loose_spacings(types, table)``: the road before any platoon
  forms (the empty topology; a SUMO run starts so).  A topology decided in one shot (PS1, PS2,
  none, the oracle, the difference credit's "can it join at all") is range-checked on it.

Why the range check needs no joined spacings: the distance f -> e of a join is e's own spacing
plus those of the H vehicles between (A / H: the same in or out of a platoon).  A vehicle not
in a platoon is measured at its loose spacing; one in a platoon at its joined spacing, which no
calibrated profile makes longer than the loose one (``joined_not_longer``).  So round after
round, from the empty topology on, a C vehicle can join iff its loose distance is in range --
what SUMO's controller decides at each round's equilibrium, and a static per-vehicle fact (the
oracle's and the credit's premise).

The paper's analytic model keeps its own conventions (observation v_e T + s0 + L, range check
v_e x the joined headways: ``core.observation``, ``core.topology``) and never comes here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.types import (
    IS_CONNECTED,
    N_PATTERNS,
    NO_PATTERN,
    PATTERN_TABLE,
    VehicleType,
    check_types,
)

if TYPE_CHECKING:
    from platoonctl.core.profile import ModelProfile

#: (loose pattern, joined pattern) of a C follower behind an H or a C vehicle (PATTERN_TABLE)
_LOOSE_JOINED = tuple((int(PATTERN_TABLE[t, 0, c]), int(PATTERN_TABLE[t, 1, c]))
                      for t in (VehicleType.CAV, VehicleType.CHV) for c in (0, 1))


def spacing_table(profile: ModelProfile, v_e: ArrayLike) -> NDArray[np.float64]:
    """(E, 6) the profile's equilibrium front-to-front spacing of each pattern at each row's
    v_e [m] (``v_e`` (E,) or a scalar: (1, 6)); one profile look-up per distinct speed."""
    v = np.atleast_1d(np.asarray(v_e, dtype=np.float64)).reshape(-1)
    u, inv = np.unique(v, return_inverse=True)
    return np.stack([profile.spacings(float(x)) for x in u])[inv.reshape(-1)]


def equilibrium_spacings(pattern: ArrayLike, table: ArrayLike) -> NDArray[np.float64]:
    """(E, N) front-to-front spacing [m] of each vehicle behind the one ahead at equilibrium:
    ``table[row, pattern]``; 0 where there is no pattern (the road's first vehicle), as the
    controller's ``spacing_front_to_front``.  ``pattern`` (E, N) or (N,); ``table`` (E, 6),
    or (6,) / (1, 6) for every row."""
    p = np.asarray(pattern)
    squeeze = p.ndim == 1
    p = p[None, :] if squeeze else p
    tab = np.asarray(table, dtype=np.float64)
    tab = tab[None, :] if tab.ndim == 1 else tab
    if tab.shape[1:] != (N_PATTERNS,) or tab.shape[0] not in (1, p.shape[0]):
        raise ValueError(f"table: need (6,) or ({p.shape[0]}, 6) spacings, got {tab.shape}")
    rows = np.arange(p.shape[0])[:, None] if tab.shape[0] > 1 else 0
    out = np.where(p >= 0, tab[rows, np.maximum(p, 0)], 0.0)
    return out[0] if squeeze else out


def loose_patterns(types: ArrayLike) -> NDArray[np.int8]:
    """(E, N) the patterns of the topology without platoons (every C vehicle out: CA / CH
    behind a C vehicle, A / H behind an H one); NO_PATTERN for the first vehicle.  Equal to
    ``build_topology(types, zeros).pattern``."""
    arr = np.asarray(types)
    squeeze = arr.ndim == 1
    t = check_types(arr)
    out = np.full(t.shape, NO_PATTERN, dtype=np.int8)
    if t.shape[1] > 1:
        out[:, 1:] = PATTERN_TABLE[t[:, 1:], 0, IS_CONNECTED[t[:, :-1]].view(np.int8)]
    return out[0] if squeeze else out


def loose_spacings(types: ArrayLike, table: ArrayLike) -> NDArray[np.float64]:
    """(E, N) the road before any platoon forms, at equilibrium: what a one-shot topology's
    range check is measured on (see the module docstring)."""
    return equilibrium_spacings(loose_patterns(types), table)


def joined_not_longer(table: ArrayLike) -> bool:
    """Does no C follower's joined pattern have a longer spacing than its loose one (every row
    of an (E, 6) or (6,) table)?  What makes the range check a static fact of the road before
    any platoon forms (module docstring); true of every grid point of the built-in profiles."""
    tab = np.asarray(table, dtype=np.float64)
    tab = tab[None, :] if tab.ndim == 1 else tab
    return all(bool((tab[:, j] <= tab[:, o]).all()) for o, j in _LOOSE_JOINED)
