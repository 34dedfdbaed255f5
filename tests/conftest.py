"""Shared pytest set-up: the hypothesis profiles.

"ci" (default): derandomized, so every run checks the same examples, and modest in size so
the pure-core suite stays fast.  "dev": random and larger, for hunting bugs locally:
HYPOTHESIS_PROFILE=dev python -m pytest tests/core
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=60,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=1000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
