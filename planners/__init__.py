"""The mathematics: obstacles and skewing functions, the skew-normal mixture, planners."""

from planners.occupancy import Circle, Ellipse, OccupancyMap, Polygon, Rectangle

__all__ = [
    "Circle",
    "Ellipse",
    "OccupancyMap",
    "Polygon",
    "Rectangle",
]
