"""The pure core: numpy only, no SUMO, no torch.  Called by the SUMO controller and by training."""

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    RewardTerms,
    SequenceMetrics,
    reward_terms,
    sequence_metrics,
)
from platoonctl.core.models import ModelParams
from platoonctl.core.observation import OBS_DIM, OBS_VERSION, build_observations, observe
from platoonctl.core.sampling import Penetration, sample_types
from platoonctl.core.topology import Bridging, Scheme, Topology, TopologyConfig, build_topology
from platoonctl.core.types import Pattern, VehicleType, format_types, parse_types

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
