"""The lane of a d, a lane's centre and the lines between lanes (``envs.sim.lanes``): one
definition each, the same bits as the road's own queries, from Python and from kernels."""

from __future__ import annotations

import numpy as np

from envs.sim.lanes import lane_centre, lane_line, lane_lines, lane_of, on_lane_line


def test_lane_of_and_the_centre_agree_with_the_road(road):
    """On offsets across the road and beyond both edges, ``lane_of`` is ``Road.lane_of`` and
    ``lane_centre`` is ``Road.lane_center``, bit for bit."""
    width, lanes = float(road.lane_width), int(road.lanes)
    offsets = np.concatenate([np.linspace(-3.0, lanes * width + 3.0, 4001), width * np.arange(lanes + 1),
                              np.nextafter(width * np.arange(lanes + 1), -np.inf)])
    for d in offsets:
        assert lane_of(float(d), width, lanes) == road.lane_of(float(d)), d
    for k in range(lanes):
        assert np.float64(lane_centre(k, width)).tobytes() == np.float64(road.lane_center(k)).tobytes()
    assert np.array_equal(lane_centre(np.arange(lanes), width), road.lane_center(np.arange(lanes)))


def test_the_lines_lie_between_the_lanes(road):
    """The lines are the lanes' shared edges: ``lane_of`` changes across each, and
    ``on_lane_line`` holds within half a car's width of one and nowhere else."""
    width, lanes = float(road.lane_width), int(road.lanes)
    lines = lane_lines(width, lanes)
    assert lines.shape == (lanes - 1,)
    assert np.array_equal(lines, width * np.arange(1, lanes))
    for k, line in enumerate(lines, start=1):
        assert line == lane_line(k, width)
        assert lane_of(float(np.nextafter(line, -np.inf)), width, lanes) == k - 1
        assert lane_of(float(line), width, lanes) == k
        assert on_lane_line(float(line) + 0.9, 1.0, width, lanes)
        assert not on_lane_line(float(line) + 1.1, 1.0, width, lanes)
    assert not any(on_lane_line(float(lane_centre(k, width)), 1.0, width, lanes) for k in range(lanes))
