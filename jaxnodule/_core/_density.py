"""Observables of a particle configuration.

S (paper, "Simulations"): "the standard deviation of the coarse-grained particle density
field". The paper does not give the coarse-graining; we count particles in square bins of
side ``bin_size`` = 2 d0 (four cells' area at the initial density) tiling the interior
[band, L − band]² (the fixed boundary band excluded, since it cannot pattern) and take the
population standard deviation of the counts. For the default L = 20 and band 1 that is a
9 × 9 grid of 2 × 2 bins. A uniform RSA layer has S ≈ 1 (sub-Poissonian counts around a
mean of 4); late-stage patterns give S ≈ 3.5–4, the range of the paper's Figs. Ftgt and
adhAdj.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def density_counts(r: jax.Array, box: float, bin_size: float = 2.0, margin: float = 1.0):
    """Particle counts in square bins over the interior.

    Args:
        r: (N, 2) positions, d0.
        box: side length L (static), d0.
        bin_size: bin side (static), d0.
        margin: excluded band at each side (static), d0.

    Returns:
        (nb, nb) int32 counts, nb = floor((L − 2 margin)/bin_size).
    """
    nb = max(int((box - 2 * margin) // bin_size), 1)
    f = (r - margin) / bin_size
    ij = jnp.floor(f).astype(jnp.int32)
    inside = jnp.all((f >= 0) & (ij < nb), axis=1)
    cid = jnp.where(inside, ij[:, 0] * nb + ij[:, 1], nb * nb)
    counts = jnp.bincount(cid, length=nb * nb + 1)[: nb * nb]
    return counts.reshape(nb, nb)


def density_std(r: jax.Array, box: float, bin_size: float = 2.0, margin: float = 1.0):
    """S: standard deviation of the coarse-grained particle counts (see module doc)."""
    c = density_counts(r, box, bin_size, margin).astype(r.dtype)
    return jnp.std(c)
