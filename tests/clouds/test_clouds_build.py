"""Cloud construction on the hand-built world: foreground kept, ground plane fitted, background dropped,
fallbacks counted, the store and its measurements, LiDAR clouds, bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.clouds.build import (
    CloudsConfig,
    build_clouds,
    foreground_classes,
    group_foreground,
    lidar_cloud,
    region_mask,
    stereo_cloud,
)
from pipeline.clouds.metrics import enlarge_boxes, frame_measurements, moderate
from pipeline.geometry.frames import stereo_baseline
from pipeline.geometry.planes import nominal_plane, plane_angle_deg, plane_distance, plane_height_error
from pipeline.geometry.points import disparity_to_points
from pipeline.store import CLOUDS, StoreError, StoreReader
from tests.clouds.conftest import H, Stores, W, World, clouds_config

PARAMS = clouds_config(camera_height=1.6, min_inliers=50)


def _cloud(world: World, params: CloudsConfig = PARAMS, road: np.ndarray | None = None):
    lookup = np.array([False, True])  # instance 1 (the car) is foreground
    return stereo_cloud(world.disparity, world.confidence, world.instance, lookup, road, world.calib.P2,
                        stereo_baseline(world.calib), params, seed=0)  # fmt: skip


def test_region_below_the_horizon_without_objects(world: World) -> None:
    region = region_mask(world.instance, None, world.calib.P2, PARAMS)
    assert not region[: int(world.calib.P2[1, 2]) + 1].any() and region[41:].any()
    assert not region[world.car].any()
    road = np.zeros((H, W), bool)
    road[90:] = True
    assert region_mask(world.instance, road, world.calib.P2, PARAMS).sum() == road.sum()
    assert region_mask(world.instance, road, world.calib.P2, replace(PARAMS, region="below_horizon")).sum() > road.sum()
    with pytest.raises(ValueError, match="road map"):
        region_mask(world.instance, None, world.calib.P2, replace(PARAMS, region="road"))
    with pytest.raises(ValueError, match="road map"):
        _cloud(world, replace(PARAMS, region="road"))


def test_a_road_map_is_the_fit_region(world: World) -> None:
    road = np.zeros((H, W), bool)
    road[60:, 20:140] = True  # the road itself, below the object on it (rows 50-58)
    with_road = _cloud(world, road=road)
    assert not with_road.fallback and plane_angle_deg(with_road.plane, world.plane) < 0.2
    assert with_road.fit_points <= road.sum()
    nothing = _cloud(world, road=np.zeros((H, W), bool))  # a road map without road: the fit falls back
    assert nothing.fallback and nothing.fit_points == 0


def test_foreground_and_ground_kept_background_dropped(world: World) -> None:
    cloud = _cloud(world)
    assert not cloud.fallback
    assert plane_angle_deg(cloud.plane, world.plane) < 0.2 and plane_height_error(cloud.plane, world.plane) < 0.02
    fg, ground = cloud.values[cloud.kind == 0], cloud.values[cloud.kind == 1]
    assert len(fg) == (world.instance == 1).sum()  # every car pixel (in scope, valid disparity)
    np.testing.assert_allclose(fg[:, 3], 0.95)
    assert np.abs(plane_distance(ground, world.plane)).max() < PARAMS.ground_tau + 0.02
    # the road: (almost) every stereo point of it within scope is kept
    all_pts, _ = disparity_to_points(world.disparity, world.calib.P2, stereo_baseline(world.calib), 1.0, 80.0)
    on_road = np.abs(plane_distance(all_pts, world.plane)) < 0.05
    assert len(ground) >= 0.95 * on_road.sum()
    # the building (z = 30 m) and the object on the road (z = 6 m) are gone
    assert not (np.isclose(cloud.values[:, 2], 30.0, atol=0.05) & (cloud.values[:, 1] < 1.0)).any()
    assert not (np.isclose(ground[:, 2], 6.0, atol=0.05) & (plane_distance(ground, world.plane) > 0.3)).any()
    assert cloud.counts().tolist() == [len(fg), len(ground), len(cloud.values)]


def test_scope_and_depth_limits(world: World) -> None:
    cloud = _cloud(world, replace(PARAMS, z_range=(0.0, 8.0)))
    assert cloud.values[:, 2].max() <= 8.0 and (cloud.kind == 0).sum() == 0  # the car is at 10.5 m
    cloud = _cloud(world, replace(PARAMS, max_depth=10.0))
    assert cloud.values[:, 2].max() <= 10.0 + 0.01


def test_no_disparity_falls_back_to_the_nominal_plane(world: World) -> None:
    world.disparity[:] = 0
    cloud = _cloud(world)
    assert cloud.fallback and cloud.plane.tolist() == nominal_plane(1.6).tolist()
    assert len(cloud.values) == 0 and cloud.counts().tolist() == [0, 0, 0]


def test_a_tilted_fit_falls_back(world: World) -> None:
    cloud = _cloud(world, replace(PARAMS, max_tilt_deg=1.0))  # the world's road is tilted 2 degrees
    assert cloud.fallback and cloud.plane.tolist() == nominal_plane(1.6).tolist()


def test_lidar_cloud(world: World) -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-3, 3, 400), np.full(400, 1.6), rng.uniform(5, 10, 400), rng.uniform(0, 1, 400)])
    behind = np.array([[0.0, 1.6, -5.0, 0.5]])
    car = np.array([[0.0, 0.0, 10.5, 0.9]])  # projects into the car's pixels
    scan = np.vstack([pts, behind, car]).astype(np.float32)
    flat = nominal_plane(1.6)
    params = replace(PARAMS, min_inliers=20)
    region = region_mask(world.instance, None, world.calib.P2, params)
    one = lidar_cloud(scan, world.instance == 1, region, world.calib.P2, params, "one")
    refl = lidar_cloud(scan, world.instance == 1, region, world.calib.P2, params, "reflectance")
    assert not one.fallback and plane_height_error(one.plane, flat) < 0.02
    assert (one.values[:, 3] == 1).all() and (one.kind == 0).sum() == 1
    assert (refl.values[refl.kind == 0, 3] == np.float32(0.9)).all()
    assert (one.values[:, 2] > 0).all()
    with pytest.raises(ValueError, match="lidar channel"):
        lidar_cloud(scan, world.instance == 1, region, world.calib.P2, params, "intensity")


def test_frame_measurements_by_hand(world: World) -> None:
    boxes = world.labels.boxes()
    big = enlarge_boxes(boxes, 0.5)
    np.testing.assert_allclose(big[0, :3], boxes[0, :3] + 1.0)
    assert big[0, 4] == pytest.approx(boxes[0, 4] + 0.5)
    assert moderate(world.labels, 1.0).tolist() == [False]  # 14 px tall < 25 px
    assert moderate(world.labels, 0.5).tolist() == [True]  # 14 px >= 12.5 px
    values = np.array([[0.0, 0.0, 11.0, 1], [1.5, 0.0, 11.0, 1], [9.0, 0.0, 11.0, 1]], np.float32)  # in, margin, out
    m = frame_measurements(values, np.zeros(3, np.uint8), world.plane, False, world.labels, ["Car"], world.plane, 0.5,
                           min_points=1)  # fmt: skip
    assert m["fg_points"] == 3 and m["fg_in_box"] == 2 and m["moderate_boxes"] == 1 and m["moderate_boxes_ok"] == 1
    assert m["angle_deg"] == pytest.approx(0.0) and m["height_m"] == pytest.approx(0.0)
    m = frame_measurements(values, np.zeros(3, np.uint8), world.plane, False, world.labels, ["Pedestrian"], None)
    assert m["fg_in_box"] == 0 and m["moderate_boxes"] == 0 and "angle_deg" not in m
    van = replace(world.labels, type=["Van"])  # a van's points are the car group's foreground, not its boxes
    m = frame_measurements(values, np.zeros(3, np.uint8), world.plane, False, van, ["Car"], None, 0.5,
                           fg_classes=["Car", "Van"])  # fmt: skip
    assert m["fg_in_box"] == 2 and m["moderate_boxes"] == 0


def test_store_and_measurements(stores: Stores) -> None:
    out = stores.frames.parent / "clouds.zarr"
    summary = build_clouds(stores.frames, stores.masks, out, ["Car"], PARAMS, disparity=stores.disparity,
                           height_scale=0.5, progress=False)  # fmt: skip
    assert summary["train"]["plane_fallback_frames"] == 1 and summary["train"]["no_disparity_frames"] == 1
    assert summary["train"]["empty_frames"] == 1
    m = summary["val"]["measurements"]
    assert m["fg_in_box_fraction"] == pytest.approx(1.0) and m["moderate_boxes_with_10_points"] == pytest.approx(1.0)
    assert m["plane_angle_error_deg"]["mean"] < 0.2 and m["plane_fallback_frames"] == 0
    store = StoreReader(out, CLOUDS)
    assert store.attrs["classes"] == ["Car"] and store.attrs["source"] == "stereo"
    val = store.split("val")
    counts = val.frame("counts", 0)
    kind = val.ragged("points", 0, "kind")
    assert counts.tolist() == [int((kind == 0).sum()), int((kind == 1).sum()), len(kind)] and counts[0] > 0
    assert not bool(val.frame("plane_fallback", 0)) and bool(store.split("train").frame("plane_fallback", 1))
    assert len(store.split("train").ragged("points", 1)) == 0
    # a cloud of the pedestrian group of the same frames has ground points only
    ped = build_clouds(stores.frames, stores.masks, out, ["Pedestrian"], PARAMS, disparity=stores.disparity,
                       progress=False)  # fmt: skip
    assert ped["val"]["mean_points"]["foreground"] == 0 and ped["val"]["mean_points"]["ground"] > 0


def test_foreground_classes_include_the_types_trained_as_the_group() -> None:
    assert foreground_classes(["Car"]) == ["Car", "Van"]
    assert foreground_classes(["Pedestrian", "Cyclist"]) == ["Pedestrian", "Cyclist", "Person_sitting"]
    assert foreground_classes(["Cyclist"]) == ["Cyclist"]
    store_classes = ["Car", "Van", "Truck"]
    instance = np.array([[0, 1, 2, 3]], np.uint16)
    types = np.array([0, 1, 2], np.uint8)  # instance 1 a Car, 2 a Van, 3 a Truck
    assert group_foreground(instance, types, store_classes, ["Car"]).tolist() == [[False, True, True, False]]


@pytest.mark.parametrize(("mask_type", "foreground"), [("Van", True), ("Truck", False)])
def test_a_van_mask_is_car_foreground(stores: Stores, tmp_path, mask_type: str, foreground: bool) -> None:
    """The detector trains vans as cars: the car group's clouds keep a van's points (a truck's go)."""
    from pipeline.kitti.labels import CLASSES
    from pipeline.store import MASKS, StoreWriter

    masks = tmp_path / f"masks_{mask_type}.zarr"
    src = StoreReader(stores.masks, MASKS)
    with StoreWriter(masks, MASKS, producer="test", attrs={"classes": list(CLASSES)}) as ms:
        for split, frames in stores.ids.items():
            mw = ms.split(split, frames, map_shape=(H, W))
            for i in range(len(frames)):
                mw.write(i, instance=src.split(split).map("instance", i),
                         instances={"type": np.array([CLASSES.index(mask_type)], np.uint8),
                                    "label_index": np.zeros(1, np.int32), "score": np.ones(1, np.float32)})  # fmt: skip
    out = tmp_path / "clouds.zarr"
    summary = build_clouds(stores.frames, masks, out, ["Car"], PARAMS, disparity=stores.disparity, progress=False)
    assert (summary["val"]["mean_points"]["foreground"] > 0) is foreground
    assert StoreReader(out, CLOUDS).attrs["foreground_classes"] == ["Car", "Van"]


def test_lidar_store(stores: Stores) -> None:
    out = stores.frames.parent / "lidar.zarr"
    summary = build_clouds(stores.frames, stores.masks, out, ["Car"], replace(PARAMS, source="lidar", lidar_channel="one"),
                           progress=False)  # fmt: skip
    assert summary["train"]["frames"] == 2 and StoreReader(out, CLOUDS).attrs["source"] == "lidar"
    with pytest.raises(ValueError, match="disparity store"):
        build_clouds(stores.frames, stores.masks, out, ["Car"], replace(PARAMS, source="stereo"), progress=False)


def test_mismatched_stores_name_the_store_and_frame(stores: Stores, tmp_path) -> None:
    from pipeline.store import DISPARITY, StoreWriter

    bad = tmp_path / "bad_disp.zarr"
    with StoreWriter(bad, DISPARITY, producer="test") as ds:
        for split, frames in {"train": ["000000", "000009"], "val": ["000002"]}.items():
            w = ds.split(split, frames, map_shape=(H, W))
            for i in range(len(frames)):
                w.write(i, disparity=np.zeros((H, W), np.float32), confidence=np.zeros((H, W), np.float32), seconds=0.0)
    with pytest.raises(StoreError, match=r"bad_disp.zarr: disparity split 'train' .*frame 000001 is missing"):
        build_clouds(stores.frames, stores.masks, tmp_path / "c.zarr", ["Car"], PARAMS, disparity=bad, progress=False)


def _depth_gt_store(stores: Stores, path, disparity: np.ndarray):
    """A depth_gt store over the fixture's frames whose every frame has ``disparity`` (dense depth f b / d)."""
    from pipeline.store import DEPTH_GT, StoreWriter

    fu, b = stores.world.calib.P2[0, 0], stereo_baseline(stores.world.calib)
    dense = np.where(disparity > 0, fu * b / np.maximum(disparity, 1e-9), 0).astype(np.float32)
    with StoreWriter(path, DEPTH_GT, producer="test") as gs:
        for split, frames in stores.ids.items():
            w = gs.split(split, frames, map_shape=(H, W))
            for i in range(len(frames)):
                w.write(i, sparse=dense, dense=dense, disparity=disparity, valid=dense > 0, dense_right=dense,
                        disparity_right=disparity)  # fmt: skip
    return path


def test_depth_source_is_the_gt_disparity_with_confidence_one(stores: Stores, tmp_path) -> None:
    """clouds.source=depth: the points of a stereo cloud whose disparity is depth_gt's, 4th channel 1."""
    from pipeline.store import DISPARITY, StoreWriter

    disparity = stores.world.disparity
    gt = _depth_gt_store(stores, tmp_path / "depth_gt.zarr", disparity)
    ones = tmp_path / "ones.zarr"
    with StoreWriter(ones, DISPARITY, producer="test") as ds:
        for split, frames in stores.ids.items():
            w = ds.split(split, frames, map_shape=(H, W))
            for i in range(len(frames)):
                w.write(i, disparity=disparity, confidence=np.ones((H, W), np.float32), seconds=0.0)
    a = build_clouds(stores.frames, stores.masks, tmp_path / "depth.zarr", ["Car"], replace(PARAMS, source="depth"),
                     disparity=gt, progress=False)  # fmt: skip
    b = build_clouds(stores.frames, stores.masks, tmp_path / "stereo.zarr", ["Car"], PARAMS, disparity=ones,
                     progress=False)  # fmt: skip
    assert a["val"]["mean_points"] == b["val"]["mean_points"] and a["train"] == b["train"]
    depth, stereo = StoreReader(tmp_path / "depth.zarr", CLOUDS), StoreReader(tmp_path / "stereo.zarr", CLOUDS)
    assert depth.attrs["source"] == "depth"
    for split, frames in stores.ids.items():
        for i in range(len(frames)):
            pa, pb = depth.split(split).ragged("points", i), stereo.split(split).ragged("points", i)
            np.testing.assert_array_equal(pa, pb)
            assert len(pa) > 0 and (pa[:, 3] == 1.0).all()
    with pytest.raises(ValueError, match="source 'depth' needs"):
        build_clouds(stores.frames, stores.masks, tmp_path / "x.zarr", ["Car"], replace(PARAMS, source="depth"),
                     progress=False)  # fmt: skip


def test_sgbm_store_recovers_a_known_shift_and_feeds_the_clouds(tmp_path) -> None:
    """The SGBM store of a textured pair whose right image is the left shifted by 8 px: disparity 8 where
    SGBM matched (confidence 1), confidence 0 on the no-match left border; source=sgbm builds clouds."""
    from pipeline.eval.sgbm_store import sgbm_store_path, write_sgbm_store
    from pipeline.eval.stereo_baselines import SgbmSettings
    from pipeline.kitti.labels import CLASSES
    from pipeline.store import DISPARITY, FRAMES, MASKS, StoreWriter
    from tests.clouds.conftest import make_calib

    assert sgbm_store_path("data/derived/disparity").as_posix() == "data/derived/disparity_sgbm.zarr"
    rng = np.random.default_rng(3)
    h, w, shift = 48, 96, 8
    texture = rng.integers(0, 256, (h, w + shift, 3), dtype=np.uint8)
    left, right = texture[:, :w], texture[:, shift:]  # left(u) = right(u - shift)
    calib = make_calib()
    ids = {"train": ["000000"], "val": ["000001"]}
    frames, masks = tmp_path / "frames.zarr", tmp_path / "masks.zarr"
    with StoreWriter(frames, FRAMES, producer="test", attrs={"classes": list(CLASSES)}) as fs, \
            StoreWriter(masks, MASKS, producer="test", attrs={"classes": list(CLASSES)}) as ms:  # fmt: skip
        for split, f in ids.items():
            fw, mw = fs.split(split, f, map_shape=(h, w)), ms.split(split, f, map_shape=(h, w))
            fw.write(0, left=np.ascontiguousarray(left), right=np.ascontiguousarray(right), calib=calib.as_array(),
                     lidar=np.zeros((0, 4), np.float32))  # fmt: skip
            instance = np.zeros((h, w), np.uint16)
            instance[10:30, 30:60] = 1
            mw.write(0, instance=instance, instances={"type": np.array([CLASSES.index("Car")], np.uint8),
                                                      "label_index": np.zeros(1, np.int32), "score": np.ones(1, np.float32)})  # fmt: skip
    out = tmp_path / "disparity_sgbm.zarr"
    settings = SgbmSettings(num_disparities=16, block_size=5)
    assert write_sgbm_store(frames, out, settings, progress=False) == {"train": 1, "val": 1}
    store = StoreReader(out, DISPARITY)
    assert store.attrs["method"] == "opencv_sgbm" and store.attrs["settings"]["block_size"] == 5
    d, c = store.split("val").map("disparity", 0), store.split("val").map("confidence", 0)
    matched = c == 1.0
    assert matched[:, 30:].mean() > 0.9 and not matched[:, :shift].any()  # the left border has no match
    assert np.median(np.abs(d[matched] - shift)) < 0.25
    summary = build_clouds(frames, masks, tmp_path / "clouds.zarr", ["Car"], replace(PARAMS, source="sgbm"),
                           disparity=out, progress=False)  # fmt: skip
    pts = StoreReader(tmp_path / "clouds.zarr", CLOUDS).split("val").ragged("points", 0)
    kind = StoreReader(tmp_path / "clouds.zarr", CLOUDS).split("val").ragged("points", 0, "kind")
    assert summary["val"]["frames"] == 1 and (kind == 0).sum() > 0
    fu, b = calib.P2[0, 0], stereo_baseline(calib)
    assert np.median(pts[kind == 0, 2]) == pytest.approx(fu * b / shift, rel=0.05)  # Eq. 1 depth of 8 px
    with pytest.raises(ValueError, match="no split 'test'"):
        write_sgbm_store(frames, tmp_path / "y.zarr", settings, splits=["test"], progress=False)


def test_disparity_noise_models_by_hand() -> None:
    """Per pixel: independent draws of the given spread on valid pixels only; per object: one offset per
    instance, background untouched; a pixel pushed to <= 0 stays invalid."""
    from pipeline.clouds.build import add_disparity_noise

    d = np.full((200, 300), 20.0, np.float32)
    d[:, :10] = 0.0  # invalid
    instance = np.zeros((200, 300), np.uint16)
    instance[50:100, 50:100], instance[120:150, 200:260] = 1, 2
    noisy = add_disparity_noise(d, instance, "pixel", 0.5, np.random.default_rng(0))
    err = (noisy - d)[:, 10:]
    assert abs(err.mean()) < 0.01 and abs(err.std() - 0.5) < 0.01 and (noisy[:, :10] == 0).all()
    obj = add_disparity_noise(d, instance, "object", 2.0, np.random.default_rng(1))
    off1, off2 = obj[50:100, 50:100] - 20.0, obj[120:150, 200:260] - 20.0
    assert np.ptp(off1) == 0 and np.ptp(off2) == 0 and off1[0, 0] != off2[0, 0] and off1[0, 0] != 0
    assert (obj[instance == 0] == d[instance == 0]).all()
    huge = add_disparity_noise(np.full((50, 50), 0.1, np.float32), np.zeros((50, 50), np.uint16), "pixel", 5.0,
                               np.random.default_rng(2))  # fmt: skip
    assert (huge >= 0).all() and (huge == 0).any()
    np.testing.assert_array_equal(add_disparity_noise(d, instance, "none", 1.0, np.random.default_rng(0)), d)


def test_noisy_depth_clouds_are_seeded_and_named(stores: Stores, tmp_path) -> None:
    disparity = stores.world.disparity
    gt = _depth_gt_store(stores, tmp_path / "depth_gt.zarr", disparity)
    noisy = replace(PARAMS, source="depth", depth_noise="pixel", depth_noise_px=1.0)
    for name in ("a", "b"):
        build_clouds(stores.frames, stores.masks, tmp_path / f"{name}.zarr", ["Car"], noisy, disparity=gt, progress=False)
    build_clouds(stores.frames, stores.masks, tmp_path / "clean.zarr", ["Car"], replace(PARAMS, source="depth"),
                 disparity=gt, progress=False)  # fmt: skip
    a, b, clean = (StoreReader(tmp_path / f"{n}.zarr", CLOUDS) for n in ("a", "b", "clean"))
    np.testing.assert_array_equal(a.split("val").ragged("points", 0), b.split("val").ragged("points", 0))
    za, zc = a.split("val").ragged("points", 0)[:, 2], clean.split("val").ragged("points", 0)[:, 2]
    assert len(za) != len(zc) or not np.allclose(za, zc)  # the noise moved the points
    assert a.attrs["depth_noise"] == {"model": "pixel", "sigma_px": 1.0} and "depth_noise" not in clean.attrs
    with pytest.raises(ValueError, match="needs source=depth"):
        replace(PARAMS, depth_noise="pixel", depth_noise_px=1.0)
    with pytest.raises(ValueError, match="depth_noise must be one of"):
        replace(PARAMS, source="depth", depth_noise="gauss", depth_noise_px=1.0)
