"""PointNet++ point operations on the CPU: farthest point sampling, ball query, grouping, three-NN.

Shape glossary: B clouds of N points, S sampled centres, K neighbours per centre, C feature channels.
Coordinates are (B, N, 3) float32 metres (any frame: the ops are rigid-motion invariant); features
are channel-first (B, C, N) as in the published PointNet++ CUDA ops.

Semantics follow the published ops (Pointnet2.PyTorch, used by PointRCNN):

* FPS starts at index 0, keeps a running minimum of *squared* distances initialised to 1e10 and
  takes the argmax (first index on ties);
* ball query returns, per centre, the first ``nsample`` point indices *in index order* with
  ``d^2 < r^2`` (strict), pads with the first hit and leaves zeros (point 0) when nothing is within
  the radius;
* three-NN gives the 3 nearest known points with Euclidean distance ``d`` and weights
  ``1 / (d + 1e-8)`` normalised to sum 1.

Each op has a plain ``*_reference`` (readable NumPy / torch) and a fast version (numba; a sorted
cell grid for the ball query; a KD-tree for three-NN) tested against it. Index ops carry no gradient;
:func:`group_points` and :func:`interpolate` are differentiable in the features (torch gather).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from scipy.spatial import cKDTree

# ---------------------------------------------------------------------------------------------------
# Farthest point sampling
# ---------------------------------------------------------------------------------------------------


def farthest_point_sample_reference(xyz: np.ndarray, npoint: int) -> np.ndarray:
    """(N, 3) points -> (npoint,) int64 indices chosen by farthest point sampling, starting at 0."""
    p = np.asarray(xyz, np.float32)
    n = len(p)
    out = np.zeros(npoint, np.int64)
    dist = np.full(n, 1e10, np.float32)
    far = 0
    for i in range(npoint):
        out[i] = far
        d = ((p - p[far]) ** 2).sum(axis=1)
        dist = np.minimum(dist, d)
        far = int(np.argmax(dist))
    return out


@njit(cache=True, nogil=True)
def _fps(p: np.ndarray, npoint: int) -> np.ndarray:  # pragma: no cover - compiled
    n = p.shape[0]
    xs = np.ascontiguousarray(p[:, 0])  # structure of arrays: the inner loop vectorises
    ys = np.ascontiguousarray(p[:, 1])
    zs = np.ascontiguousarray(p[:, 2])
    out = np.zeros(npoint, np.int64)
    dist = np.full(n, np.float32(1e10), np.float32)
    far = 0
    for i in range(npoint):
        out[i] = far
        fx, fy, fz = xs[far], ys[far], zs[far]
        best = np.float32(-1.0)
        best_j = 0
        for j in range(n):
            dx = xs[j] - fx
            dy = ys[j] - fy
            dz = zs[j] - fz
            d = min(dist[j], dx * dx + dy * dy + dz * dz)
            dist[j] = d
            if d > best:
                best = d
                best_j = j
        far = best_j
    return out


def farthest_point_sample(xyz: torch.Tensor | np.ndarray, npoint: int) -> torch.Tensor:
    """(B, N, 3) or (N, 3) points -> (B, npoint) / (npoint,) int64 FPS indices (numba, same picks as the reference).

    ``npoint`` may exceed N only when N > 0; then indices repeat as in the published op.
    """
    arr = xyz.detach().cpu().numpy() if isinstance(xyz, torch.Tensor) else np.asarray(xyz)
    arr = np.ascontiguousarray(arr, np.float32)
    if arr.ndim == 2:
        return torch.from_numpy(_check_fps(arr, npoint))
    return torch.from_numpy(np.stack([_check_fps(a, npoint) for a in arr]))


def _check_fps(p: np.ndarray, npoint: int) -> np.ndarray:
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"farthest point sampling needs (N > 0, 3) points, got {p.shape}")
    return _fps(p, int(npoint))


# ---------------------------------------------------------------------------------------------------
# Ball query
# ---------------------------------------------------------------------------------------------------


def ball_query_reference(xyz: np.ndarray, centres: np.ndarray, radius: float, nsample: int) -> np.ndarray:
    """(N, 3) points, (S, 3) centres -> (S, nsample) int64: first ``nsample`` indices with d^2 < r^2.

    Padded with the first hit; all zeros for a centre with no point within the radius.
    """
    p = np.asarray(xyz, np.float32)
    c = np.asarray(centres, np.float32)
    out = np.zeros((len(c), nsample), np.int64)
    r2 = np.float32(radius) ** 2
    for s in range(len(c)):
        d2 = ((p - c[s]) ** 2).sum(axis=1)
        hits = np.flatnonzero(d2 < r2)[:nsample]
        if len(hits):
            out[s, :] = hits[0]
            out[s, : len(hits)] = hits
    return out


def ball_query_cdist(xyz: torch.Tensor, centres: torch.Tensor, radius: float, nsample: int,
                     chunk: int = 512) -> torch.Tensor:  # fmt: skip
    """Brute-force (chunked squared distances + cumsum rank) ball query of one cloud; the benchmark's baseline.

    (N, 3), (S, 3) -> (S, nsample) int64, same semantics as :func:`ball_query_reference`.
    """
    out = torch.zeros(len(centres), nsample, dtype=torch.int64)
    r2 = float(radius) ** 2
    for s0 in range(0, len(centres), chunk):
        c = centres[s0 : s0 + chunk]
        d2 = ((c[:, None, :] - xyz[None, :, :]) ** 2).sum(-1)
        hit = d2 < r2
        rank = torch.cumsum(hit, dim=1) - 1
        keep = hit & (rank < nsample)
        rows, cols = torch.nonzero(keep, as_tuple=True)
        block = torch.full((len(c), nsample), -1, dtype=torch.int64)
        block[rows, rank[rows, cols]] = cols
        first = block[:, :1].clamp(min=0)
        block = torch.where(block < 0, first, block)
        out[s0 : s0 + chunk] = block
    return out


@njit(cache=True, nogil=True)
def _ball_query_grid(p: np.ndarray, c: np.ndarray, radius: float, nsample: int) -> np.ndarray:  # pragma: no cover
    n = p.shape[0]
    s_count = c.shape[0]
    out = np.zeros((s_count, nsample), np.int64)
    if n == 0:
        return out
    r2 = np.float32(radius) * np.float32(radius)
    inv = 1.0 / radius
    lo = np.empty(3, np.float64)
    for k in range(3):
        lo[k] = min(p[:, k].min(), c[:, k].min()) - radius
    dims = np.empty(3, np.int64)
    for k in range(3):
        dims[k] = int((max(p[:, k].max(), c[:, k].max()) + radius - lo[k]) * inv) + 3
    keys = np.empty(n, np.int64)
    for j in range(n):
        ix = int((p[j, 0] - lo[0]) * inv)
        iy = int((p[j, 1] - lo[1]) * inv)
        iz = int((p[j, 2] - lo[2]) * inv)
        keys[j] = (ix * dims[1] + iy) * dims[2] + iz
    order = np.argsort(keys, kind="mergesort")  # stable: index order within a cell
    sorted_keys = keys[order]
    buf = np.empty(n, np.int64)
    for s in range(s_count):
        cx, cy, cz = c[s, 0], c[s, 1], c[s, 2]
        ix = int((cx - lo[0]) * inv)
        iy = int((cy - lo[1]) * inv)
        iz = int((cz - lo[2]) * inv)
        m = 0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    key = ((ix + dx) * dims[1] + (iy + dy)) * dims[2] + (iz + dz)
                    a = np.searchsorted(sorted_keys, key)
                    while a < n and sorted_keys[a] == key:
                        j = order[a]
                        ddx = p[j, 0] - cx
                        ddy = p[j, 1] - cy
                        ddz = p[j, 2] - cz
                        if ddx * ddx + ddy * ddy + ddz * ddz < r2:
                            buf[m] = j
                            m += 1
                        a += 1
        if m == 0:
            continue
        hits = np.sort(buf[:m])
        take = min(m, nsample)
        for k in range(nsample):
            out[s, k] = hits[k] if k < take else hits[0]
    return out


def ball_query(xyz: torch.Tensor | np.ndarray, centres: torch.Tensor | np.ndarray, radius: float,
               nsample: int) -> torch.Tensor:  # fmt: skip
    """(B, N, 3) points, (B, S, 3) centres (or unbatched) -> (B, S, nsample) int64 (sorted cell grid, numba).

    Cells of edge ``radius``: a centre's hits lie in its 27 neighbouring cells; hits are sorted to keep
    the published "first nsample in index order" semantics.
    """
    p = xyz.detach().cpu().numpy() if isinstance(xyz, torch.Tensor) else np.asarray(xyz)
    c = centres.detach().cpu().numpy() if isinstance(centres, torch.Tensor) else np.asarray(centres)
    p = np.ascontiguousarray(p, np.float32)
    c = np.ascontiguousarray(c, np.float32)
    if not radius > 0:
        raise ValueError(f"ball query radius must be > 0, got {radius}")
    if p.ndim == 2:
        return torch.from_numpy(_ball_query_grid(p, c, float(radius), int(nsample)))
    return torch.from_numpy(np.stack([_ball_query_grid(a, b, float(radius), int(nsample)) for a, b in zip(p, c)]))


# ---------------------------------------------------------------------------------------------------
# Grouping and gathering (differentiable in the features)
# ---------------------------------------------------------------------------------------------------


def gather_points(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, C, N) features, (B, S) indices -> (B, C, S)."""
    b, c, _ = features.shape
    return torch.gather(features, 2, idx[:, None, :].expand(b, c, idx.shape[1]))


def group_points(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, C, N) features, (B, S, K) indices -> (B, C, S, K) grouped features."""
    b, c, _ = features.shape
    s, k = idx.shape[1], idx.shape[2]
    flat = idx.reshape(b, 1, s * k).expand(b, c, s * k)
    return torch.gather(features, 2, flat).reshape(b, c, s, k)


def group_last(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Channel-last grouping: (B, N, C) features, (B, ...) indices -> (B, ..., C) (one index_select)."""
    b, n, c = features.shape
    offset = (torch.arange(b, device=idx.device) * n).reshape((b,) + (1,) * (idx.dim() - 1))
    return features.reshape(b * n, c)[(idx + offset).reshape(-1)].reshape(*idx.shape, c)


def interpolate_last(known_features: torch.Tensor, dist: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Channel-last :func:`interpolate`: (B, m, C) features, (B, n, 3) distances and indices -> (B, n, C)."""
    w = 1.0 / (dist + 1e-8)
    w = (w / w.sum(dim=2, keepdim=True)).to(known_features.dtype)
    return (group_last(known_features, idx) * w[..., None]).sum(2)


def group_points_reference(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Loop version of :func:`group_points`."""
    out = torch.zeros(features.shape[0], features.shape[1], idx.shape[1], idx.shape[2], dtype=features.dtype)
    for bi in range(features.shape[0]):
        for s in range(idx.shape[1]):
            out[bi, :, s, :] = features[bi][:, idx[bi, s]]
    return out


# ---------------------------------------------------------------------------------------------------
# Three nearest neighbours and inverse-distance interpolation
# ---------------------------------------------------------------------------------------------------


def three_nn_reference(unknown: torch.Tensor, known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 3) query points, (m >= 3, 3) known points -> (n, 3) distances (m) and (n, 3) int64 indices."""
    d2 = ((unknown[:, None, :] - known[None, :, :]) ** 2).sum(-1)
    val, idx = torch.topk(d2, 3, dim=1, largest=False)
    return val.clamp(min=0).sqrt(), idx


def three_nn(unknown: torch.Tensor, known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, n, 3), (B, m, 3) -> (B, n, 3) Euclidean distances and (B, n, 3) int64 indices (KD-tree)."""
    dists, idxs = [], []
    for u, k in zip(unknown.detach().cpu().numpy(), known.detach().cpu().numpy()):
        if len(k) < 3:
            raise ValueError(f"three-NN needs at least 3 known points, got {len(k)}")
        d, i = cKDTree(k.astype(np.float64)).query(u.astype(np.float64), k=3)
        dists.append(d.astype(np.float32))
        idxs.append(i.astype(np.int64))
    return torch.from_numpy(np.stack(dists)), torch.from_numpy(np.stack(idxs))


def interpolate(known_features: torch.Tensor, dist: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, C, m) features, (B, n, 3) distances and indices -> (B, C, n) inverse-distance weighted mean."""
    w = 1.0 / (dist + 1e-8)
    w = w / w.sum(dim=2, keepdim=True)
    grouped = group_points(known_features, idx)  # (B, C, n, 3)
    return (grouped * w[:, None, :, :].to(grouped.dtype)).sum(-1)
