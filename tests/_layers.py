"""Small test layers built with scipy's Delaunay (independent of jaxnodule's geometry)."""

import jax.numpy as jnp
import numpy as np
from scipy.spatial import Delaunay

from jaxnodule.internal import Particles, boundary_mask, make_links, random_packing


def scipy_pairs(r, d_max):
    tri = Delaunay(r)
    e = {tuple(sorted((s[a], s[b]))) for s in tri.simplices for a, b in ((0, 1), (1, 2), (0, 2))}
    e = np.array(sorted(e))
    d = np.linalg.norm(r[e[:, 0]] - r[e[:, 1]], axis=1)
    return e[d < d_max]


def small_layer(seed=0, n=100, box=10.0, band=1.0, d_max=2.0, extra_slots=20):
    """A stress-free RSA layer with fixed boundary band, linked by scipy Delaunay pairs."""
    r = random_packing(n, box, 0.8, seed)
    e = scipy_pairs(r, d_max)
    rj = jnp.asarray(r)
    phi = jnp.zeros(n)
    links, _ = make_links(rj, phi, e[:, 0], e[:, 1], len(e) + extra_slots)
    particles = Particles(rj, phi, rj, phi, jnp.asarray(boundary_mask(r, box, band)))
    return particles, links
