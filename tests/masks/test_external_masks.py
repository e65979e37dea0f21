"""External label maps (Cityscapes train ids) -> instance masks with the paper's cyclist rule, on hand-made maps."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from pipeline.kitti.calib import Calibration
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.images import write_label_map
from pipeline.kitti.labels import CLASSES
from pipeline.masks.external import (
    BICYCLE,
    BUS,
    CAR,
    PERSON,
    RIDER,
    ROAD,
    TRUCK,
    ExternalMaskOptions,
    build_external_masks,
    check_label_map,
    fuse_cyclists,
    masks_from_label_map,
)
from pipeline.store import FRAMES, MASKS, StoreReader, StoreWriter

SKY = 10


def _map(shape: tuple[int, int] = (40, 60)) -> np.ndarray:
    return np.full(shape, SKY, np.uint8)


def test_rider_on_a_bicycle_is_one_cyclist() -> None:
    lab = _map()
    lab[5:20, 20:26] = RIDER
    lab[20:32, 14:32] = BICYCLE  # directly under the rider
    m = masks_from_label_map(lab, ExternalMaskOptions(dilation=3, min_area=1))
    assert m.names == ["Cyclist"]
    assert set(np.unique(m.instance[lab == RIDER])) == {1}
    assert set(np.unique(m.instance[lab == BICYCLE])) == {1}
    assert (m.instance > 0).sum() == (lab == RIDER).sum() + (lab == BICYCLE).sum()


def test_parked_bicycle_is_dropped_and_a_lone_rider_stays() -> None:
    lab = _map()
    lab[5:15, 2:6] = RIDER
    lab[25:35, 40:58] = BICYCLE  # far from the rider
    m = masks_from_label_map(lab, ExternalMaskOptions(dilation=5, min_area=1))
    assert m.names == ["Cyclist"]
    assert (m.instance[lab == BICYCLE] == 0).all()
    assert (m.instance[lab == RIDER] == 1).all()


def test_dilation_decides_whether_a_gap_is_bridged() -> None:
    lab = _map()
    lab[5:20, 20:26] = RIDER
    lab[22:32, 14:32] = BICYCLE  # a 2-pixel gap under the rider
    apart = masks_from_label_map(lab, ExternalMaskOptions(dilation=3, min_area=1))  # grows 1 px: no contact
    joined = masks_from_label_map(lab, ExternalMaskOptions(dilation=7, min_area=1))  # grows 3 px: contact
    assert (apart.instance[lab == BICYCLE] == 0).all()
    assert (joined.instance[lab == BICYCLE] == 1).all()


def test_two_riders_touching_one_bicycle_split_it() -> None:
    lab = _map()
    lab[5:20, 10:16] = RIDER
    lab[5:20, 40:46] = RIDER
    lab[20:30, 5:52] = BICYCLE  # one component under both riders (two bicycles side by side)
    cyc = fuse_cyclists(lab == RIDER, lab == BICYCLE, dilation=3)
    assert cyc.max() == 2
    bike = lab == BICYCLE
    assert (cyc[bike] > 0).all()  # every bicycle pixel is kept, by one of the two
    left, right = cyc[5:20, 10:16], cyc[5:20, 40:46]
    assert (left == left[0, 0]).all() and (right == right[0, 0]).all() and left[0, 0] != right[0, 0]
    # the split follows the nearest rider: left part to the left rider
    assert cyc[25, 6] == left[0, 0] and cyc[25, 50] == right[0, 0]
    m = masks_from_label_map(lab, ExternalMaskOptions(dilation=3, min_area=1))
    assert m.names == ["Cyclist", "Cyclist"]


def test_other_classes_and_road() -> None:
    lab = _map()
    lab[30:40, :] = ROAD
    lab[2:10, 2:6] = PERSON
    lab[2:10, 10:20] = CAR
    lab[2:10, 25:35] = TRUCK
    lab[2:10, 40:50] = BUS
    lab[12:14, 12:14] = PERSON  # 4 pixels: below min_area
    m = masks_from_label_map(lab, ExternalMaskOptions(min_area=5))
    assert sorted(m.names) == ["Car", "Pedestrian", "Truck", "Truck"]
    assert (m.instance[12:14, 12:14] == 0).all()
    assert m.road.sum() == 600 and m.road[30:40].all()
    assert m.names[int(m.instance[5, 3]) - 1] == "Pedestrian" and m.names[int(m.instance[5, 45]) - 1] == "Truck"


def test_bad_label_maps_name_the_file_and_frame() -> None:
    lab = _map()
    with pytest.raises(KittiFormatError, match=r"frame 000007: x/000007.png: label map is 40x60 but the left image is 40x61"):
        check_label_map(lab, "x/000007.png", (40, 61), "000007")
    lab[0, 0] = 30
    with pytest.raises(KittiFormatError, match=r"ids \[30\] outside the Cityscapes train-id table"):
        check_label_map(lab, "x/000007.png", (40, 60), "000007")
    lab[0, 0] = 255  # unlabelled is fine
    check_label_map(lab, "x/000007.png", (40, 60), "000007")
    err = KittiFormatError("x/000007.png", "problem", frame="000007")
    assert str(pickle.loads(pickle.dumps(err))) == str(err)


def _frames_store(path: Path, ids: dict[str, list[str]], shape: tuple[int, int]) -> None:
    p2 = np.array([[100.0, 0, 30, 5], [0, 100, 20, 0], [0, 0, 1, 0]])
    p3 = p2.copy()
    p3[0, 3] = 5 - 100 * 0.5
    eye = np.hstack([np.eye(3), np.zeros((3, 1))])
    calib = Calibration(P0=eye, P1=eye, P2=p2, P3=p3, R0_rect=np.eye(3), Tr_velo_to_cam=eye, Tr_imu_to_velo=eye)
    with StoreWriter(path, FRAMES, producer="test", attrs={"classes": list(CLASSES)}) as store:
        for split, frames in ids.items():
            w = store.split(split, frames, map_shape=shape)
            for i in range(len(frames)):
                img = np.zeros((*shape, 3), np.uint8)
                w.write(i, left=img, right=img, calib=calib.as_array(), lidar=np.zeros((0, 4), np.float32))


def test_build_store_from_a_folder(tmp_path: Path) -> None:
    ids = {"train": ["000000"], "val": ["000001"]}
    _frames_store(tmp_path / "frames.zarr", ids, (40, 60))
    maps = tmp_path / "semantic"
    maps.mkdir()
    lab = _map()
    lab[5:20, 20:26] = RIDER
    lab[20:32, 14:32] = BICYCLE
    lab[30:40, 40:60] = CAR
    write_label_map(maps / "000000.png", lab)
    write_label_map(maps / "000001.png", _map())
    out = tmp_path / "masks.zarr"
    summary = build_external_masks(maps, tmp_path / "frames.zarr", out, list(CLASSES), ExternalMaskOptions(dilation=3),
                                   ["train", "val"], progress=False)  # fmt: skip
    assert summary["instances"] == {"train": {"Cyclist": 1, "Car": 1}, "val": {}}
    store = StoreReader(out, MASKS)
    assert store.attrs["source"] == "external"
    tr = store.split("train")
    types = [CLASSES[int(t)] for t in tr.ragged("instances", 0, "type")]
    assert types == ["Cyclist", "Car"] and tr.map("road", 0).sum() == 0
    assert (tr.ragged("instances", 0, "label_index") == -1).all()
    # a missing map fails before any work, naming the file and the frame
    (maps / "000001.png").unlink()
    with pytest.raises(KittiFormatError, match=r"frame 000001: .*000001.png: no label map"):
        build_external_masks(maps, tmp_path / "frames.zarr", out, list(CLASSES), ExternalMaskOptions(), ["train", "val"],
                             progress=False)  # fmt: skip
    # a map of the wrong size names frame and file
    write_label_map(maps / "000001.png", _map((40, 59)))
    with pytest.raises(KittiFormatError, match=r"frame 000001: .*000001.png: label map is 40x59"):
        build_external_masks(maps, tmp_path / "frames.zarr", out, list(CLASSES), ExternalMaskOptions(), ["train", "val"],
                             progress=False)  # fmt: skip
