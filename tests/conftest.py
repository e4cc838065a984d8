"""Shared pytest configuration: hypothesis profiles.

Select one with ``HYPOTHESIS_PROFILE``: ``ci`` (default, bounded examples, a couple of minutes in
total on 2 cores), ``dev`` (a few times more) or ``long`` (thorough local runs).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, Phase, settings

_common = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow],
           "print_blob": True}
# CI: reproducible examples, no shrinking (a failure is reported as found, quickly)
settings.register_profile("ci", max_examples=25, derandomize=True,
                          phases=(Phase.explicit, Phase.reuse, Phase.generate), **_common)
settings.register_profile("dev", max_examples=50, **_common)
settings.register_profile("long", max_examples=500, **_common)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
