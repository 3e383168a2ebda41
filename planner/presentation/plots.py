"""Pictures of the information field: the top view of the best view direction (paper Fig. 3).

:func:`plot_field_top_view` draws one horizontal layer of voxel centers: per cell an arrow
along the horizontal component of the best view direction there (:func:`field.best_view`,
or :func:`field.best_yaw` for a body-fixed camera on a level body), coloured by the metric at
that best view. An arrow's length is the horizontal share of the unit optical axis, so a
short arrow means "look up / down". :func:`save_field_top_view` writes it as a PNG (atomic).
"""

from __future__ import annotations

import io

import numpy as np

from field.atomic import atomic_write as atomic_write_bytes
from field.metrics import SCALAR_KERNELS

__all__ = ["plot_field_top_view", "save_field_top_view", "field_top_view_png", "layer_index", "VIEW_KINDS"]

#: What an arrow shows: the best optical axis (free camera) or the best yaw (level body).
VIEW_KINDS = ("best_view", "best_yaw")
#: A cell whose metric at the best view is at most this fraction of the layer's largest
#: magnitude counts as "no information" (drawn as a grey dot, no arrow).
NO_INFORMATION_RTOL = 1e-6


def layer_index(field, z=None):
    """Index of the voxel layer whose centre is nearest to height ``z`` (m); the middle layer
    for ``z=None``. Raises ``ValueError`` for a ``z`` outside the field."""
    nz = int(field.shape[2])
    if z is None:
        return nz // 2
    z = float(z)
    lo, hi = float(field.lower[2]), float(field.upper[2])
    if not (np.isfinite(z) and lo <= z <= hi):
        raise ValueError(f"z: {z!r} m is outside the field's height range [{lo:g}, {hi:g}] m")
    return int(np.clip(np.floor((z - lo) / field.voxel_size), 0, nz - 1))


def _layer(field, k, stride):
    vs = field.voxel_size
    xs = field.lower[0] + (np.arange(field.shape[0]) + 0.5) * vs
    ys = field.lower[1] + (np.arange(field.shape[1]) + 0.5) * vs
    xs, ys = xs[::stride], ys[::stride]
    zc = field.lower[2] + (k + 0.5) * vs
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, zc)])
    return X, Y, P, zc


def _draw_scene(ax, triangles, lower, upper, z):
    """Footprints of the scene: vertical faces that span height ``z`` as lines, horizontal
    faces (tops of solids) below the ceiling as grey patches; floor and ceiling are dropped."""
    from matplotlib.collections import LineCollection, PolyCollection

    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if not len(tri):
        return
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    horiz = np.abs(n[:, 2]) > 0.9 * np.linalg.norm(n, axis=1)
    zmean = tri[:, :, 2].mean(axis=1)
    span = float(upper[2] - lower[2])
    floor_ceiling = horiz & ((zmean <= lower[2] + 0.05 * span) | (zmean >= upper[2] - 0.05 * span))
    tops = tri[horiz & ~floor_ceiling]
    # a top at or below the layer is a solid the layer cuts through or lies above
    if len(tops):
        ax.add_collection(PolyCollection(tops[:, :, :2], facecolors="0.55", edgecolors="none", alpha=0.55,
                                         zorder=1))
    vert = tri[~horiz]
    if len(vert):
        spans = (vert[:, :, 2].min(axis=1) <= z + 1e-9) & (vert[:, :, 2].max(axis=1) >= z - 1e-9)
        vert = vert[spans]
    if len(vert):
        seg = np.concatenate([vert[:, [0, 1], :2], vert[:, [1, 2], :2], vert[:, [2, 0], :2]], axis=0)
        # vertical faces project to lines: drop the zero-length edges
        keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > 1e-9
        ax.add_collection(LineCollection(seg[keep], colors="0.15", linewidths=1.6, zorder=2))


def plot_field_top_view(field, metric=None, z=None, ax=None, stride=1, landmarks=None, triangles=None,
                        kind="best_view", R_body_cam=None, start=None, goal=None, cmap="viridis", log_scale="auto",
                        interpolation="trilinear", title=None):  # fmt: skip
    """Top view of the best view direction of ``field`` in one horizontal voxel layer.

    Parameters
    ----------
    field : field.InformationField
    metric : str or None
        A name in ``field.METRICS`` the field answers (None: the field's own metric).
    z : float or None, m
        Height; the voxel layer whose centre is nearest (the values are exact at voxel centres).
        None: the middle layer.
    ax : matplotlib Axes or None (a new figure)
    stride : int >= 1
        Draw every ``stride``-th cell along x and y.
    landmarks : (M, 3) or None
        Drawn as small dots.
    triangles : (T, 3, 3) or None
        The scene mesh (world frame): walls are drawn where they cross the layer, solid tops
        as grey patches.
    kind : {"best_view", "best_yaw"}
        ``best_view``: the best optical axis (a freely rotating camera); ``best_yaw``: the
        optical axis at the best yaw of a level body with mounting ``R_body_cam``.
    R_body_cam : (3, 3) or None
        Camera mounting for ``kind="best_yaw"`` (default: forward).
    start, goal : (3,) or None
        Marked when given.
    cmap : str
    log_scale : bool or "auto"
        Colour by ``log10`` of the metric. ``auto``: when the informed cells span more than
        a factor 100. Cells with no information (metric <= ``NO_INFORMATION_RTOL`` times the
        layer's largest) are grey dots either way.
    interpolation : {"trilinear", "nearest"}
    title : str or None

    Returns
    -------
    dict with ``ax``, ``z`` (the layer height, m), ``positions (N, 3)``, ``axes (N, 3)``,
    ``value (N,)`` (the metric at the best view of each drawn cell).
    """
    import matplotlib

    from field import best_view, best_yaw
    from field.rotations import CAMERA_FORWARD_MOUNT, yaw_to_matrix

    if kind not in VIEW_KINDS:
        raise ValueError(f"kind: must be one of {VIEW_KINDS}, got {kind!r}")
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride: must be an integer >= 1, got {stride!r}")
    k = layer_index(field, z)
    X, Y, P, zc = _layer(field, k, int(stride))
    if kind == "best_view":
        bv = best_view(field, P, metric=metric, interpolation=interpolation)
        axes, value = np.asarray(bv.optical_axis), np.asarray(bv.value)
    else:
        M = CAMERA_FORWARD_MOUNT if R_body_cam is None else np.asarray(R_body_cam, dtype=np.float64)
        yaw, value = best_yaw(field, P, metric=metric, R_body_cam=M, interpolation=interpolation, return_value=True)
        axes = yaw_to_matrix(np.asarray(yaw), M)[:, :, 2]
    if ax is None:
        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure

        ext = np.asarray(field.upper) - np.asarray(field.lower)
        aspect = float(ext[1] / ext[0]) if ext[0] > 0 else 1.0
        fig = Figure(figsize=(8.5, max(3.0, min(11.0, 7.0 * aspect + 1.2))), dpi=110)
        ax = fig.add_subplot(1, 1, 1)
    fig = ax.figure
    lo, hi = np.asarray(field.lower, dtype=np.float64), np.asarray(field.upper, dtype=np.float64)
    vs = float(field.voxel_size) * int(stride)

    value = np.asarray(value, dtype=np.float64)
    finite_v = value[np.isfinite(value)]
    vmax_abs = float(np.max(np.abs(finite_v))) if finite_v.size else 0.0
    # "no information": not finite, or <= 0 (the quadratic visibility is slightly negative behind
    # the camera, so a cell that sees nothing can come out at -1e-7 of the field's maximum)
    informed = np.isfinite(value) & (value > NO_INFORMATION_RTOL * vmax_abs)
    if log_scale == "auto":
        pos = value[informed]
        log_scale = bool(pos.size and pos.max() > 100.0 * pos.min())
    c = value.copy()
    metric = metric or SCALAR_KERNELS.get(field.kernel, "trace")  # the name drawn in the labels
    label = f"{metric} at the {'best view' if kind == 'best_view' else 'best yaw'}"
    if log_scale:
        c = np.where(informed, np.log10(np.where(informed, value, 1.0)), np.nan)
        label = "log10 " + label
    c[~informed] = np.nan
    from matplotlib import colors as mcolors
    from matplotlib.lines import Line2D

    vmin = float(np.nanmin(c)) if informed.any() else 0.0
    vmax = float(np.nanmax(c)) if informed.any() else 1.0
    if vmax <= vmin:
        vmax = vmin + 1.0
    norm = mcolors.Normalize(vmin=vmin, vmax=vmax)
    # cell shading (faint) + arrows in the same colours
    C = c.reshape(X.shape)
    edges_x = np.append(X[:, 0] - 0.5 * vs, X[-1, 0] + 0.5 * vs)
    edges_y = np.append(Y[0, :] - 0.5 * vs, Y[0, -1] + 0.5 * vs)
    ax.pcolormesh(edges_x, edges_y, np.ma.masked_invalid(C).T, cmap=cmap, norm=norm, alpha=0.3,
                  shading="flat", zorder=0, rasterized=True)
    handles = []
    if triangles is not None:
        _draw_scene(ax, triangles, lo, hi, zc)
        handles.append(Line2D([], [], color="0.15", lw=1.6, label="walls at this height"))
    if landmarks is not None and len(landmarks):
        lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 3)
        ax.scatter(lm[:, 0], lm[:, 1], s=1.2, c="tab:red", alpha=0.5, linewidths=0, zorder=3, rasterized=True)
        handles.append(Line2D([], [], ls="", marker=".", color="tab:red", ms=4, label="landmarks (all heights)"))
    h = axes[:, :2]
    ok = informed & np.all(np.isfinite(h), axis=1)
    q = ax.quiver(P[ok, 0], P[ok, 1], h[ok, 0], h[ok, 1], c[ok], cmap=cmap, norm=norm, angles="xy",
                  scale_units="xy", scale=1.0 / (0.8 * vs), width=0.0032, headwidth=3.5, headlength=4.0,
                  headaxislength=3.5, pivot="middle", zorder=4)
    if (~informed).any():
        ax.plot(P[~informed, 0], P[~informed, 1], ls="", marker=".", color="0.55", ms=3, zorder=4)
        handles.append(Line2D([], [], ls="", marker=".", color="0.55", ms=4, label="no information"))
    if start is not None:
        ax.plot(*np.asarray(start, dtype=np.float64)[:2], "o", color="limegreen", mec="k", ms=7, zorder=5)
        handles.append(Line2D([], [], ls="", marker="o", color="limegreen", mec="k", ms=7, label="start"))
    if goal is not None:
        ax.plot(*np.asarray(goal, dtype=np.float64)[:2], "*", color="gold", mec="k", ms=11, zorder=5)
        handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="k", ms=11, label="goal"))
    ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], "k--", lw=0.8)
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.colorbar(q, ax=ax, label=label, shrink=0.85)
    what = "best view direction" if kind == "best_view" else "view direction at the best yaw"
    sub = f"arrow: horizontal part of the optical axis; colour: {metric} there"
    ax.set_title(title or f"{what} at z = {zc:.2f} m\n{sub}", fontsize=10)
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=len(handles), fontsize=7,
                  frameon=False)
    return {"ax": ax, "z": zc, "positions": P, "axes": axes, "value": np.asarray(value, dtype=np.float64)}


def field_top_view_png(field, dpi=110, **kwargs):
    """PNG bytes of :func:`plot_field_top_view` (same keyword arguments, no ``ax``)."""
    if "ax" in kwargs:
        raise ValueError("field_top_view_png: draws its own figure; do not pass ax")
    out = plot_field_top_view(field, **kwargs)
    fig = out["ax"].figure
    fig.set_dpi(dpi)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight", dpi=dpi)
    return buf.getvalue()


def save_field_top_view(field, path, dpi=110, **kwargs):
    """Write :func:`plot_field_top_view` as a PNG to ``path`` (temporary file + rename).

    Returns the path (:class:`pathlib.Path`).
    """
    from pathlib import Path

    path = Path(path)
    data = field_top_view_png(field, dpi=dpi, **kwargs)  # errors before anything is created
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)
    return path
