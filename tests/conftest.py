import pytest

from moldosc.config import load_preset


@pytest.fixture(scope="session")
def testbed():
    """The nucor-testbed preset (SPEC §2.3, γ_m calibrated)."""
    return load_preset("nucor-testbed")
