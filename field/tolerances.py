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

#: A visibility model's Lukacs certificate (``field.nonnegative``) must reconstruct its Legendre
#: coefficients to this, relative to ``max(1, |g|_inf)`` (rounding of the Gram products).
SOS_CERTIFICATE_RTOL = 1e-12

#: The non-negative least-squares fit (``field.nonnegative.fit_nonnegative``) is a log-barrier
#: method on the relative excess residual: its barrier weight starts at ``SOS_BARRIER_MU_START``
#: and shrinks by ``SOS_BARRIER_MU_FACTOR`` per stage down to ``SOS_BARRIER_MU_FINAL`` (the fit is
#: then within about ``(d + 1) * SOS_BARRIER_MU_FINAL`` of the best non-negative fit, relative to
#: ``|target|^2``). Measured on cone fits of degree 2..20 and quadratics: 45-68 Newton steps, the
#: residual within 1e-12 (relative) of a schedule twice as fine.
SOS_BARRIER_MU_START = 1e-3
SOS_BARRIER_MU_FINAL = 1e-15
SOS_BARRIER_MU_FACTOR = 0.05

#: A barrier stage ends when the Newton decrement falls to this.
SOS_NEWTON_DECREMENT_TOL = 1e-14

#: Cap on the Newton steps of one fit (all barrier stages together; a fit takes about 45-70).
SOS_MAX_NEWTON_STEPS = 400
