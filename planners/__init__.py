"""The mathematics: obstacles and skewing functions, the skew-normal mixture, planners."""

from planners.occupancy import Circle, Ellipse, OccupancyMap, Polygon, Rectangle
from planners.snmm import SkewNormalMixture

__all__ = [
    "Circle",
    "Ellipse",
    "OccupancyMap",
    "Polygon",
    "Rectangle",
    "SkewNormalMixture",
]
