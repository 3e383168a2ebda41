"""Fisher information fields for perception-aware planning (pure numpy / numba).

Public API::

    from field import (QuadraticVisibility, HarmonicVisibility, ConeVisibility, PinholeCamera,
                       InformationField, PointCloudInformation, METRICS,
                       field_gradient, best_view, best_yaw,
                       build_tiled, open_tiled, TiledField)  # tiled: the scale extra (dask, zarr)
"""

from . import _numba_cache  # noqa: F401  (first: numba's cache folder must be writable before kernels load)
from .bestview import BestView, best_view, best_yaw
from .field import INTERPOLATIONS, KERNELS, OUTSIDE_POLICIES, InformationField
from .gradients import Gradient, field_gradient, gradient_evaluator
from .harmonic import HarmonicVisibility
from .metrics import (
    DEFAULT_PERTURBATION,
    METRICS,
    PERTURBATIONS,
    SCALAR_KERNELS,
    get_metric,
    global_to_centred,
    metric_of_matrices,
)
from .pointcloud import PointCloudInformation
from .tiled import TiledField, TiledFieldError, build_tiled, open_tiled  # dask/zarr imported only when used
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
    "SCALAR_KERNELS",
    "PERTURBATIONS",
    "DEFAULT_PERTURBATION",
    "global_to_centred",
    "INTERPOLATIONS",
    "OUTSIDE_POLICIES",
    "get_metric",
    "metric_of_matrices",
    "field_gradient",
    "gradient_evaluator",
    "Gradient",
    "best_view",
    "best_yaw",
    "BestView",
    "TiledField",
    "TiledFieldError",
    "build_tiled",
    "open_tiled",
]
