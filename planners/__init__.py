"""The mathematics: obstacles and skewing functions, the skew-normal mixture, planners."""

from planners.apf import APFSettings, plan_gmm_apf, plan_snmm_apf
from planners.displacement import plan_displacement_interpolation
from planners.obstacles import Circle, Ellipse, Polygon, Rectangle
from planners.occupancy import OccupancyMap
from planners.planned_mixture import PlannedMixture
from planners.registry import PLANNERS, get_planner
from planners.snmm import SkewNormalMixture
from planners.trajectory import DensityTrajectory

__all__ = [
    "PLANNERS",
    "APFSettings",
    "Circle",
    "DensityTrajectory",
    "Ellipse",
    "OccupancyMap",
    "PlannedMixture",
    "Polygon",
    "Rectangle",
    "SkewNormalMixture",
    "get_planner",
    "plan_displacement_interpolation",
    "plan_gmm_apf",
    "plan_snmm_apf",
]
