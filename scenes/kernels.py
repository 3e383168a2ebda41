"""The scenes' kernel interface: what a numba kernel in another package may use from ``scenes``.

A kernel outside ``scenes`` (the trajectory optimizer's fused cost) imports from this module
only, never from the private :mod:`scenes._kernels` (``tests/test_architecture.py`` refuses
such imports). All are ``cache=True`` numba functions without validation (callers validate):

- :func:`distance_at`: trilinear value and gradient of a distance field's node grid at one
  point (``scenes.distance.DistanceField``'s ``values``, ``lower``, ``pitch``), inlined into
  the caller;
- :func:`trilinear_distance`: the same at ``N`` points;
- :func:`points_vs_boxes`: points against solid boxes (inside test, distance to the nearest).

Calls between cached kernels of different packages are safe under the cache policy of
:mod:`field._numba_cache` (set up by ``import field``, which ``import scenes`` does first).
"""

from __future__ import annotations

from ._kernels import distance_at, points_vs_boxes, trilinear_distance

__all__ = ["distance_at", "trilinear_distance", "points_vs_boxes"]
