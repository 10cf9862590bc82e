"""Trajectory plots for reports (matplotlib, PNG, no display needed)."""

from __future__ import annotations

from pathlib import Path


def plot_trajectories(path: Path, world_map, records, episodes, title: str | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    xmin, ymin, xmax, ymax = world_map.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig, ax = plt.subplots(figsize=(7, max(3.0, min(12.0, 7 * aspect))))
    walls = world_map.segments.reshape(-1, 2, 2)
    ax.add_collection(LineCollection(walls, colors="black", linewidths=1.5))
    cmap = plt.get_cmap("viridis")
    for i, (record, (row, _)) in enumerate(zip(records, episodes)):
        if not record.xy:
            continue
        xs, ys = zip(*record.xy)
        colour = cmap(i / max(1, len(records) - 1)) if row["success"] else "red"
        ax.plot(xs, ys, color=colour, linewidth=0.6, alpha=0.7)
        ax.plot(xs[0], ys[0], "o", color=colour, markersize=3)
    ok = sum(row["success"] for row, _ in episodes)
    ax.set_title(title or f"{world_map.name}: {len(records)} episodes, {ok} succeeded "
                 "(failures in red)")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
