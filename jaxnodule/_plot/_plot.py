"""Figures in the style of the paper's Fig. model_dev: links coloured by tension."""

from __future__ import annotations

import numpy as np


def plot_configuration(
    ax, r, link_i, link_j, active, tension, fixed=None, box=None, vmax=None, title=None
):
    """Draw particles and links, links coloured blue→green with increasing tension.

    Args:
        ax: a matplotlib Axes.
        r: (N, 2) positions, d0.
        link_i, link_j, active: (M,) link slots.
        tension: (M,) link tensions F∥, F0; compressed links are drawn in grey.
        fixed: optional (N,) bool, fixed boundary particles (drawn as dark squares).
        box: optional L for the axis limits.
        vmax: tension of full green (default: 99th percentile).
        title: optional axis title.

    Returns:
        The LineCollection of links (for a colour bar).
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LinearSegmentedColormap, Normalize

    r = np.asarray(r)
    act = np.asarray(active, bool)
    seg = np.stack([r[np.asarray(link_i)[act]], r[np.asarray(link_j)[act]]], axis=1)
    ft = np.maximum(np.asarray(tension)[act], 0.0)
    vmax = float(np.percentile(ft, 99)) if vmax is None and ft.size else (vmax or 1.0)
    cmap = LinearSegmentedColormap.from_list("blue_green", ["#1f3fbf", "#20c040"])
    lc = LineCollection(seg, cmap=cmap, norm=Normalize(0.0, max(vmax, 1e-12)), linewidths=0.8)
    lc.set_array(ft)
    ax.add_collection(lc)
    ax.scatter(r[:, 0], r[:, 1], s=4, c="k", zorder=3)
    if fixed is not None:
        f = np.asarray(fixed, bool)
        ax.scatter(r[f, 0], r[f, 1], s=10, marker="s", c="#b03030", zorder=4, label="fixed")
    if box is not None:
        ax.set_xlim(-0.5, box + 0.5)
        ax.set_ylim(-0.5, box + 0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return lc


def save_final_png(path, frames, fixed, box, title=None):
    """PNG of the last frame with a tension colour bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 4.6), dpi=120)
    lc = plot_configuration(
        ax,
        frames.r[-1],
        frames.link_i[-1],
        frames.link_j[-1],
        frames.active[-1],
        frames.tension[-1],
        fixed=fixed,
        box=box,
        title=title,
    )
    fig.colorbar(lc, ax=ax, label="link tension $F^t/F_0$", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
