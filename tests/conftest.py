"""Shared fixtures: compiled models are built once per session into the normal cache."""

from __future__ import annotations

import numpy as np
import pytest

import nlgshimmy


@pytest.fixture(scope="session")
def compiled():
    """name -> CompiledModel, built on first use."""
    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = nlgshimmy.load(name)
        return cache[name]

    return get


@pytest.fixture(scope="session")
def normal_forms(tmp_path_factory):
    """name -> CompiledModel of a normal form in ``normal_forms.BUILDERS``, built once."""
    cache: dict = {}

    def get(name: str):
        if name not in cache:
            from nlgshimmy.analysis.compiled import CompiledModel
            from nlgshimmy.codegen.build import ensure_built
            from normal_forms import BUILDERS

            root = tmp_path_factory.mktemp(f"nf_{name}")
            cache[name] = CompiledModel(ensure_built(BUILDERS[name](), root=root))
        return cache[name]

    return get


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run tests marked slow (long convergence and whole-map checks)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
