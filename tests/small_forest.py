"""A small three-tree layout shared by the planner tests: fast to plan on, trees in the way."""

from planners import Circle, OccupancyMap, SkewNormalMixture

OCC = OccupancyMap(
    [Circle((6.0, 2.5), 0.6), Circle((6.0, 5.5), 0.6), Circle((7.5, 4.0), 0.5)],
    bounds=((0.0, 0.0), (12.0, 8.0)),
)
START = SkewNormalMixture.from_parameters(
    [0.5, 0.5],
    [[2.0, 2.5], [2.0, 5.5]],
    [[[0.3, 0.05], [0.05, 0.4]], [[0.4, 0.0], [0.0, 0.3]]],
    occupancy=OCC,
    resolution=0.2,
)
GOAL = SkewNormalMixture.from_parameters(
    [1.0], [[10.0, 4.0]], [[[0.3, 0.0], [0.0, 0.5]]], occupancy=OCC, resolution=0.2
)
