"""Shared fixtures and Hypothesis profiles.

Profiles are chosen by the ``HYPOTHESIS_PROFILE`` environment variable: ``ci`` (default;
derandomized, no deadline) or ``thorough`` (many more examples, for runs on demand).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "thorough",
    deadline=None,
    max_examples=1000,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
