"""The pure core: numpy only, no SUMO, no torch.  Called by the SUMO controller and by training."""

import importlib
import importlib.util

#: exported name -> its module: imported on first use (PEP 562), so that importing one core
#: module (``platoonctl.core.faults``) does not import them all (analytic_metrics is not on
#: the ``platoonctl run`` path)
_EXPORTS = {
    **dict.fromkeys(("MetricConfig", "RewardConfig", "RewardTerms", "SequenceMetrics",
                     "reward_terms", "sequence_metrics"), "analytic_metrics"),
    "ModelParams": "models",
    **dict.fromkeys(("OBS_DIM", "OBS_VERSION", "build_observations", "observe"),
                    "observation"),
    **dict.fromkeys(("Penetration", "sample_types"), "sampling"),
    **dict.fromkeys(("Bridging", "Scheme", "Topology", "TopologyConfig", "build_topology"),
                    "topology"),
    **dict.fromkeys(("Pattern", "VehicleType", "format_types", "parse_types"), "types"),
}

__all__ = [
    "OBS_DIM",
    "OBS_VERSION",
    "Bridging",
    "MetricConfig",
    "ModelParams",
    "Pattern",
    "Penetration",
    "RewardConfig",
    "RewardTerms",
    "Scheme",
    "SequenceMetrics",
    "Topology",
    "TopologyConfig",
    "VehicleType",
    "build_observations",
    "build_topology",
    "format_types",
    "observe",
    "parse_types",
    "reward_terms",
    "sample_types",
    "sequence_metrics",
]


def __getattr__(name: str) -> object:
    mod = _EXPORTS.get(name)
    if mod is None:
        if importlib.util.find_spec(f"{__name__}.{name}") is None:  # else: a submodule
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        return importlib.import_module(f"{__name__}.{name}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
