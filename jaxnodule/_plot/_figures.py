"""Scene summaries: the figures and the JSON numbers behind them, averaged over seeds.

After ``jaxnodule run SCENE`` has written one run file per (scan label, seed), this module
reads them back and writes ``summary.json`` plus figures next to them. What is measured
follows the scene's purpose (its name), each in the spirit of one of the paper's figures:

* ``paper_time_course`` (Fig. model_dev): snapshots at ``output.snapshots_h`` with links
  coloured by tension; S, link count, cell-free fraction and cluster count there.
* ``paper_target_force`` (Figs. param a, Ftgt): S(t) per F*; the time to reach S = 1.5;
  morphologies at equal S, and the *edge contrast* (density next to cell-free areas over
  density far from them, :func:`jaxnodule.edge_contrast`) there: > 1 means dense
  clusters line the holes (the paper's F* < F0 morphology); and
  :func:`jaxnodule.rim_stats` there: the interior fraction (cells far from every hole)
  and the CV of the local density (low when "the density is more uniformly high").
* ``paper_adhesion`` (Figs. param b, adhAdj): per α, cluster count, mean cluster size,
  centroid spacing and the characteristic spacing of the density field at the end, and
  the same at equal S (the paper's comparison), with the morphologies drawn there.
* ``rock_inhibitor`` (Fig. dev_ROCK): cluster radius of gyration, footprint area and count
  against time, with the inhibitor period marked; S(t).
* anything else: S(t) and link count per label.

Every number is a mean over seeds with its standard deviation (``*_sd``) and the per-seed
values, so claims can be checked against the seed-to-seed spread.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .._core import PER_HOUR
from .._io import read_run
from .._observables import characteristic_spacing, clusters, edge_contrast, hole_fraction, rim_stats

S_LEVEL = 1.5  # "patterned": S of 1.5 (the initial RSA layer has S ≈ 0.8)


def _mean_sd(values):
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    if not ok.any():
        return None, None
    return float(np.mean(v[ok])), (float(np.std(v[ok], ddof=1)) if ok.sum() > 1 else 0.0)


def _time_to(S, t_h, level):
    hit = np.nonzero(np.asarray(S) >= level)[0]
    return float(t_h[hit[0]]) if hit.size else float("nan")


def _group(runs):
    """{label: [RunFile, ...]} in scan order."""
    out: dict = {}
    for label, _seed, path in runs:
        out.setdefault(label, []).append(read_run(path))
    return out


def _series(rfs, name):
    n = min(rf.frames.t.shape[0] for rf in rfs)
    return np.stack([np.asarray(getattr(rf.frames, name), float)[:n] for rf in rfs]), n


def _plot_S(ax, groups, title):
    for label, rfs in groups.items():
        S, n = _series(rfs, "S")
        t_h = np.asarray(rfs[0].frames.t[:n], float) / PER_HOUR
        m, sd = S.mean(0), S.std(0)
        ax.plot(t_h, m, label=label or "run")
        ax.fill_between(t_h, m - sd, m + sd, alpha=0.2)
    ax.set_xlabel("t (h)")
    ax.set_ylabel("S (density s.d.)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def _draw(ax, rf, k, box, title):
    from ._plot import plot_configuration

    f = rf.frames
    plot_configuration(
        ax,
        f.r[k],
        f.link_i[k],
        f.link_j[k],
        f.active[k],
        f.tension[k],
        rf.fixed,
        box,
        title=title,
    )


def _mean_over_seeds(a):
    """Mean over axis 0 ignoring NaN, NaN where every seed is NaN (no cluster yet, e.g.
    before patterning): the value nanmean gives, without its empty-slice warning."""
    a = np.asarray(a, float)
    n = np.sum(~np.isnan(a), axis=0)
    return np.where(n > 0, np.nansum(a, axis=0) / np.maximum(n, 1), np.nan)


def summarize_scene(scene, runs, folder: str, prefix: str = "") -> dict:
    """Write ``summary.json`` and figures for the runs of a scene.

    Args:
        scene: the :class:`~jaxnodule.Scene` that was run.
        runs: list of ``(label, seed, path)`` of its run files.
        folder: where to write ``summary.json`` and the PNG figures.
        prefix: prepended to the file names (for single runs sharing a folder).

    Returns:
        The summary dict (also written as JSON).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(folder, exist_ok=True)
    groups = _group(runs)
    box = scene.box
    summary: dict = {"scene": scene.name, "n": scene.n, "box": box, "labels": {}}
    kind = scene.name
    for label, rfs in groups.items():
        S, n = _series(rfs, "S")
        links, _ = _series(rfs, "n_links")
        t_h = np.asarray(rfs[0].frames.t[:n], float) / PER_HOUR
        entry = {
            "seeds": [rf.meta["seed"] for rf in rfs],
            "t_h": t_h.tolist(),
            "S_mean": S.mean(0).tolist(),
            "S_sd": (S.std(0, ddof=1) if len(rfs) > 1 else 0 * S[0]).tolist(),
            "n_links_mean": links.mean(0).tolist(),
            "S_end": _mean_sd(S[:, -1]),
            "t_to_S_h": _mean_sd([_time_to(s, t_h, S_LEVEL) for s in S]),
            "t_to_S_per_seed": [_time_to(s, t_h, S_LEVEL) for s in S],
        }
        r_end = [np.asarray(rf.frames.r[n - 1], float) for rf in rfs]
        cl = [clusters(r, box) for r in r_end]
        entry["end"] = {
            "cluster_count": _mean_sd([c.count for c in cl]),
            "cluster_mean_size": _mean_sd([c.mean_size for c in cl]),
            "cluster_spacing": _mean_sd([c.spacing for c in cl]),
            "characteristic_spacing": _mean_sd([characteristic_spacing(r, box) for r in r_end]),
            "hole_fraction": _mean_sd([hole_fraction(r, box) for r in r_end]),
            "edge_contrast": _mean_sd([edge_contrast(r, box) for r in r_end]),
        }
        summary["labels"][label] = entry

    figs = []
    if kind == "paper_time_course" and scene.output.snapshots_h:
        rf = next(iter(groups.values()))[0]
        snaps = list(scene.output.snapshots_h)
        fig, axes = plt.subplots(1, len(snaps), figsize=(3.2 * len(snaps), 3.4))
        per = []
        for ax, th in zip(np.atleast_1d(axes), snaps, strict=True):
            k = int(round(th * PER_HOUR / (rf.frames.t[1] - rf.frames.t[0])))
            k = min(k, rf.frames.t.shape[0] - 1)
            _draw(ax, rf, k, box, f"t = {th:g} h, S = {float(rf.frames.S[k]):.2f}")
            vals = []
            for r2 in next(iter(groups.values())):
                rr = np.asarray(r2.frames.r[k], float)
                vals.append(
                    (float(r2.frames.S[k]), hole_fraction(rr, box), clusters(rr, box).count)
                )
            v = np.array(vals, float)
            per.append(
                {
                    "t_h": th,
                    "S": _mean_sd(v[:, 0]),
                    "hole_fraction": _mean_sd(v[:, 1]),
                    "cluster_count": _mean_sd(v[:, 2]),
                }
            )
        summary["snapshots"] = per
        figs.append(("time_course.png", fig))
    if kind in ("paper_target_force", "paper_adhesion"):
        # morphologies at equal S (Figs. Ftgt and adhAdj compare stages, not times): a
        # level every run reaches (80 % of the lowest maximum S of any run; the mean over
        # seeds could hide a seed that never gets there), drawn from the first seed's run
        finals = [float(np.max(np.asarray(rf.frames.S))) for rfs in groups.values() for rf in rfs]
        level = 0.8 * min(finals)
        fig, axes = plt.subplots(1, len(groups), figsize=(3.2 * len(groups), 3.4))
        eq = {}
        for ax, (label, rfs) in zip(np.atleast_1d(axes), groups.items(), strict=True):
            ks = [int(np.argmax(np.asarray(rf.frames.S) >= level)) for rf in rfs]
            confs = [np.asarray(rf.frames.r[k], float) for rf, k in zip(rfs, ks, strict=True)]
            t_eq = [float(rf.frames.t[k]) / PER_HOUR for rf, k in zip(rfs, ks, strict=True)]
            eq[label] = {"S_level": level, "t_h": _mean_sd(t_eq), "t_h_per_seed": t_eq}
            if kind == "paper_target_force":
                rims = [rim_stats(r, box) for r in confs]
                per_seed = {
                    "edge_contrast": [edge_contrast(r, box) for r in confs],
                    "rim_enrichment": [x.rim_enrichment for x in rims],
                    "interior_fraction": [x.interior_fraction for x in rims],
                    "density_cv": [x.density_cv for x in rims],
                }
            else:  # cluster size and spacing, Fig. adhAdj's measures
                cl = [clusters(r, box) for r in confs]
                per_seed = {
                    "cluster_count": [c.count for c in cl],
                    "cluster_mean_size": [c.mean_size for c in cl],
                    "cluster_spacing": [c.spacing for c in cl],
                    "characteristic_spacing": [characteristic_spacing(r, box) for r in confs],
                }
            for name, vals in per_seed.items():
                eq[label][name] = _mean_sd(vals)
                eq[label][name + "_per_seed"] = [float(v) for v in vals]
            _draw(ax, rfs[0], ks[0], box, f"{label}: S = {float(rfs[0].frames.S[ks[0]]):.2f}")
        summary["equal_S"] = eq
        figs.append(("morphology_equal_S.png", fig))
    if kind == "rock_inhibitor":
        thr = 1.5 * scene.n / box**2  # fixed density threshold: comparable over time
        spread = {}
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.4))
        for label, rfs in groups.items():
            n = min(rf.frames.t.shape[0] for rf in rfs)
            t_h = np.asarray(rfs[0].frames.t[:n], float) / PER_HOUR
            step = max(1, int(round(PER_HOUR / (rfs[0].frames.t[1] - rfs[0].frames.t[0]))))
            ks = np.arange(0, n, step)
            cs = [
                [
                    clusters(np.asarray(rf.frames.r[k], float), box, density_threshold=thr)
                    for k in ks
                ]
                for rf in rfs
            ]
            rg = np.array([[c.mean_rg for c in run] for run in cs])
            area = np.array([[c.mean_area for c in run] for run in cs])
            # Lateral spreading shows as cells covering more of the substrate (a smaller
            # cell-free fraction) and as the densest piles thinning (the 90th percentile
            # of the local density, which `clusters` has computed already).
            holes = np.array(
                [[hole_fraction(np.asarray(rf.frames.r[k], float), box) for k in ks] for rf in rfs]
            )
            rho90 = np.array([[float(np.percentile(c.density, 90)) for c in run] for run in cs])
            spread[label or "run"] = {
                "t_h": t_h[ks].tolist(),
                "mean_rg": _mean_over_seeds(rg).tolist(),
                "mean_area": _mean_over_seeds(area).tolist(),
                "hole_fraction": holes.mean(0).tolist(),
                "hole_fraction_per_seed": holes.tolist(),
                "rho90": rho90.mean(0).tolist(),
                "rho90_per_seed": rho90.tolist(),
            }
            ax[0].plot(t_h[ks], _mean_over_seeds(rg), label=label or "run")
            ax[1].plot(t_h[ks], _mean_over_seeds(area), label=label or "run")
            ax[2].plot(t_h[ks], holes.mean(0), label=label or "run")
        for step_ in scene.schedule:
            for a in ax:
                a.axvspan(step_.t_start_h, step_.t_end_h, color="0.85", zorder=0)
        ax[0].set_ylabel("cluster radius of gyration (d0)")
        ax[1].set_ylabel("cluster footprint area (d0²)")
        ax[2].set_ylabel("cell-free area fraction")
        for a in ax:
            a.set_xlabel("t (h)")
        summary["spread"] = spread
        figs.append(("nodule_spread.png", fig))
    kymos = []
    for li, line in enumerate(scene.output.kymograph_lines):
        from .._errors import KymographError
        from .._observables import contraction_rate, particle_kymograph
        from ._kymograph import save_kymograph

        for label, rfs in groups.items():
            rf = rfs[0]
            ky = particle_kymograph(rf.frames, **line._asdict())
            tag = f"{prefix}kymograph{li + 1}_{(label or 'run').replace('=', '')}"
            save_kymograph(ky, os.path.join(folder, tag + ".tif"))
            save_kymograph(ky, os.path.join(folder, tag + ".png"), axes=True)
            entry = {"line": li + 1, "label": label, "seed": rf.meta["seed"], "file": tag + ".tif"}
            try:
                rr = contraction_rate(ky)
                entry.update(
                    rate_um_per_h=rr.rate_um_per_h,
                    stderr_um_per_h=rr.stderr_um_per_h,
                    window_h=list(rr.t_window_h),
                    n_aggregates=rr.n_aggregates,
                )
            except KymographError as exc:  # e.g. no aggregate on this line yet
                entry["rate_error"] = str(exc)
            kymos.append(entry)
    if kymos:
        summary["kymographs"] = kymos
    fig, ax = plt.subplots(figsize=(5, 3.4))
    _plot_S(ax, groups, scene.description or scene.name)
    figs.append(("S_t.png", fig))
    for name, f in figs:
        f.tight_layout()
        f.savefig(os.path.join(folder, prefix + name), dpi=110)
        plt.close(f)
    summary["figures"] = [prefix + name for name, _ in figs]
    with open(os.path.join(folder, prefix + "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1, allow_nan=True)
    return summary
