"""Fixtures shared by the test modules that run FMUs through the orchestrator's cache."""
import pytest


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One FMU cache per test module, never ~/.cache.  Shared within the module on purpose: identical FMU
    binaries are then mapped once in the process (see orchestrator.fmu_cache on pythonfmu's exit-time heap bug)."""
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def private_cache(shared_cache, monkeypatch):
    """BOOMSIM_CACHE points at the module's cache for the test (modules opt in with
    ``pytestmark = pytest.mark.usefixtures("private_cache")``)."""
    monkeypatch.setenv("BOOMSIM_CACHE", str(shared_cache))
    return shared_cache
