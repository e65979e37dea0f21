"""Ray casting: numba intersections vs the numpy reference, hand-computed hits, and culling that never
misses a hit (camera screen rectangles, LiDAR angular tiles) -- both checked against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.synth.camera import sample_rig
from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import build_scene, frame_rng
from pipeline.synth.lidar import LidarPose, SweepGrid, angular_tiles
from pipeline.synth.primitives import (
    KIND_BOX,
    KIND_CYLINDER,
    KIND_ELLIPSOID,
    KIND_PLANE,
    N_MAT,
    PrimitiveBuilder,
    hit_local,
    intersect_reference,
    normal_local,
)  # fmt: skip
from pipeline.synth.raycast import PinholeCamera, cast_camera, cast_rays, screen_rects


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _single(kind: int, rot: np.ndarray, centre: np.ndarray, half: np.ndarray) -> PrimitiveBuilder:
    b = PrimitiveBuilder()
    b.add(kind, rot, centre, half, 1, 0, np.zeros(N_MAT))
    return b


@pytest.mark.parametrize("kind", [KIND_PLANE, KIND_BOX, KIND_ELLIPSOID, KIND_CYLINDER])
def test_numba_hits_match_numpy_reference(kind: int) -> None:
    rng = np.random.default_rng(kind)
    for _ in range(5):
        rot, centre, half = _random_rotation(rng), rng.normal(0, 1, 3) + [0, 0, 6], rng.uniform(0.3, 2, 3)
        prims = _single(kind, rot, centre, half).build()
        origin = np.zeros(3)
        dirs = rng.normal(0, 0.3, (400, 3)) + (centre / np.linalg.norm(centre))
        t_ref, _ = intersect_reference(prims, origin, dirs, tnear=0.05)
        lo = (origin - centre) @ rot
        for d, t_expected in zip(dirs, t_ref):
            ld = d @ rot
            t = hit_local(kind, *half, *lo, *ld, 0.05)
            assert (np.isinf(t) and np.isinf(t_expected)) or abs(t - t_expected) < 1e-9 * max(1.0, abs(t_expected))
        assert np.isfinite(t_ref).sum() > 20  # the rays do hit


def test_hand_computed_hits() -> None:
    # unit cube centred at z = 5: entered at z = 4; sphere of radius 1: t = 4; plane y = 1.65 along (0,1,1)
    assert hit_local(KIND_BOX, 1.0, 1.0, 1.0, 0.0, 0.0, -5.0, 0.0, 0.0, 1.0, 0.05) == pytest.approx(4.0)
    assert hit_local(KIND_ELLIPSOID, 1.0, 1.0, 1.0, 0.0, 0.0, -5.0, 0.0, 0.0, 1.0, 0.05) == pytest.approx(4.0)
    assert hit_local(KIND_PLANE, 1.0, 1.0, 1.0, 0.0, -1.65, 0.0, 0.0, 1.0, 1.0, 0.05) == pytest.approx(1.65)
    # cylinder along z (radius 1, half length 2) seen side-on from x = -5: t = 4; end-on from z = -6: t = 4
    assert hit_local(KIND_CYLINDER, 1.0, 1.0, 2.0, -5.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.05) == pytest.approx(4.0)
    assert hit_local(KIND_CYLINDER, 1.0, 1.0, 2.0, 0.0, 0.0, -6.0, 0.0, 0.0, 1.0, 0.05) == pytest.approx(4.0)
    assert np.isinf(hit_local(KIND_BOX, 1.0, 1.0, 1.0, 0.0, 3.0, -5.0, 0.0, 0.0, 1.0, 0.05))  # passes above


@pytest.mark.parametrize("kind", [KIND_BOX, KIND_ELLIPSOID, KIND_CYLINDER])
def test_normals_are_unit_and_outward(kind: int) -> None:
    rng = np.random.default_rng(3)
    half = np.array([0.5, 1.0, 2.0])
    for _ in range(200):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        t = hit_local(kind, *half, *(-10 * d), *d, 0.05)  # from outside towards the centre
        p = -10 * d + t * d
        n = np.array(normal_local(kind, *half, *p))
        assert abs(np.linalg.norm(n) - 1) < 1e-9
        assert n @ d < 0  # faces the incoming ray


@pytest.fixture(scope="module")
def small_scene():  # type: ignore[no-untyped-def]
    config = SynthConfig(seed=11, scale=0.15)
    rig = sample_rig(frame_rng(config, 0, 0), config.scale)
    cam = PinholeCamera.from_projection(rig.calib.P2, rig.width, rig.height)
    return build_scene(config, frame_rng(config, 0, 1), rig.half_fov), cam, rig.calib


def test_camera_cast_equals_brute_force(small_scene) -> None:  # type: ignore[no-untyped-def]
    scene, cam, _ = small_scene
    t, index = cast_camera(scene.prims, cam)
    dirs = cam.directions().reshape(-1, 3)
    t_ref, idx_ref = intersect_reference(scene.prims, cam.centre, dirs, tnear=0.05)
    np.testing.assert_allclose(t.ravel(), t_ref, rtol=1e-9)
    hit = np.isfinite(t_ref)
    assert np.mean(index.ravel()[hit] == idx_ref[hit]) > 0.999  # ties on shared faces may differ
    assert len(np.unique(index)) > 20


def test_screen_rects_contain_every_hit(small_scene) -> None:  # type: ignore[no-untyped-def]
    scene, cam, _ = small_scene
    rects = screen_rects(scene.prims, cam)
    dirs = cam.directions().reshape(-1, 3)
    rows, cols = np.divmod(np.arange(len(dirs)), cam.width)
    for k in range(len(scene.prims)):
        one = PrimitiveBuilder()
        one.add(int(scene.prims.kind[k]), scene.prims.rot[k], scene.prims.centre[k], scene.prims.half[k], 0, 0,
                np.zeros(N_MAT))  # fmt: skip
        t, _ = intersect_reference(one.build(), cam.centre, dirs, tnear=0.05)
        r0, r1, c0, c1 = rects[k]
        hit = np.isfinite(t)
        assert np.all((rows[hit] >= r0) & (rows[hit] < r1) & (cols[hit] >= c0) & (cols[hit] < c1)), k


def test_lidar_tiles_equal_brute_force(small_scene) -> None:  # type: ignore[no-untyped-def]
    scene, _, calib = small_scene
    pose = LidarPose.from_calib(calib)
    grid = SweepGrid.hdl64(1.0, 360.0)  # coarse azimuth keeps the brute force cheap
    dirs = grid.directions() @ pose.rot.T
    t, _ = cast_rays(scene.prims, pose.origin, dirs, angular_tiles(scene.prims, pose, grid))
    t_ref, _ = intersect_reference(scene.prims, pose.origin, dirs.reshape(-1, 3), tnear=0.05)
    np.testing.assert_allclose(t.ravel(), t_ref, rtol=1e-9)
    assert np.isfinite(t).mean() > 0.5


def test_lidar_tiles_wrap_around_the_back(small_scene) -> None:  # type: ignore[no-untyped-def]
    _, _, calib = small_scene
    pose = LidarPose.from_calib(calib)
    # a box straight behind the sensor straddles azimuth +-180 degrees
    behind = pose.origin + pose.rot @ np.array([-8.0, 0.0, 0.0])
    prims = _single(KIND_BOX, pose.rot, behind, np.array([1.0, 2.0, 1.0])).build()
    grid = SweepGrid.hdl64(0.5, 360.0)
    tiles = angular_tiles(prims, pose, grid)
    assert len(tiles) == 2
    dirs = grid.directions() @ pose.rot.T
    t, _ = cast_rays(prims, pose.origin, dirs, tiles)
    t_ref, _ = intersect_reference(prims, pose.origin, dirs.reshape(-1, 3), tnear=0.05)
    np.testing.assert_allclose(t.ravel(), t_ref, rtol=1e-9)
    assert np.isfinite(t).sum() > 50
