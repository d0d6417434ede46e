"""Figures: the floor plan with the topological map (paper Fig. 7), trajectories (Fig. 9),
and a model/scene overlay (Fig. 8). Plotting lives here, never in the algorithms."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures are files, never windows
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.method.topomap import TopologicalMap  # noqa: E402
from shared.sim.world import World  # noqa: E402

TRAJECTORY_COLOURS = ("black", "deeppink", "saddlebrown", "red", "tab:blue", "tab:green")


def _floor_plan(ax, world: World) -> None:
    occ = world.occupancy
    res = world.grid_resolution_m
    ox, oy = world.grid_origin_m[:2]
    ax.imshow(occ, origin="lower", cmap="Greys", alpha=0.6, interpolation="nearest",
              extent=(ox, ox + occ.shape[1] * res, oy, oy + occ.shape[0] * res))


def draw_map(
    tmap: TopologicalMap,
    world: World,
    out_png: str | Path,
    trajectories: Sequence[tuple[np.ndarray, list[int]]] = (),
    title: str | None = None,
) -> None:
    """Floor plan, nodes and edges; optional (trajectory (T,2), path node ids) pairs."""
    fig, ax = plt.subplots(figsize=(10, 7.5))
    _floor_plan(ax, world)
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in tmap.nodes])
    for a, b in tmap.edges:
        ax.plot(*xy[[a, b]].T, color="tab:orange", lw=0.8, zorder=2)
    ax.scatter(xy[:, 0], xy[:, 1], s=14, color="tab:blue", zorder=3,
               label="nodes (believed pose)")
    for n in tmap.nodes[:: max(1, len(tmap.nodes) // 24)]:
        ax.annotate(str(n.id), (n.pose.x_m, n.pose.y_m), fontsize=6, xytext=(2, 2),
                    textcoords="offset points")
    for k, (traj, path) in enumerate(trajectories):
        c = TRAJECTORY_COLOURS[k % len(TRAJECTORY_COLOURS)]
        ax.plot(traj[:, 0], traj[:, 1], color=c, lw=1.2, zorder=4, label=f"experiment {k + 1}")
        ax.scatter(xy[path[-1], 0], xy[path[-1], 1], s=80, color=c, zorder=5,
                   edgecolors="white")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"topological map: {len(tmap.nodes)} nodes, {len(tmap.edges)} edges")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)


def draw_overlay(model_lines_px: np.ndarray, scene_lines_px: np.ndarray, out_png: str | Path,
                 size_px: tuple[int, int] = (640, 480), title: str = "") -> None:
    """Model lines (red) over the sampled scene (blue), as in the paper's Figure 8."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for lines, colour in ((scene_lines_px, "tab:blue"), (model_lines_px, "red")):
        if len(lines):
            ax.plot(lines[:, [0, 2]].T, lines[:, [1, 3]].T, color=colour, lw=0.8)
    ax.set_xlim(0, size_px[0])
    ax.set_ylim(size_px[1], 0)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
