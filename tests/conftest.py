"""Shared test fixtures: the shipped plant models and the ``slow`` marker."""
from __future__ import annotations

import gc
from pathlib import Path

import pytest

from fjedr.core.params import shipped_plant_models

DATA_DIR = Path(__file__).resolve().parent / "data"


SHIPPED_MODELS = shipped_plant_models()
"""Every ``models/*.toml`` with a ``[rigid]`` table (i.e. a plant, not a controller preset)."""


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long acceptance runs, deselect with -m 'not slow'")
    # KNOWN DEFECT, worked around here only: this process instantiates hundreds of pythonfmu 0.7.0 FMUs, whose
    # binary mis-counts references (fjedr.fmi.slave.guard_pythonfmu compensates the one that is understood).  In
    # about one full run in three the cyclic garbage collector then met a freed object and the process died with
    # SIGSEGV ("Garbage-collecting", in a pythonfmu get_real).  Reference counting still frees everything else.
    gc.disable()


def pytest_generate_tests(metafunc):
    # Any test taking ``model_name`` runs once per shipped plant model.
    if "model_name" in metafunc.fixturenames:
        metafunc.parametrize("model_name", SHIPPED_MODELS)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """tests/data/"""
    return DATA_DIR
