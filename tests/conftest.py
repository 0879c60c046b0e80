"""Shared fixtures: the default road is built once per test session (it takes about a second).

It is the envs' own (``load_road``'s cached one): a second instance of the same road would
become the one that unpickled copies share, whichever of the two was built first."""

import pytest

from envs.sim.road import Road, load_road


@pytest.fixture(scope="session")
def road() -> Road:
    return load_road("default")
