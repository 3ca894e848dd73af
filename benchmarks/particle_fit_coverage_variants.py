"""Other 95 % intervals on the fits of ``particle_fit_coverage.py``, from its saved arrays.

For each data set of the coverage JSONs (per-seed rates and gradient terms at the fit),
the coverage of: the Fisher interval (as reported), the Fisher interval with the gradient
estimator's noise subtracted (``jacobian_noise``), the sandwich with the shared-seed
covariance of the model rates (plain and noise-subtracted normal matrix), and the seed
bootstrap (plain and noise-subtracted). No simulation is rerun.

Run:  python benchmarks/particle_fit_coverage_variants.py \
          docs/results/particle_fit_coverage_exact_sets0-9.json \
          docs/results/particle_fit_coverage_exact_sets10-19.json
"""

import json
import sys

import numpy as np

from jaxnodule.internal import _laplace, jacobian_noise, percentile_interval, seed_bootstrap

T = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
names = tuple(T)
rows = [r for f in sys.argv[1:] for r in json.load(open(f))["rows"]]


def wilson(k, n, z=1.96):
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


cov = {k: [] for k in ("fisher", "debiased", "sandwich", "sandwich_deb", "boot", "boot_deb")}
zs = {k: [] for k in cov}
for r in rows:
    y = np.array(r["data_rate"])
    err = np.array(r["data_error"])
    rs = np.array(r["seed_rates"])
    gs = np.array(r["seed_grads"])
    S = rs.shape[1]
    s = rs.std(1, ddof=1) / np.sqrt(S)
    eff2 = err**2 + s**2
    g = gs.mean(1)
    F = (g / eff2[:, None]).T @ g
    noise = sum(np.cov(gs[m].T) / S / eff2[m] for m in range(len(y)))
    Fd = F - noise
    # full MC covariance of the mean rates across conditions (shared seeds)
    Sig = np.diag(err**2) + np.cov(rs) / S
    W = np.diag(1 / eff2)
    z = np.log([r["values"][k] / T[k] for k in names])
    assert np.allclose(noise, jacobian_noise(np.sqrt(eff2), gs))
    for key, A, N in (("boot", F, None), ("boot_deb", Fd, noise)):
        w, v = np.linalg.eigh(A)
        good = w > np.abs(w).max() * 1e-10
        d = seed_bootstrap(err, rs, gs, n_boot=4000, seed=r["set"], identified=v[:, good], noise=N)
        lo, hi, sd = percentile_interval(z * 0, d)
        ok = (np.log(lo) <= -z) & (-z <= np.log(hi)) if good.all() else np.zeros(3, bool)
        cov[key].append(ok)
        zs[key].append(z / sd)
    for key, A in (("fisher", F), ("debiased", Fd), ("sandwich", F), ("sandwich_deb", Fd)):
        c, se, _, _ = _laplace(names, A)
        if key.startswith("sandwich"):
            w, v = np.linalg.eigh(A)
            good = w > w.max() * 1e-10
            Ainv = (v[:, good] / w[good]) @ v[:, good].T
            C = Ainv @ g.T @ W @ Sig @ W @ g @ Ainv
            se = np.sqrt(np.diag(C)) if good.all() else np.full(3, np.inf)
        zz = z / se
        zs[key].append(zz)
        cov[key].append(np.abs(zz) <= 1.96)
n = len(rows)
print(f"{n} data sets")
for key in cov:
    c = np.array(cov[key])
    zz = np.array(zs[key])
    cells = []
    for i in range(3):
        k = int(c[:, i].sum())
        lo, hi = wilson(k, n)
        cells.append(f"{k}/{n} [{lo:.2f},{hi:.2f}]")
    rms = np.sqrt((zz**2).mean(0)).round(2)
    print(f"{key:13s}", " ".join(cells), " all:", int(c.all(1).sum()), " rms z:", rms)
