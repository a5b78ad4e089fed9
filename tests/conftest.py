"""Shared test fixtures: the shipped plant models and the ``slow`` marker."""
from __future__ import annotations

from pathlib import Path

import pytest

from fjedr.core.params import shipped_plant_models

DATA_DIR = Path(__file__).resolve().parent / "data"


SHIPPED_MODELS = shipped_plant_models()
"""Every ``models/*.toml`` with a ``[rigid]`` table (i.e. a plant, not a controller preset)."""


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long acceptance runs, deselect with -m 'not slow'")


def pytest_generate_tests(metafunc):
    # Any test taking ``model_name`` runs once per shipped plant model.
    if "model_name" in metafunc.fixturenames:
        metafunc.parametrize("model_name", SHIPPED_MODELS)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """tests/data/"""
    return DATA_DIR
