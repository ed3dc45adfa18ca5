"""Alpha shapes of 3-D point clouds (Edelsbrunner & Muecke 1994), for workspace volumes.

The alpha shape of a point set S is here the union of the tetrahedra of the Delaunay
tetrahedralisation of S whose circumscribed sphere has a radius below ``alpha``
(the "alpha complex"; what MATLAB's ``alphaShape`` computes, which the thesis used
for table 2.2). ``alpha`` has the unit of the points (m here). As alpha grows the
shape fills up to the convex hull (alpha = inf gives exactly the hull); as alpha
shrinks it falls apart into the points themselves.

Delaunay tetrahedralisation by Qhull (scipy.spatial.Delaunay). Dense clouds can be
thinned first to one point per cube of side ``resolution`` (the first point in each
cube is kept, none is moved); on the thumb workspaces ``resolution = alpha / 4``
lowers the volume by about 0.5 % and makes Qhull three times faster (measured in
``dmocc bench thumb``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

_QHULL = "Qt Qbb Qz Q3 Q5 Q8"  # triangulated output; Q3/Q5/Q8 skip work that Delaunay does not need


def thin(points: np.ndarray, resolution: float) -> np.ndarray:
    """Indices of one point per occupied cube of side ``resolution`` (the first in each)."""
    key = np.floor(np.asarray(points, float) / resolution).astype(np.int64)
    _, index = np.unique(key, axis=0, return_index=True)
    return np.sort(index)


def circumradii(points: np.ndarray, tetrahedra: np.ndarray) -> np.ndarray:
    """Circumscribed-sphere radius of each tetrahedron (inf for flat ones). With edge vectors
    u, v, w from vertex a the centre is a + (|u|^2 v x w + |v|^2 w x u + |w|^2 u x v) / (2 u.(v x w))."""
    s = points[tetrahedra]
    a = s[:, 0]
    u, v, w = s[:, 1] - a, s[:, 2] - a, s[:, 3] - a
    vw = np.cross(v, w)
    det = np.einsum("ij,ij->i", u, vw)
    num = (np.einsum("ij,ij->i", u, u)[:, None] * vw + np.einsum("ij,ij->i", v, v)[:, None] * np.cross(w, u)
           + np.einsum("ij,ij->i", w, w)[:, None] * np.cross(u, v))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.linalg.norm(num, axis=1) / np.abs(2 * det)
    return np.where(np.abs(det) > 0, r, np.inf)


@dataclass(frozen=True)
class AlphaShape:
    """An alpha shape: the points it was built from, the Delaunay tetrahedralisation, and
    which tetrahedra belong to the shape."""

    points: np.ndarray
    alpha: float
    delaunay: Delaunay
    inside: np.ndarray  # bool per Delaunay tetrahedron

    @property
    def tetrahedra(self) -> np.ndarray:
        return self.delaunay.simplices[self.inside]

    @property
    def volume(self) -> float:
        """Volume (unit of the points cubed)."""
        s = self.points[self.tetrahedra]
        return float(np.abs(np.einsum("ij,ij->i", s[:, 1] - s[:, 0],
                                      np.cross(s[:, 2] - s[:, 0], s[:, 3] - s[:, 0]))).sum() / 6)

    def boundary_faces(self) -> np.ndarray:
        """Triangles (vertex indices into ``points``) that bound the shape: faces between one
        of its tetrahedra and a tetrahedron outside it (or the outside of the hull)."""
        simplices, neighbours = self.delaunay.simplices, self.delaunay.neighbors
        faces = []
        for k in range(4):  # face opposite vertex k, shared with neighbours[:, k]
            nb = neighbours[:, k]
            outside = (nb < 0) | ~self.inside[np.maximum(nb, 0)]
            faces.append(np.delete(simplices[self.inside & outside], k, axis=1))
        return np.vstack(faces)

    def contains(self, query: np.ndarray) -> np.ndarray:
        """Whether each query point lies in the shape (bool per point)."""
        simplex = self.delaunay.find_simplex(np.asarray(query, float))
        return (simplex >= 0) & self.inside[np.maximum(simplex, 0)]

    def surface_distance(self, query: np.ndarray, candidates: int = 24) -> np.ndarray:
        """Distance from each query point to the shape's boundary surface (an upper bound:
        the smallest exact point-triangle distance over the boundary triangles incident to
        the ``candidates`` boundary vertices nearest to the point; exact wherever the
        nearest triangle touches one of them, which is the rule on fine meshes)."""
        from scipy.spatial import cKDTree

        q = np.asarray(query, float).reshape(-1, 3)
        faces = self.boundary_faces()
        if len(faces) == 0 or len(q) == 0:
            return np.full(len(q), np.inf)
        vertices = np.unique(faces)
        k = min(candidates, len(vertices))
        near = vertices[cKDTree(self.points[vertices]).query(q, k=k)[1].reshape(len(q), k)]
        # boundary triangles incident to each vertex, as a CSR list
        order = np.argsort(faces.ravel(), kind="stable")
        owner = faces.ravel()[order]
        start = np.searchsorted(owner, np.arange(len(self.points) + 1))
        best = np.full(len(q), np.inf)
        for j in range(k):
            v = near[:, j]
            counts = start[v + 1] - start[v]
            rows = np.repeat(np.arange(len(q)), counts)
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            tri_index = order[np.repeat(start[v], counts) + offsets] // 3
            d = point_triangle_distance(q[rows], self.points[faces[tri_index]])
            np.minimum.at(best, rows, d)
        return best


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Euclidean distance from points ``p`` (n, 3) to triangles ``tri`` (n, 3, 3), pairwise:
    the foot of the perpendicular where it falls inside the triangle, else the nearest
    point of its three edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        foot = p - (np.einsum("ij,ij->i", p - a, n) / nn)[:, None] * n
        inside = np.ones(len(p), bool)
        for u, v in ((a, b), (b, c), (c, a)):  # same side of every edge as the normal says
            inside &= np.einsum("ij,ij->i", np.cross(v - u, foot - u), n) >= 0
    best = np.where(inside & (nn > 0), np.linalg.norm(p - foot, axis=1), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
        t = np.clip(np.einsum("ij,ij->i", p - u, e) / ee, 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (u + t[:, None] * e), axis=1))
    return best


def alpha_shape(points: np.ndarray, alpha: float, resolution: float | None = None) -> AlphaShape:
    """The alpha shape of ``points`` (n x 3) with radius ``alpha`` (``np.inf``: the convex hull),
    optionally thinned first to one point per cube of side ``resolution``."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (n, 3), got shape {pts.shape}")
    if pts.shape[0] < 4 or not np.all(np.isfinite(pts)):
        raise ValueError("an alpha shape needs at least 4 finite points")
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    if resolution is not None:
        pts = pts[thin(pts, resolution)]
    tri = Delaunay(pts, qhull_options=_QHULL)
    inside = circumradii(pts, tri.simplices) < alpha if np.isfinite(alpha) else np.ones(len(tri.simplices), bool)
    return AlphaShape(pts, float(alpha), tri, inside)
