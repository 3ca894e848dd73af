"""Figures of the continuum dispersion relation s±(q): analytic curves with measured points."""

from __future__ import annotations

import numpy as np


def plot_dispersion(ax, qa, sp_a, sm_a, qn, sp_n, sm_n, numeric_label="numeric"):
    """Log-log |s±(q)|: analytic curves (qa, sp_a, sm_a) and measured points (qn, ...)."""
    pos = sp_a > 0
    ax.loglog(qa[pos], sp_a[pos], "C0-", label=r"$s_+$ analytic")
    if np.any(~pos):
        ax.loglog(qa[~pos], -sp_a[~pos], "C0:", label=r"$-s_+$ analytic ($s_+<0$)")
    ax.loglog(qa, -sm_a, "C1-", label=r"$-s_-$ analytic")
    ax.loglog(qn, np.abs(sp_n), "C0o", mfc="none", label=rf"$|s_+|$ {numeric_label}")
    ax.loglog(qn, -sm_n, "C1s", mfc="none", label=rf"$-s_-$ {numeric_label}")


def save_dispersion_figure(
    path: str,
    analytic: tuple,
    measured: tuple,
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    numeric_label: str = "numeric",
    title_size: float = 9,
) -> None:
    """Write the log-log |s±(q)| figure.

    Args:
        path: output image file.
        analytic: ``(q, s_plus, s_minus)`` curves.
        measured: ``(q, s_plus, s_minus)`` points.
        title, xlabel, ylabel: labels; ``numeric_label`` names the measured points.
        numeric_label: legend name of the measured points.
        title_size: title font size.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    plot_dispersion(ax, *analytic, *measured, numeric_label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=title_size)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
