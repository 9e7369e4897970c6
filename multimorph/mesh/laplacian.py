"""Sparse operators of a triangle mesh: cotangent Laplacian, lumped mass, graph adjacency."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .measure import corner_products, face_areas  # face_areas (m,), re-exported: laplacian.face_areas


def cotangents(V, F, return_areas: bool = False):
    """cot of the angle at each corner, (m, 3); column k is the angle at F[:, k]. With
    return_areas, also the face areas (m,). cot = (u·v)/|u×v| over the corner's two edges
    (`measure.corner_products`); a degenerate face gets large finite values, not inf."""
    dots, two_area = corner_products(V, F)
    cot = dots / np.maximum(two_area, 1e-300)[:, None]
    return (cot, 0.5 * two_area) if return_areas else cot


def cotan_laplacian(V, F, cot=None) -> sp.csr_matrix:
    """The cotangent Laplacian L, (n, n), positive semi-definite: L = D − W with
    W_ij = (cot α_ij + cot β_ij) / 2 over the two angles opposite edge ij."""
    if cot is None:
        cot = cotangents(V, F)
    n = len(V)
    # the angle at corner k is opposite the edge (k+1, k+2)
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    W = sp.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
    W = W + W.T
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def vertex_areas(V, F, areas=None) -> np.ndarray:
    """Barycentric (lumped) vertex areas, (n,): a third of the area of every incident face."""
    if areas is None:
        areas = face_areas(V, F)
    return np.bincount(F.ravel(), weights=np.repeat(areas / 3.0, 3), minlength=len(V))


def mass_matrix(V, F) -> sp.dia_matrix:
    """Lumped (diagonal) mass matrix, (n, n)."""
    return sp.diags(vertex_areas(V, F))


def adjacency(F, n) -> sp.csr_matrix:
    """Vertex adjacency, (n, n), 1 where an edge joins two vertices."""
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A = A + A.T
    A.data[:] = 1.0
    return A
