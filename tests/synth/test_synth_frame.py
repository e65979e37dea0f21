"""Physics of rendered frames: LiDAR vs boxes, stereo photo-consistency, labels vs geometry, calibration,
semantic maps, determinism, KITTI-like rig and difficulty proportions."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry.boxes import alpha_from_ry, corners_3d, points_in_boxes
from pipeline.geometry.frames import image_to_rect, rect_to_image, stereo_baseline, velo_to_rect
from pipeline.synth.camera import sample_rig
from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import SynthFrame, build_scene, frame_rng, near_cars_of, render_frame
from pipeline.synth.labels import difficulty


def _bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 3) colours of an (H, W, 3) image at sub-pixel (u, v) positions (pixel centres at integers)."""
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fu, fv = (uv[:, 0] - u0)[:, None], (uv[:, 1] - v0)[:, None]
    im = img.astype(np.float64)
    return ((1 - fu) * (1 - fv) * im[v0, u0] + fu * (1 - fv) * im[v0, u0 + 1]
            + (1 - fu) * fv * im[v0 + 1, u0] + fu * fv * im[v0 + 1, u0 + 1])  # fmt: skip


def _rect_points(frame: SynthFrame) -> np.ndarray:
    return velo_to_rect(frame.velodyne, frame.calib)


def _labelled(frame: SynthFrame) -> np.ndarray:
    return np.nonzero(frame.labels.type != "DontCare")[0]


def test_lidar_points_lie_in_the_boxes_of_visible_near_objects(frames_half: list[SynthFrame]) -> None:
    checked = 0
    for f in frames_half:
        pts = _rect_points(f)
        boxes = f.labels.boxes()
        for r in _labelled(f):
            oid = f.label_info.object_id[r]
            own = f.lidar_instance == oid
            if boxes[r, 5] > 35 or own.sum() < 20:
                continue
            grown = boxes[r : r + 1].copy()
            grown[0, :3] += 0.2  # 10 cm each side: 5 sigma of the 2 cm range noise
            grown[0, 4] += 0.1
            assert points_in_boxes(pts[own], grown)[:, 0].mean() > 0.995
            # and the box region (above the road surface) holds the object's own points
            core = boxes[r : r + 1].copy()
            core[0, 0] -= 0.1
            core[0, 4] -= 0.1
            inside = points_in_boxes(pts, core)[:, 0]
            assert (f.lidar_instance[inside] == oid).mean() > 0.95
            checked += 1
    assert checked >= 4


def test_left_and_right_agree_at_lidar_projections(frames_half: list[SynthFrame]) -> None:
    for f in frames_half:
        pts = _rect_points(f)
        uv2, d2 = rect_to_image(pts, f.calib.P2)
        uv3, d3 = rect_to_image(pts, f.calib.P3)
        h, w = f.image_2.shape[:2]
        shift = 6.0
        ok = (d2 > 2) & (d3 > 2)
        ok &= np.all((uv2 >= 0) & (uv2 < [w - 1, h - 1]), axis=1)
        ok &= np.all((uv3 >= 0) & (uv3 < [w - 1 - shift, h - 1]), axis=1)
        i2, i3 = np.rint(uv2[ok]).astype(int), np.rint(uv3[ok]).astype(int)
        # points seen by both cameras (not occluded from either view)
        vis = np.abs(f.depth_2[i2[:, 1], i2[:, 0]] - d2[ok]) < 0.01 * d2[ok] + 0.05
        vis &= np.abs(f.depth_3[i3[:, 1], i3[:, 0]] - d3[ok]) < 0.01 * d3[ok] + 0.05
        assert vis.sum() > 5000
        left = _bilinear(f.image_2, uv2[ok][vis])
        right = _bilinear(f.image_3, uv3[ok][vis])
        shifted = _bilinear(f.image_3, uv3[ok][vis] + [shift, 0])
        same = np.abs(left - right).mean()
        assert same < 5.0  # noise (2 levels), exposure difference (<= 4 %), sub-pixel texture
        assert np.abs(left - shifted).mean() > 2 * same


def test_views_differ_where_occlusion_differs(frames_half: list[SynthFrame]) -> None:
    # Left-image pixels whose 3D point is hidden from the right camera exist (occlusions are per view).
    f = frames_half[0]
    v, u = np.nonzero(f.depth_2 > 0)
    x, y, z = image_to_rect(u.astype(float), v.astype(float), f.depth_2[v, u].astype(float), f.calib.P2)
    uv3, d3 = rect_to_image(np.column_stack([x, y, z]), f.calib.P3)
    h, w = f.depth_3.shape
    inside = np.all((uv3 >= 0) & (uv3 < [w - 0.5, h - 0.5]), axis=1)
    j = np.rint(uv3[inside]).astype(int)
    seen = f.depth_3[j[:, 1], j[:, 0]]
    agree = np.abs(seen - d3[inside]) < 0.02 * d3[inside] + 0.05
    assert agree.mean() > 0.9  # the calibration describes the render: most points reproject exactly
    assert (seen < 0.8 * d3[inside]).sum() > 50  # but some are occluded in the right view


def test_lidar_depth_matches_the_left_render(frames_half: list[SynthFrame]) -> None:
    # Re-projection of known 3D points: LiDAR hits, mapped with the frame's calibration, land on pixels
    # whose rendered depth equals theirs.
    for f in frames_half:
        uv, d = rect_to_image(_rect_points(f), f.calib.P2)
        h, w = f.depth_2.shape
        ok = (d > 2) & np.all((uv >= 0) & (uv < [w - 0.5, h - 0.5]), axis=1)
        i = np.rint(uv[ok]).astype(int)
        rel = np.abs(f.depth_2[i[:, 1], i[:, 0]] - d[ok]) / d[ok]
        assert np.median(rel) < 0.005
        assert np.mean(rel < 0.02) > 0.85


def test_ground_returns_lie_on_the_written_plane(frames_half: list[SynthFrame]) -> None:
    f = frames_half[1]
    pts = _rect_points(f)
    dist = pts @ f.plane[:3] + f.plane[3]
    near_ground = np.abs(dist) < 0.1
    assert near_ground.mean() > 0.3
    assert abs(np.median(dist[near_ground])) < 0.01
    velo_height = f.plane[3] + f.plane[:3] @ velo_to_rect(np.zeros((1, 3)), f.calib)[0]
    assert 1.6 < velo_height < 1.86  # the Velodyne sits about 1.73 m above the road


def test_2d_boxes_agree_with_projected_3d_boxes(frames_half: list[SynthFrame]) -> None:
    ious = []
    for f in frames_half:
        lab = f.labels
        for r in _labelled(f):
            if lab.type[r] not in ("Car", "Van") or lab.truncated[r] > 0 or lab.occluded[r] > 0:
                continue
            uv, _ = rect_to_image(corners_3d(lab.boxes()[r : r + 1])[0], f.calib.P2)
            proj = np.array([*uv.min(0), *uv.max(0)])
            box = lab.bbox[r]
            inter = np.prod(np.clip(np.minimum(proj[2:], box[2:]) - np.maximum(proj[:2], box[:2]), 0, None))
            union = np.prod(proj[2:] - proj[:2]) + np.prod(box[2:] - box[:2]) - inter
            ious.append(inter / union)
            assert np.all(box[:2] >= proj[:2] - 1) and np.all(box[2:] <= proj[2:] + 1)  # inside the 3D box
    assert len(ious) >= 4
    assert np.min(ious) > 0.7 and np.median(ious) > 0.82


def test_label_fields_follow_kitti_conventions(frames_half: list[SynthFrame], half_config: SynthConfig) -> None:
    for f in frames_half:
        lab, h, w = f.labels, *f.image_2.shape[:2]
        real = lab.type != "DontCare"
        np.testing.assert_allclose(
            lab.alpha[real], alpha_from_ry(lab.rotation_y[real], lab.location[real, 0], lab.location[real, 2]),
            atol=1e-5,
        )
        assert np.all(lab.bbox[:, 0] >= 0) and np.all(lab.bbox[:, 2] <= w - 1) and np.all(lab.bbox[:, 3] <= h - 1)
        assert np.all(lab.bbox[real, 3] - lab.bbox[real, 1] >= half_config.min_height_px * half_config.scale)
        assert np.all(lab.location[real, 2] <= half_config.label_max_distance)
        assert set(lab.occluded[real]) <= {0, 1, 2} and np.all(lab.truncated[real] <= 1)
        cut = real & (lab.truncated > 0.05)  # truncated objects reach the image border
        at_border = (lab.bbox[:, 0] <= 0.5) | (lab.bbox[:, 2] >= w - 1.5) | (lab.bbox[:, 3] >= h - 1.5)
        assert np.all(at_border[cut])
        assert np.all(lab.type[~real] == "DontCare") and np.all(lab.location[~real] == -1000)


def test_semantic_maps_use_cityscapes_train_ids(frames_half: list[SynthFrame]) -> None:
    allowed = {0, 1, 2, 3, 5, 8, 9, 10, 11, 12, 13, 14, 18, 255}
    saw_cyclist = False
    for f in frames_half:
        assert set(np.unique(f.semantic)) <= allowed
        assert {0, 10, 13} <= set(np.unique(f.semantic))  # road, sky, cars in every street scene
        for obj in f.scene.objects:
            classes = set(np.unique(f.semantic[f.instance == obj.id]))
            if not classes:
                continue
            expected = {"Car": {13}, "Van": {13}, "Truck": {14}, "Pedestrian": {11}, "Cyclist": {12, 18}}[obj.cls]
            assert classes <= expected
            if obj.cls == "Cyclist" and (f.instance == obj.id).sum() > 30:
                assert classes == {12, 18}
                saw_cyclist = True
        assert np.all(f.semantic[f.depth_2 == 0] == 10)  # rays into the sky
    assert saw_cyclist


def test_render_is_deterministic_per_seed_and_index(frames_half: list[SynthFrame], half_config: SynthConfig) -> None:
    again = render_frame(half_config, 1)
    first = frames_half[1]
    for name in ("image_2", "image_3", "velodyne", "semantic", "instance", "depth_2"):
        assert np.array_equal(getattr(again, name), getattr(first, name)), name
    assert np.array_equal(again.labels.numeric(), first.labels.numeric())
    other_seed = render_frame(SynthConfig(seed=half_config.seed + 1, scale=half_config.scale), 1)
    assert not np.array_equal(other_seed.velodyne[:100], first.velodyne[:100])
    assert not np.array_equal(frames_half[0].image_2[:50, :50], first.image_2[:50, :50])


def test_rig_is_kitti_like_and_image_sizes_vary() -> None:
    config = SynthConfig(scale=1.0)
    sizes = set()
    for i in range(40):
        rig = sample_rig(frame_rng(config, i, 0), 1.0)
        calib, w, h = rig.calib, rig.width, rig.height
        sizes.add((w, h))
        assert 1224 <= w <= 1242 and 370 <= h <= 376
        assert 700 < calib.P2[0, 0] < 725 and calib.P2[0, 0] == calib.P3[0, 0]
        assert 0.52 < stereo_baseline(calib) < 0.545
        assert -345 < calib.P3[0, 3] < -325 and 40 < calib.P2[0, 3] < 50
        angle = np.degrees(np.arccos((np.trace(calib.R0_rect) - 1) / 2))
        assert 0.25 < angle < 0.85
        fwd = calib.R0_rect @ calib.Tr_velo_to_cam[:, :3] @ np.array([1.0, 0, 0])  # velo x -> rect z
        assert fwd[2] > 0.999
        centre = velo_to_rect(np.zeros((1, 3)), calib)[0]
        assert -0.3 < centre[2] < -0.24 and -0.1 < centre[1] < -0.05  # behind and above camera 0
    assert len(sizes) >= 3
    half, full = sample_rig(frame_rng(config, 0, 0), 0.5), sample_rig(frame_rng(config, 0, 0), 1.0)
    assert (half.width, half.height) == (round(full.width / 2), round(full.height / 2))
    np.testing.assert_allclose(half.calib.P2[:2], full.calib.P2[:2] / 2)
    assert stereo_baseline(half.calib) == pytest.approx(stereo_baseline(full.calib))
    assert half.half_fov == full.half_fov


def test_scene_does_not_depend_on_the_render_scale() -> None:
    scenes = []
    for scale in (0.5, 1.0):
        config = SynthConfig(seed=2, scale=scale)
        rig = sample_rig(frame_rng(config, 4, 0), scale)
        scenes.append(build_scene(config, frame_rng(config, 4, 1), rig.half_fov))
    a, b = scenes
    assert np.array_equal(a.prims.centre, b.prims.centre) and np.array_equal(a.prims.mat, b.prims.mat)
    assert [o.box.tolist() for o in a.objects] == [o.box.tolist() for o in b.objects]


def test_train_near_cars_add_near_cars_to_train_frames_and_leave_the_others_unchanged() -> None:
    config = SynthConfig(seed=2, n_train=4, n_val=2, scale=0.5, train_near_cars=2, near_distance=7.0)
    plain = SynthConfig(seed=2, n_train=4, n_val=2, scale=0.5)
    assert [near_cars_of(config, i) for i in (0, 3, 4, 5, 6)] == [2, 2, 0, 0, 0]
    added = 0
    for index in range(6):
        half_fov = sample_rig(frame_rng(plain, index, 0), 0.5).half_fov
        base = build_scene(plain, frame_rng(plain, index, 1), half_fov)
        more = build_scene(config, frame_rng(config, index, 1), half_fov, near_cars_of(config, index))
        base_boxes = [o.box.tolist() for o in base.objects]
        more_boxes = [o.box.tolist() for o in more.objects]
        if index >= config.n_train:  # val and test: the same scene, object for object and primitive for primitive
            assert more_boxes == base_boxes and np.array_equal(more.prims.centre, base.prims.centre)
            continue
        # Train: the scene's own objects come first, unchanged; the extra ones are labelled cars in front
        # of the camera at forward distances inside [min_distance, near_distance].
        assert more_boxes[: len(base_boxes)] == base_boxes
        extra = more.objects[len(base.objects) :]
        assert len(extra) <= 2
        for obj in extra:
            assert obj.cls == "Car" and obj.labelled
            assert 1.0 < obj.box[5] < config.near_distance + 1.0  # rect z of the bottom centre (m)
        added += len(extra)
    assert added >= 4  # most tries find free space near the camera


def test_rendered_train_frames_get_the_near_cars_and_val_frames_stay_byte_identical() -> None:
    kw = dict(seed=2, n_train=1, n_val=1, scale=0.25, lidar_azimuth_step_deg=1.0)
    plain, more = SynthConfig(**kw), SynthConfig(**kw, train_near_cars=2)  # type: ignore[arg-type]
    train = [render_frame(c, 0) for c in (plain, more)]
    assert len(train[1].scene.objects) > len(train[0].scene.objects)
    assert not np.array_equal(train[0].image_2, train[1].image_2)
    val = [render_frame(c, 1) for c in (plain, more)]
    assert np.array_equal(val[0].image_2, val[1].image_2) and np.array_equal(val[0].velodyne, val[1].velodyne)


def test_train_near_cars_must_be_a_whole_number() -> None:
    with pytest.raises(ValueError, match="train_near_cars"):
        near_cars_of(SynthConfig(n_train=2, train_near_cars=1.5), 0)  # type: ignore[arg-type]


def test_near_distance_must_lie_inside_the_distance_range() -> None:
    with pytest.raises(ValueError, match="near_distance"):
        SynthConfig(near_distance=3.0)
    with pytest.raises(ValueError, match="near_distance"):
        SynthConfig(near_distance=80.0)


def test_difficulty_levels_have_kitti_like_proportions() -> None:
    # KITTI Car labels are roughly 20-30 % easy, 50-60 % moderate and 70-80 % hard (cumulative).
    config = SynthConfig(seed=3, scale=0.25, lidar_azimuth_step_deg=1.0)
    levels = []
    for i in range(30):
        f = render_frame(config, i)
        cars = f.labels.type == "Car"
        levels.append(difficulty(f.labels, config.scale)[cars])
    lv = np.concatenate(levels)
    easy, moderate, hard = (np.mean((lv >= 0) & (lv <= k)) for k in range(3))
    assert len(lv) > 60
    assert 0.1 < easy < moderate < hard < 0.95
    assert 0.15 < easy < 0.45 and 0.4 < moderate < 0.75 and 0.55 < hard


def test_difficulty_rules_hand_computed() -> None:
    from pipeline.kitti.labels import Labels

    def one(height: float, occ: int, trunc: float) -> Labels:
        return Labels(type=["Car"], truncated=[trunc], occluded=[occ], alpha=[0], bbox=[[0, 100, 50, 100 + height]],
                      dimensions=[[1.5, 1.6, 4]], location=[[0, 1.6, 10]], rotation_y=[0])  # fmt: skip

    assert difficulty(one(40, 0, 0.15))[0] == 0
    assert difficulty(one(39.9, 0, 0.0))[0] == 1
    assert difficulty(one(30, 1, 0.3))[0] == 1
    assert difficulty(one(30, 2, 0.0))[0] == 2
    assert difficulty(one(30, 0, 0.45))[0] == 2
    assert difficulty(one(24, 0, 0.0))[0] == -1
    assert difficulty(one(30, 0, 0.6))[0] == -1
    assert difficulty(one(20, 0, 0.0), scale=0.5)[0] == 0  # thresholds follow the render scale
