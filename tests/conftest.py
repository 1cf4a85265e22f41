import os

import pytest
from hypothesis import HealthCheck, settings

from moldosc.config import load_preset

# The default run tries a fixed number of generated inputs, the same each run (derandomized, no example
# database: a CI failure reproduces locally); `--hypothesis-profile fuzz` runs the long search.
settings.register_profile("default", max_examples=60, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", max_examples=5000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("MOLDOSC_HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def testbed():
    """The nucor-testbed preset (SPEC §2.3, γ_m calibrated)."""
    return load_preset("nucor-testbed")


@pytest.fixture(scope="session")
def testbed_case(testbed):
    """The SPEC §1 testbed case, with and without the filter (default duration)."""
    from moldosc.case import run_filter_case

    return run_filter_case(testbed)
