"""Point ops: fast versions against their readable references, and hand-computable cases."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.detector import ops


def _cloud(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.random((n, 3)) * np.array([8.0, 2.0, 10.0])).astype(np.float32)


def test_fps_hand_case() -> None:
    p = np.array([[0, 0, 0], [1, 0, 0], [10, 0, 0], [5, 0, 0]], np.float32)
    assert ops.farthest_point_sample_reference(p, 3).tolist() == [0, 2, 3]
    assert ops.farthest_point_sample(p, 3).tolist() == [0, 2, 3]


def test_fps_matches_reference_batched() -> None:
    clouds = np.stack([_cloud(500, 1), _cloud(500, 2)])
    fast = ops.farthest_point_sample(torch.from_numpy(clouds), 64)
    for b in range(2):
        assert fast[b].tolist() == ops.farthest_point_sample_reference(clouds[b], 64).tolist()


def test_ball_query_hand_case() -> None:
    p = np.array([[0, 0, 0], [0.5, 0, 0], [0.05, 0, 0], [3, 0, 0], [0.09, 0, 0]], np.float32)
    c = np.array([[0, 0, 0], [3, 0, 0], [10, 10, 10]], np.float32)
    ref = ops.ball_query_reference(p, c, 0.1, 4)
    # first hits in index order, padded with the first hit; empty -> zeros; d = 0.1 is excluded (strict)
    assert ref.tolist() == [[0, 2, 4, 0], [3, 3, 3, 3], [0, 0, 0, 0]]
    assert ops.ball_query(p, c, 0.1, 4).tolist() == ref.tolist()


def test_ball_query_grid_and_cdist_match_reference() -> None:
    p = _cloud(3000, 3)
    c = p[ops.farthest_point_sample_reference(p, 200)]
    for radius, ns in ((0.2, 8), (0.5, 16), (1.0, 32)):
        ref = ops.ball_query_reference(p, c, radius, ns)
        assert np.array_equal(ops.ball_query(p[None], c[None], radius, ns)[0].numpy(), ref)
        assert np.array_equal(ops.ball_query_cdist(torch.from_numpy(p), torch.from_numpy(c), radius, ns).numpy(), ref)


def test_group_points_matches_reference_and_grads() -> None:
    f = torch.randn(2, 5, 30, requires_grad=True)
    idx = torch.randint(0, 30, (2, 7, 4))
    out = ops.group_points(f, idx)
    assert torch.equal(out, ops.group_points_reference(f.detach(), idx))
    out.sum().backward()
    counts = torch.zeros(2, 30)
    for b in range(2):
        counts[b] = torch.bincount(idx[b].reshape(-1), minlength=30).float()
    assert torch.allclose(f.grad, counts[:, None, :].expand(2, 5, 30))


def test_three_nn_and_interpolate() -> None:
    u = torch.from_numpy(_cloud(300, 4))
    k = torch.from_numpy(_cloud(50, 5))
    d, i = ops.three_nn(u[None], k[None])
    dr, ir = ops.three_nn_reference(u, k)
    assert torch.equal(i[0], ir)
    assert torch.allclose(d[0], dr, atol=1e-5)
    # hand case: a query on a known point takes its feature (weight ~1)
    kn = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]])
    feats = torch.tensor([[[1.0, 2.0, 3.0, 4.0]]])
    d, i = ops.three_nn(kn[:, :1], kn)
    assert torch.allclose(ops.interpolate(feats, d, i), torch.tensor([[[1.0]]]), atol=1e-6)
    # equidistant neighbours: plain mean
    q = torch.tensor([[[10.0, 10.0, 10.0]]])
    kn2 = torch.tensor([[[11.0, 10, 10], [10, 11, 10], [10, 10, 11], [20, 20, 20]]])
    d, i = ops.three_nn(q, kn2)
    assert torch.allclose(ops.interpolate(feats, d, i), torch.tensor([[[2.0]]]), atol=1e-6)
