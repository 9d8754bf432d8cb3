"""Shared fixtures. Real GDXray data is read from $EPIRAY_GDXRAY (never copied here)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

GDXRAY_ENV = "EPIRAY_GDXRAY"


def gdxray_root() -> Path | None:
    """The folder holding GDXray series (e.g. ``.../gdxray`` with ``C0001/`` inside), or None."""
    root = os.environ.get(GDXRAY_ENV)
    return Path(root) if root else None


@pytest.fixture(scope="session")
def c0001_path() -> Path:
    """Path of the real C0001 series; skips the test when it is not available."""
    root = gdxray_root()
    if root is None:
        pytest.skip(f"real GDXray data not available: set {GDXRAY_ENV} to the folder "
                    "that holds C0001/ (licence: research and education use only)")
    path = root / "C0001"
    if not (path / "HyperbolicModel.txt").is_file():
        pytest.skip(f"{path} is not a GDXray C0001 folder ({GDXRAY_ENV}={root})")
    return path


@pytest.fixture(scope="session")
def c0001(c0001_path):
    """The real C0001 series, loaded (skips when absent)."""
    from epiray import load_gdxray

    return load_gdxray(c0001_path)
