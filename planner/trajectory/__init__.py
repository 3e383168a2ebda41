"""Trajectory optimization on the field's gradients: a B-spline in x, y, z and yaw, optimized by
L-BFGS-B (``optimize``), its fused cost kernels, its memory budget, the field metric's gradients
along it (``metrics``) and the lattice max-min path with its upper bound (``maximin``).
"""

import field  # noqa: F401  (first: field sets up a writable numba cache before any kernel of this package)
