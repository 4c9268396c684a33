import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MOULDS = ROOT / "moulds"


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    from taichi_cast import runtime
    runtime.init("cpu")
    yield


def pytest_configure(config):
    os.environ.setdefault("TI_LOG_LEVEL", "warn")


@pytest.fixture
def killed_run_env(request, tmp_path_factory):
    """The environment for a child run that a test kills: its own Taichi kernel cache, kept
    between test sessions in pytest's cache folder, so that a lock a killed process leaves in the
    cache never reaches the cache the user's own runs read."""
    cache = getattr(request.config, "cache", None)
    folder = (cache.mkdir("ticache_for_killed_runs") if cache is not None
              else tmp_path_factory.mktemp("ticache_for_killed_runs"))
    return {**os.environ, "TI_OFFLINE_CACHE_FILE_PATH": str(folder)}
