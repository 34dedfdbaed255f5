"""The simulated measures: per-sample metrics of a simulated traffic state (numpy only, no
SUMO): SPEC §8.3-8.4.  The analytic model's capacity, G_h and reward are in
``platoonctl.core.analytic_metrics``.

- :mod:`platoonctl.metrics.vtmicro`: VT-Micro fuel / CO2 / NOx / HC / CO rates per vehicle.
- :mod:`platoonctl.metrics.safety`: TTCI, speed SD and the per-sample aggregate dict.
"""

from platoonctl.metrics.safety import sample_metrics, speed_sd, ttci
from platoonctl.metrics.vtmicro import (
    Envelope,
    VTMicroModel,
    clamp_to_envelope,
    default_model,
    load_vtmicro,
    vtmicro_rates,
)

__all__ = [
    "Envelope",
    "VTMicroModel",
    "clamp_to_envelope",
    "default_model",
    "load_vtmicro",
    "sample_metrics",
    "speed_sd",
    "ttci",
    "vtmicro_rates",
]
