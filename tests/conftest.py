"""Fixtures shared by the test modules that run FMUs through the orchestrator's cache."""
import json
import os
import shutil
import subprocess
import sys
import tempfile

import pytest


def pytest_configure(config):
    """One compiled-kernel cache for the whole session, inherited by CLI subprocesses: the FMU caches are per
    module, and without this every module (and every `boomsim` child) would compile the numba kernels again
    (7-30 s each on 2 cores). A BOOMSIM_JIT_CACHE set by the caller is kept.  Set here, before collection, not in
    a fixture: a test module that loads the kernels at import (test_saddle_solvers' ``KN``) would otherwise compile
    them into the user's ~/.cache, and the process would hold kernels from another folder than the session's."""
    if "BOOMSIM_JIT_CACHE" not in os.environ:
        config._boomsim_jit_cache = tempfile.mkdtemp(prefix="boomsim-jit-")
        os.environ["BOOMSIM_JIT_CACHE"] = config._boomsim_jit_cache


def pytest_unconfigure(config):
    made = getattr(config, "_boomsim_jit_cache", None)
    if made is not None:
        os.environ.pop("BOOMSIM_JIT_CACHE", None)
        shutil.rmtree(made, ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def shared_jit_cache():
    """The session's compiled-kernel cache (``pytest_configure``)."""
    yield os.environ["BOOMSIM_JIT_CACHE"]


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


def _run_python(script, env, cwd=None, timeout=900):
    """``script`` in a fresh interpreter (``python -c``) with ``env``; asserts that it exited 0 (its stderr as the
    message) and returns the JSON object its last line of stdout holds."""
    done = subprocess.run([sys.executable, "-c", script], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def run_python():
    """``run_python(script, env, cwd=None, timeout=900)``: a script in a fresh interpreter, its last stdout line as
    JSON (for what only a new process shows: numba made unimportable, a first compile into an empty cache)."""
    return _run_python
