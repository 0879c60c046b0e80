"""Shared fixtures: the default road is built once per test session (it takes about a second)."""

import pytest

from envs.sim.road import Road


@pytest.fixture(scope="session")
def road() -> Road:
    return Road.default()
