"""Named tolerances of the ``field`` package, in one place.

Every comparison against a tolerance in ``field/`` and in its tests uses one of these names.
"""

#: Largest ``|R^T R - I|`` entry (and ``|det R - 1|``) accepted for a rotation matrix.
ORTHONORMAL_TOL = 1e-6

#: Landmarks closer than this to the camera (m) add nothing: the bearing is undefined there.
MIN_LANDMARK_DISTANCE = 1e-6

#: A query position may lie this far (m) outside ``[lower, upper]`` and still count as inside
#: (absorbs rounding of positions computed on the boundary).
BOUNDS_TOL = 1e-9

#: Cholesky pivots at or below ``SINGULAR_PIVOT_RTOL * max(diag)`` mark a matrix as singular
#: (not positive definite): its ``logdet`` is ``-inf``.
SINGULAR_PIVOT_RTOL = 1e-12

#: Relative agreement of the field with the point-cloud sum at voxel centers (issue contract).
FIELD_VS_POINTCLOUD_RTOL = 1e-9

#: Relative tolerance of the Jacobi eigenvalue iteration (off-diagonal mass vs. the norm).
JACOBI_RTOL = 1e-15

#: Two landmarks closer than this (m) are the same landmark for ``remove_landmarks``.
LANDMARK_MATCH_TOL = 1e-9

#: Landmark normals must have a norm within this of 1.
NORMAL_TOL = 1e-6
