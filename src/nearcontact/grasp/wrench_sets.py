"""Contact wrench sets of the epsilon metric (model: :mod:`nearcontact.grasp.quality`).

Friction-cone edges (and soft-finger ellipsoid edges) of each contact as 6-D wrenches
``[force, torque * torque_scale]``, with one friction / soft-finger setting for all
contacts (:func:`contact_wrench_sets`) or one per contact (:func:`mixed_wrench_sets`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import GraspError
from .contacts import GraspInputError, as_points

__all__ = [
    "SOFT_PATCH_RADIUS",
    "contact_wrench_sets",
    "cross",
    "default_torsional_mu",
    "mixed_wrench_sets",
    "per_contact",
    "tangents_dexnet",
    "tangents_given",
    "tangents_graspit",
]

#: Contact patch radius behind the default torsional coefficients (metres).
SOFT_PATCH_RADIUS: float = 0.005


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, broadcasting (np.cross is slow for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def tangents_graspit(n: np.ndarray):
    # n x e_x = (0, n_z, -n_y); n x e_z = (n_y, -n_x, 0) when n is parallel to x
    t1 = np.zeros_like(n)
    t1[:, 1] = n[:, 2]
    t1[:, 2] = -n[:, 1]
    par = np.abs(n[:, 0]) > 1.0 - 1e-12
    if par.any():
        t1[par] = np.stack([n[par, 1], -n[par, 0], np.zeros(int(par.sum()))], axis=1)
    t1 /= np.sqrt(np.einsum("ij,ij->i", t1, t1))[:, None]
    return t1, cross(n, t1)


def tangents_dexnet(n: np.ndarray):
    u, _, _ = np.linalg.svd(n[:, :, None])
    return u[:, :, 1].copy(), u[:, :, 2].copy()


def tangents_given(n: np.ndarray, tangents) -> tuple[np.ndarray, np.ndarray]:
    t = as_points(tangents, "tangents")
    if t.shape != n.shape:
        raise GraspInputError(f"tangents must have shape {n.shape} like normals, got {t.shape}")
    t = t - np.einsum("ij,ij->i", t, n)[:, None] * n
    length = np.linalg.norm(t, axis=1)
    bad = np.flatnonzero(length < 1e-9)
    if bad.size:
        raise GraspInputError(f"tangents[{bad[0]}] is parallel to normals[{bad[0]}]")
    t1 = t / length[:, None]
    return t1, cross(n, t1)


def contact_wrench_sets(
    p, n, center, torque_scale, mu, n_edges, convention, soft, torsional_mu, tangents
):
    """Per-contact wrench sets, (n_contacts, m, 6)."""
    if tangents is not None:
        t1, t2 = tangents_given(n, tangents)
    elif convention == "graspit":
        t1, t2 = tangents_graspit(n)
    else:
        t1, t2 = tangents_dexnet(n)
    r = p - center
    if mu == 0.0:
        dirs = np.zeros((1, 2))
        fric = np.zeros(1)
        tors = np.zeros(1)
    else:
        th = 2.0 * np.pi * np.arange(n_edges) / n_edges
        dirs = np.stack([np.cos(th), np.sin(th)], axis=1)
        fric = np.full(n_edges, mu)
        tors = np.zeros(n_edges)
    if soft and convention == "graspit" and torsional_mu > 0:
        m = max(3, int(round(5 * n_edges / 8)))
        extra_d, extra_f, extra_t = [], [], []
        for phi, count in ((np.pi / 2, 1), (np.pi / 4, m), (-np.pi / 4, m), (-np.pi / 2, 1)):
            th = 2.0 * np.pi * np.arange(count) / count
            extra_d.append(np.stack([np.cos(th), np.sin(th)], axis=1))
            extra_f.append(np.full(count, mu * np.cos(phi)))
            extra_t.append(np.full(count, torsional_mu * np.sin(phi)))
        dirs = np.concatenate([dirs] + extra_d)
        fric = np.concatenate([fric] + extra_f)
        tors = np.concatenate([tors] + extra_t)
    c = dirs[:, 0, None, None] * t1[None] + dirs[:, 1, None, None] * t2[None]  # (m, n, 3)
    f = n[None] + fric[:, None, None] * c
    tq = (cross(r[None], f) + tors[:, None, None] * n[None]) * torque_scale
    w = np.concatenate([f, tq], axis=2).transpose(1, 0, 2)  # (n, m, 6)
    if soft and convention == "dexnet" and torsional_mu > 0:
        pure = np.zeros((len(n), 2, 6))
        pure[:, 0, 3:] = torsional_mu * torque_scale * n
        pure[:, 1, 3:] = -torsional_mu * torque_scale * n
        w = np.concatenate([w, pure], axis=1)
    return np.ascontiguousarray(w)


def per_contact(mu, soft, torsional_mu, n_contacts: int):
    """``(mu, soft, torsional_mu)`` as ``(n,)`` arrays when any is given per contact, else
    None (the scalar path, unchanged). ``torsional_mu`` entries may be NaN (the default)."""
    if np.ndim(mu) == 0 and np.ndim(soft) == 0 and np.ndim(torsional_mu) == 0:
        return None
    out = []
    for name, v in (("mu", mu), ("soft", soft), ("torsional_mu", torsional_mu)):
        a = np.asarray(np.nan if v is None else v)
        if a.ndim not in (0, 1) or (a.ndim == 1 and len(a) != n_contacts):
            raise GraspInputError(
                f"{name} must be a scalar or have shape ({n_contacts},) (one per contact), "
                f"got shape {a.shape}"
            )
        out.append(np.broadcast_to(a, (n_contacts,)))
    mu_a = out[0].astype(np.float64)
    if not np.all(np.isfinite(mu_a)) or np.any(mu_a < 0):
        raise GraspError("mu must be finite and >= 0 for every contact")
    soft_a = out[1].astype(bool)
    tmu_a = out[2].astype(np.float64)
    if np.any(tmu_a < 0) or np.any(np.isinf(tmu_a)):
        raise GraspError("torsional_mu must be finite and >= 0 for every contact")
    return mu_a, soft_a, tmu_a


def mixed_wrench_sets(prep, per, tangents) -> list[np.ndarray]:
    """Per-contact wrench sets (a list: soft contacts have more edges) when friction, soft
    fingers or torsion differ between contacts: each group of contacts sharing one
    ``(mu, soft, torsional_mu)`` goes through :func:`contact_wrench_sets`."""
    p, n, c, ts, _, n_edges, _, convention, _, _, _, n_contacts = prep
    mu_a, soft_a, tmu_a = per
    tangents = None if tangents is None else as_points(tangents, "tangents")
    sets: list = [None] * n_contacts
    keys = np.stack([mu_a, soft_a.astype(np.float64), tmu_a], axis=1)
    for key in np.unique(keys, axis=0):
        idx = np.flatnonzero(np.all((keys == key) | (np.isnan(keys) & np.isnan(key)), axis=1))
        mu_g, soft_g, tmu_g = float(key[0]), bool(key[1]), key[2]
        if math.isnan(tmu_g):
            tmu_g = default_torsional_mu(mu_g, convention)
        t = None if tangents is None else tangents[idx]
        W = contact_wrench_sets(
            p[idx], n[idx], c, ts, mu_g, n_edges, convention, soft_g, float(tmu_g), t
        )
        for j, i in enumerate(idx):
            sets[i] = W[j]
    return sets


def default_torsional_mu(mu: float, convention: str) -> float:
    """Soft-finger torsion coefficient (metres) for friction ``mu`` (module docstring)."""
    if convention == "graspit":
        return mu * 8.0 * SOFT_PATCH_RADIUS / 15.0
    return math.pi * SOFT_PATCH_RADIUS**2 * mu
