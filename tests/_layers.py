"""Small test layers built with scipy's Delaunay (independent of jaxnodule's geometry)."""

import math

import jax.numpy as jnp
import numpy as np
from scipy.spatial import Delaunay, cKDTree

import jaxnodule as jn
from jaxnodule.internal import (
    Pairs,
    Particles,
    boundary_mask,
    default_capacity,
    make_links,
    random_packing,
)

SQ3 = math.sqrt(3.0)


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


def squeezed_layer():
    """A 64-cell layer squeezed so that soft cores overlap, with rotated cells and perturbed
    rest lengths, and its soft-core pair list (every pair closer than 0.9 d0, padded with
    N): every Hessian block type carries weight.

    Returns:
        (particles, links, pairs).
    """
    particles, links = small_layer(seed=5, n=64, box=8.0)
    rng = np.random.default_rng(0)
    n = particles.r.shape[0]
    r = particles.r * 0.62 + 0.05 * rng.normal(size=(n, 2))
    phi = 0.4 * rng.normal(size=n)
    ell = links.ell * (1 + 0.3 * rng.normal(size=links.ell.shape))
    particles = particles._replace(r=jnp.asarray(r), phi=jnp.asarray(phi))
    links = links._replace(ell=jnp.asarray(ell))
    d = np.linalg.norm(r[:, None] - r[None], axis=-1)
    ii, jj = np.nonzero(np.triu(d < 0.9, 1))
    pad = 3 * n - ii.size
    pairs = Pairs(jnp.asarray(np.r_[ii, np.full(pad, n)]), jnp.asarray(np.r_[jj, np.full(pad, n)]))
    return particles, links, pairs


def triangular_layer(nx=20, ny=20, a=1.0, band=2):
    """A stress-free triangular lattice, nearest neighbours linked, ``band`` rows held."""
    r = np.array([((n + 0.5 * (m % 2)) * a, m * a * SQ3 / 2) for m in range(ny) for n in range(nx)])
    col = np.tile(np.arange(nx), ny)
    row = np.repeat(np.arange(ny), nx)
    fixed = (col < band) | (col >= nx - band) | (row < band) | (row >= ny - band)
    ij = cKDTree(r).query_pairs(1.01 * a, output_type="ndarray")
    n = r.shape[0]
    rj, phi = jnp.asarray(r), jnp.zeros(n)
    links, overflow = make_links(rj, phi, ij[:, 0], ij[:, 1], default_capacity(n))
    assert not overflow and int(links.active.sum()) == 3 * nx * ny - 2 * nx - 2 * ny + 1
    particles = jn.Particles(r=rj, phi=phi, r0=rj, phi0=phi, fixed=jnp.asarray(fixed))
    state = jn.State(particles, links, jnp.zeros(()), jnp.zeros(2, jnp.uint32), jnp.array(False))
    return state, r


def lattice_window():
    """13 periods in x, 5 in y of the 20 x 20 lattice (10 rows, the edges half-way between
    rows so that no link lies on an edge), inside the held band (2 rows) plus one row."""
    h = SQ3 / 2
    return (3.25, 16.25, 2.5 * h, 12.5 * h)
