"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def smart_help_cache(tmp_path_factory: pytest.TempPathFactory):
    """Point $SMART_HELP_CACHE at a fresh temporary directory for the whole test session."""
    path = tmp_path_factory.mktemp("smart_help_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SMART_HELP_CACHE", str(path))
        yield path


@pytest.fixture(scope="session", autouse=True)
def jax_compilation_cache():
    """JAX's persistent compilation cache, kept across test runs (compiles once per machine)."""
    from benchmark.jaxcache import enable_compilation_cache

    return enable_compilation_cache(Path("~/.cache/smart-help-bench/jax-tests").expanduser())
