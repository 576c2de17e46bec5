"""Pictures like the founding paper's Figure 2, from the cases' result.h5 files.

Per case: the final bed, and the particles of the central vertical slice
(|y - y_mid| < R) at t = 0.2 s, coloured by speed (viridis, 0 to 1.5 m/s: free-fall
impacts stay below that, physics.md section 6). For the study, as the paper draws them:
2a-b, the final bed of one restitution case as a 3D view of the packing, frictionless and
frictional; 2c-d, one panel each, frictionless and frictional, with the central slices
at 0.2 s of all five restitution cases side by side."""
from __future__ import annotations

import json
import pathlib

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection  # noqa: E402
import numpy as np  # noqa: E402

SPEED_MAX = 1.5  # m/s, top of the colour scale


def snapshot_at(f: h5py.File, t: float) -> h5py.Group:
    steps = sorted(f["snapshots"], key=int)
    times = np.array([f["snapshots"][s].attrs["time"] for s in steps])
    return f["snapshots"][steps[int(np.argmin(np.abs(times - t)))]]


def footprint(f: h5py.File) -> tuple[float, float]:
    job = json.loads(f.attrs["job"])
    d = job.get("domain", {})
    return float(d["size_x"]), float(d["size_y"])


def draw_slice(ax, snap: h5py.Group, size_y: float, title: str, colour: str = "speed"):
    """The spheres cut by the plane y = y_mid, drawn to scale (circles of their radius)."""
    x = snap["positions"][:]
    r = snap["radii"][:]
    keep = np.abs(x[:, 1] - 0.5 * size_y) < r
    if colour == "speed":
        c, cmap, vmin, vmax = np.linalg.norm(snap["velocities"][:], axis=1), "viridis", 0.0, SPEED_MAX
    else:
        c, cmap, vmin, vmax = x[:, 2], "cividis", 0.0, float(x[:, 2].max())
    circles = EllipseCollection(2 * r[keep], 2 * r[keep], np.zeros(int(keep.sum())), units="xy",
                                offsets=x[keep][:, [0, 2]], offset_transform=ax.transData, cmap=cmap)
    circles.set_array(c[keep])
    circles.set_clim(vmin, vmax)
    ax.add_collection(circles)
    ax.set_aspect("equal")
    ax.set(title=title, xlabel="x (m)", ylabel="z (m)")
    return circles


def figure2(result: pathlib.Path, out_dir: pathlib.Path, label: str) -> list[pathlib.Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    with h5py.File(result, "r") as f:
        size_x, size_y = footprint(f)
        last = f["snapshots"][sorted(f["snapshots"], key=int)[-1]]
        zmax = float(np.max(f["snapshots"][sorted(f["snapshots"], key=int)[0]]["positions"][:, 2])) + 0.05
        for name, snap, title, colour in (
                ("slice_t0.2", snapshot_at(f, 0.2), f"{label}: central slice, t = 0.2 s", "speed"),
                ("final_bed", last, f"{label}: final bed, t = {last.attrs['time']:.2f} s, central slice", "height")):
            fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
            ax.set_xlim(0, size_x)
            ax.set_ylim(0, zmax if name.startswith("slice") else max(0.1, 1.3 * float(np.max(last["positions"][:, 2]))))
            sc = draw_slice(ax, snap, size_y, title, colour)
            fig.colorbar(sc, ax=ax, shrink=0.8,
                         label="speed (m/s), viridis 0-1.5" if colour == "speed" else "height z (m)")
            p = out_dir / f"{name}.png"
            fig.savefig(p, dpi=100)
            plt.close(fig)
            written.append(p)
        # The final bed from above (all particles), coloured by height.
        x = last["positions"][:]
        fig, ax = plt.subplots(figsize=(6, 5.4), constrained_layout=True)
        sc = ax.scatter(x[:, 0], x[:, 1], s=4, c=x[:, 2], cmap="cividis", edgecolors="none")
        ax.set(aspect="equal", xlim=(0, size_x), ylim=(0, size_y), xlabel="x (m)", ylabel="y (m)",
               title=f"{label}: final bed from above")
        fig.colorbar(sc, ax=ax, label="height z (m)", shrink=0.8)
        p = out_dir / "final_bed_top.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(p)
    return written


def slice_panel(cases: list[tuple[str, pathlib.Path]], out: pathlib.Path, title: str, t: float = 0.2) -> pathlib.Path:
    """Figure 2c or 2d: the central slices at time t of several cases, side by side, one
    colour scale."""
    fig, axes = plt.subplots(1, len(cases), figsize=(3.2 * len(cases) + 1.2, 4.2), constrained_layout=True,
                             squeeze=False)
    sc = None
    for ax, (label, result) in zip(axes[0], cases):
        with h5py.File(result, "r") as f:
            size_x, size_y = footprint(f)
            first = f["snapshots"][sorted(f["snapshots"], key=int)[0]]
            zmax = float(np.max(first["positions"][:, 2])) + 0.05
            snap = snapshot_at(f, t)
            sc = draw_slice(ax, snap, size_y, f"{label}\nt = {snap.attrs['time']:.2f} s")
        ax.set_xlim(0, size_x)
        ax.set_ylim(0, zmax)
        ax.title.set_fontsize(9)
    fig.suptitle(title)
    if sc is not None:
        fig.colorbar(sc, ax=axes[0].tolist(), shrink=0.8, label="speed (m/s)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def bed_3d(result: pathlib.Path, out: pathlib.Path, title: str, max_spheres: int = 40000) -> pathlib.Path:
    """Figure 2a or 2b: the final bed as a 3D view of the packing, spheres shaded by
    height. A bed of more than `max_spheres` (the paper's 135,000) is cut to a corner
    block of the footprint holding about that many, its full depth kept: the highest
    spheres alone would float a slab above the ground, and all of them drawn to scale are
    specks."""
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the projection)

    with h5py.File(result, "r") as f:
        size_x, size_y = footprint(f)
        last = f["snapshots"][sorted(f["snapshots"], key=int)[-1]]
        x = last["positions"][:]
        r = last["radii"][:]
        t_end = float(last.attrs["time"])
    if len(x) > max_spheres:
        share = (max_spheres / len(x)) ** 0.5  # of each side: the block's area is that share squared
        size_x, size_y = share * size_x, share * size_y
        keep = (x[:, 0] < size_x) & (x[:, 1] < size_y)
        x, r = x[keep], r[keep]
        title = f"{title}\na {size_x:.2f} m x {size_y:.2f} m corner of the bed"
    fig = plt.figure(figsize=(7, 5.6), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    # marker area in points^2 from the radius in data units: the bed's width spans about
    # 5 inches of the figure here
    pts_per_m = 5 * 72 / max(size_x, size_y)
    s = (2 * r * pts_per_m) ** 2 * 0.8
    sc = ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=s, c=x[:, 2], cmap="cividis", depthshade=True,
                    edgecolors="none")
    ax.set(xlim=(0, size_x), ylim=(0, size_y), zlim=(0, max(0.1, 1.2 * float(x[:, 2].max()))),
           xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=f"{title}, t = {t_end:.2f} s")
    ax.set_box_aspect((size_x, size_y, max(0.1, 1.2 * float(x[:, 2].max()))))
    ax.view_init(elev=22, azim=-60)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="height z (m)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
