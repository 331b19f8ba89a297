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


@pytest.fixture
def runtime():
    """A started FakeRuntime (tests/fakes_runtime.py) at 100 Hz for the API and security tests; closed after the test.

    Test files that need a real Runtime define their own ``runtime`` fixture, which takes precedence."""
    from tests.fakes_runtime import FakeRuntime

    rt = FakeRuntime(rate_hz=100.0)
    rt.start()
    yield rt
    rt.close()
