"""A run's figures: stiffness maps on a region of interest and the registration
view (matplotlib, no display). The product writes them (``palpate run``,
``replay``, ``sweep``); ``analysis/`` uses them too."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from systems.estimation.constants import MM


def grid_image(grid, values):
    """A regular grid's values as an image (NaN outside the region).

    Args:
        grid: (m, 2) points of a regular grid clipped to a region, m.
        values: (m,) values at the points.

    Returns:
        (image (ny, nx), extent [x0, x1, y0, y1] in mm) for ``imshow``.
    """
    grid = np.asarray(grid, dtype=float)
    xs = np.unique(np.round(grid[:, 0], 9))
    ys = np.unique(np.round(grid[:, 1], 9))
    ix = np.searchsorted(xs, np.round(grid[:, 0], 9))
    iy = np.searchsorted(ys, np.round(grid[:, 1], 9))
    image = np.full((len(ys), len(xs)), np.nan)
    image[iy, ix] = values
    dx = (xs[1] - xs[0]) if len(xs) > 1 else 1e-3
    dy = (ys[1] - ys[0]) if len(ys) > 1 else 1e-3
    extent = [
        (xs[0] - dx / 2) / MM,
        (xs[-1] + dx / 2) / MM,
        (ys[0] - dy / 2) / MM,
        (ys[-1] + dy / 2) / MM,
    ]
    return image, extent


def plot_map(ax, grid, values, roi=None, vmin=None, vmax=None, title="", threshold=None):
    """Draw a stiffness map (N/m) with the ROI outline and the stiff contour."""
    image, extent = grid_image(grid, values)
    im = ax.imshow(
        image,
        origin="lower",
        extent=extent,
        cmap="viridis",
        vmin=vmin,
        vmax=vmax,
        interpolation="nearest",
    )
    if threshold is not None and np.nanmax(image) > threshold > np.nanmin(image):
        xs = np.linspace(extent[0], extent[1], image.shape[1])
        ys = np.linspace(extent[2], extent[3], image.shape[0])
        ax.contour(
            xs,
            ys,
            np.nan_to_num(image, nan=np.nanmin(image)),
            [threshold],
            colors="white",
            linewidths=0.8,
        )
    if roi is not None:
        v = np.vstack([roi.vertices, roi.vertices[:1]]) / MM
        ax.plot(v[:, 0], v[:, 1], color="0.3", lw=0.8)
    ax.set_xlabel("x (mm, robot frame)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    return im


def save_map(
    path,
    grid,
    values,
    roi=None,
    title="",
    vmin=None,
    vmax=None,
    threshold=None,
    points=None,
    order=False,
):
    """Write one map as a PNG, optionally with probe points (numbered in order)."""
    fig, ax = plt.subplots(figsize=(5.5, 4.5), dpi=120)
    im = plot_map(ax, grid, values, roi, vmin, vmax, title, threshold)
    fig.colorbar(im, ax=ax, label="stiffness (N/m)")
    if points is not None and len(points):
        p = np.asarray(points, dtype=float)[:, :2] / MM
        if order:
            ax.plot(p[:, 0], p[:, 1], color="white", lw=0.4, alpha=0.6)
            sc = ax.scatter(
                p[:, 0],
                p[:, 1],
                c=np.arange(1, len(p) + 1),
                cmap="autumn",
                s=14,
                edgecolors="k",
                linewidths=0.3,
                zorder=3,
            )
            fig.colorbar(sc, ax=ax, label="probe order")
        else:
            ax.scatter(p[:, 0], p[:, 1], s=6, c="k", zorder=3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def save_registration_view(path, mesh_C, points_R, X_before, X_after, title="", margin=8e-3):
    """The paper's Fig. 5a: probed points against the CAD surface, before and after.

    Args:
        path: The PNG to write.
        mesh_C: The CAD organ surface (trimesh, m).
        points_R: (n, 3) probed surface points in the robot frame, m.
        X_before: 4x4 initial guess X_CR (the paper's: identity).
        X_after: 4x4 registration X_CR.
        title: The figure's title.
        margin: How far beyond the points the surface is drawn, m.
    """
    from systems.estimation.pose import transform_points

    before = transform_points(X_before, points_R)
    after = transform_points(X_after, points_R)
    both = np.vstack([before, after])
    lo, hi = both.min(axis=0) - margin, both.max(axis=0) + margin
    centres = mesh_C.triangles_center
    keep = np.all((centres >= lo) & (centres <= hi), axis=1) & (mesh_C.face_normals[:, 2] > 0)
    fig = plt.figure(figsize=(6.5, 5), dpi=120)
    ax = fig.add_subplot(projection="3d")
    V = mesh_C.vertices / MM
    ax.plot_trisurf(
        V[:, 0], V[:, 1], V[:, 2], triangles=mesh_C.faces[keep], color="0.8", alpha=0.35, lw=0
    )
    for pts, colour, label in ((before, "tab:red", "before"), (after, "tab:blue", "after")):
        p = pts / MM
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=5, c=colour, label=label, depthshade=False)
    ax.set_xlabel("x (mm, CAD frame)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_box_aspect(np.maximum(hi - lo, 1e-3))
    ax.view_init(elev=25, azim=-60)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
