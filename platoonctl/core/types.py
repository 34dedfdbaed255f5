"""Vehicle types and headway patterns (SPEC §2, §4) as data.

Everything here is a small integer code so the rest of the core can work on int8 arrays
(struct of arrays, one row per vehicle, front to back).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numpy.typing import NDArray


class VehicleType(IntEnum):
    """The four mixed-traffic classes. C = {CAV, CHV} are connected, H = {AV, HV} are not."""

    CAV = 0  # connected, automated: CACC in cooperative patterns, ACC when demoted
    CHV = 1  # connected, human-driven: IDM
    AV = 2  # automated, not connected: ACC
    HV = 3  # human-driven, not connected: IDM


class Pattern(IntEnum):
    """The six car-following (headway) patterns of the paper's Appendix A, tightest first."""

    PA = 0  # CAV inside the platoon of its leader (CACC, 0.6 s)
    PH = 1  # CHV inside the platoon of its leader (IDM, 0.8 s)
    CA = 2  # CAV behind a C vehicle of another platoon (CACC, 1.0 s)
    CH = 3  # CHV behind a C vehicle of another platoon (IDM, 1.2 s)
    A = 4  # AV always; CAV behind an H outside its platoon (ACC, 1.4 s)
    H = 5  # HV always; CHV behind an H outside its platoon (IDM, 1.8 s)


class Model(IntEnum):
    """Car-following model families (SPEC §5)."""

    IDM = 0
    ACC = 1
    CACC = 2


#: no pattern: the first vehicle of the road (driven by the scenario)
NO_PATTERN: int = -1

N_TYPES = 4
N_PATTERNS = 6

TYPE_NAMES: tuple[str, ...] = tuple(t.name for t in VehicleType)
PATTERN_NAMES: tuple[str, ...] = tuple(p.name for p in Pattern)

#: is the type connected (V2V)?  index: VehicleType
IS_CONNECTED: NDArray[np.bool_] = np.array([True, True, False, False])
#: is the type automated?
IS_AUTOMATED: NDArray[np.bool_] = np.array([True, False, True, False])

#: time headway T of each pattern [s] (SPEC §4)
PATTERN_HEADWAY_S: NDArray[np.float64] = np.array([0.6, 0.8, 1.0, 1.2, 1.4, 1.8])
#: model family of each pattern
PATTERN_MODEL: NDArray[np.int8] = np.array(
    [Model.CACC, Model.IDM, Model.CACC, Model.IDM, Model.ACC, Model.IDM], dtype=np.int8
)

# The paper's 32 car-following configurations reduce to 6 patterns.  What decides is the
# follower's type, whether it shares a platoon with its leader, and whether the leader is
# connected.  Index: [follower type, same platoon (0/1), leader connected (0/1)].
# (An H follower has one pattern whatever the context; an H leader is never "same platoon"
# with a C follower outside a platoon, and inside one the follower is cooperative.)
PATTERN_TABLE: NDArray[np.int8] = np.empty((N_TYPES, 2, 2), dtype=np.int8)
PATTERN_TABLE[VehicleType.CAV] = [[Pattern.A, Pattern.CA], [Pattern.PA, Pattern.PA]]
PATTERN_TABLE[VehicleType.CHV] = [[Pattern.H, Pattern.CH], [Pattern.PH, Pattern.PH]]
PATTERN_TABLE[VehicleType.AV] = Pattern.A
PATTERN_TABLE[VehicleType.HV] = Pattern.H


def parse_types(text: str | list[str]) -> NDArray[np.int8]:
    """``"CAV HV CHV"`` (front to back) -> int8 codes.  Raises ValueError on unknown names."""
    names = text.split() if isinstance(text, str) else list(text)
    out = np.empty(len(names), dtype=np.int8)
    for i, name in enumerate(names):
        try:
            out[i] = VehicleType[name.upper()]
        except KeyError:
            raise ValueError(
                f"types: unknown vehicle type {name!r} (expected one of {', '.join(TYPE_NAMES)})"
            ) from None
    return out


def format_types(types: NDArray[np.integer]) -> str:
    return " ".join(TYPE_NAMES[int(t)] for t in types)


def check_types(types: NDArray[np.integer], name: str = "types") -> NDArray[np.int8]:
    """Validate an E×N (or N) array of type codes; returns it as int8 (2-D)."""
    arr = np.asarray(types)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected shape (E, N) or (N,), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: expected integer type codes, got dtype {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() >= N_TYPES):
        raise ValueError(f"{name}: unknown vehicle type code (valid 0..{N_TYPES - 1})")
    return arr.astype(np.int8, copy=False)
