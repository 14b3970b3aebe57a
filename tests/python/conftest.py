"""Shared pytest setup: every test gets its own on-disk cache of equilibrium shapes; ``env``
is the environment of the CLI subprocesses of a test module (its own cache, no display)."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FIBERRS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment of a module's subprocesses: this one's, with a cache of the module's
    own and matplotlib's Agg backend."""
    e = dict(os.environ)
    e["FIBERRS_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    e["MPLBACKEND"] = "Agg"
    return e
