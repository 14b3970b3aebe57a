"""Shared pytest setup: every test gets its own on-disk cache of equilibrium shapes."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FIBERRS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))
