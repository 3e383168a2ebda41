"""Fisher information fields for perception-aware planning (pure numpy / numba).

Public API::

    from field import (QuadraticVisibility, HarmonicVisibility, ConeVisibility, PinholeCamera,
                       InformationField, PointCloudInformation, METRICS)
"""

from .field import INTERPOLATIONS, KERNELS, OUTSIDE_POLICIES, InformationField
from .harmonic import HarmonicVisibility
from .metrics import METRICS, get_metric, metric_of_matrices
from .pointcloud import PointCloudInformation
from .visibility import ConeVisibility, PinholeCamera, QuadraticVisibility

__all__ = [
    "QuadraticVisibility",
    "HarmonicVisibility",
    "ConeVisibility",
    "PinholeCamera",
    "InformationField",
    "PointCloudInformation",
    "METRICS",
    "KERNELS",
    "INTERPOLATIONS",
    "OUTSIDE_POLICIES",
    "get_metric",
    "metric_of_matrices",
]
