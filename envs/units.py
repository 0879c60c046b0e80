"""Units: SI inside the project, mph only at the edges (config keys named ``*_mph``, printed tables)."""

MPH = 0.44704
"""m/s per mile per hour (exact: 1609.344 m / 3600 s)."""


def mph_to_ms(mph: float) -> float:
    """Miles per hour to metres per second."""
    return mph * MPH


def ms_to_mph(speed: float) -> float:
    """Metres per second to miles per hour."""
    return speed / MPH
