"""Fixtures shared by several test files."""
import pytest


@pytest.fixture(scope="session")
def reach():
    """The racket contact point's reach region, sampled from the simulator's G1 kinematics (as the console builds it)."""
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
    from pipeline.core import racket_reach_region

    backend = SimBackend(SimBackendConfig(perception="truth"))
    region = racket_reach_region(backend.kinematics)
    backend.close()
    return region
