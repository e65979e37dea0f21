"""A hand-built stereo world for the cloud tests: a tilted ground plane, one car, a building, with exact
disparity from ray-plane intersection, and the stores (frames, masks, disparity) and KITTI files it makes."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.clouds.build import CloudsConfig
from pipeline.geometry.frames import image_to_rect
from pipeline.geometry.planes import normalize_plane
from pipeline.kitti.calib import Calibration, write_calib
from pipeline.kitti.images import write_image
from pipeline.kitti.labels import CLASSES, Labels, labels_to_columns, write_labels
from pipeline.kitti.layout import KittiRoot, write_split
from pipeline.store import DISPARITY, FRAMES, MASKS, StoreWriter
from stages.config import load_section

CONF = Path(__file__).resolve().parents[2] / "conf"


def clouds_config(**overrides: object) -> CloudsConfig:
    """The clouds section as conf/clouds/stereo.yaml declares it (the code holds no defaults), with overrides."""
    section = yaml.safe_load((CONF / "clouds" / "stereo.yaml").read_text())
    return replace(load_section({"clouds": section}, "clouds", CloudsConfig), **overrides)  # type: ignore[arg-type]


H, W = 100, 160
FU, CU, CV, BASELINE = 100.0, 80.0, 40.0, 0.54


def make_calib() -> Calibration:
    p2 = np.array([[FU, 0, CU, FU * 0.06], [0, FU, CV, -0.3], [0, 0, 1, 0.005]])
    p3 = p2.copy()
    p3[0, 3] = p2[0, 3] - FU * BASELINE
    eye = np.hstack([np.eye(3), np.zeros((3, 1))])
    c, s = np.cos(0.01), np.sin(0.01)
    r0 = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    velo = np.array([[0.0, -1, 0, 0.02], [0, 0, -1, -0.08], [1, 0, 0, -0.27]])  # KITTI-like axes
    return Calibration(P0=eye, P1=eye, P2=p2, P3=p3, R0_rect=r0, Tr_velo_to_cam=velo, Tr_imu_to_velo=eye)


def plane_depth(plane: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """(H, W) depth (the third homogeneous coordinate) where each pixel's ray meets ``plane``; 0 if never."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    a = np.stack(image_to_rect(u, v, np.zeros_like(u), P2), -1)
    b = np.stack(image_to_rect(u, v, np.ones_like(u), P2), -1) - a
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = -(a @ plane[:3] + plane[3]) / (b @ plane[:3])
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)


@dataclass
class World:
    calib: Calibration
    plane: np.ndarray  # GT ground plane
    disparity: np.ndarray
    confidence: np.ndarray
    instance: np.ndarray  # 1 = the car
    types: np.ndarray
    labels: Labels
    car: tuple[slice, slice]
    building: tuple[slice, slice]


def make_world() -> World:
    calib = make_calib()
    plane = normalize_plane(np.array([0.01, -1.0, np.tan(np.radians(2.0)), 1.6]))
    depth = plane_depth(plane, calib.P2)
    depth[depth > 60] = 0
    car = (slice(32, 46), slice(70, 91))  # y from -0.84 m: inside the area scope
    building = (slice(0, 40), slice(0, 40))
    depth[car] = 10.5
    depth[building] = 30.0
    depth[50:58, 130:150] = 6.0  # a background object standing on the road region (not ground)
    b = BASELINE
    disparity = np.where(depth > 0, FU * b / np.maximum(depth, 1e-9), 0).astype(np.float32)
    confidence = np.full((H, W), 0.8, np.float32)
    confidence[car] = 0.95
    instance = np.zeros((H, W), np.uint16)
    instance[car] = 1
    labels = Labels(type=["Car"], truncated=[0.0], occluded=[0], alpha=[0.0], bbox=[[70, 32, 90, 46]],
                    dimensions=[[2.4, 2.0, 3.0]], location=[[0.0, 0.9, 11.2]], rotation_y=[0.0])  # fmt: skip
    return World(calib, plane, disparity, confidence, instance, np.array([CLASSES.index("Car")], np.uint8), labels,
                 car, building)  # fmt: skip


@pytest.fixture
def world() -> World:
    return make_world()


@dataclass
class Stores:
    root: Path  # KITTI root
    frames: Path
    masks: Path
    disparity: Path
    world: World
    ids: dict[str, list[str]]


@pytest.fixture
def stores(tmp_path: Path) -> Stores:
    w = make_world()
    ids = {"train": ["000000", "000001"], "val": ["000002"]}
    kroot = KittiRoot(tmp_path / "kitti")
    kroot.make_dirs("training")
    write_split(kroot.split_file("train"), ids["train"])
    write_split(kroot.split_file("val"), ids["val"])
    image = np.zeros((H, W, 3), np.uint8)
    lidar = np.column_stack([np.random.default_rng(0).uniform(-5, 5, (50, 3)) + [0, 0, 10], np.full(50, 0.3)])
    paths = {"frames": tmp_path / "frames.zarr", "masks": tmp_path / "masks.zarr", "disp": tmp_path / "disp.zarr"}
    with StoreWriter(paths["frames"], FRAMES, producer="test", attrs={"classes": list(CLASSES)}) as fs, \
            StoreWriter(paths["masks"], MASKS, producer="test", attrs={"classes": list(CLASSES)}) as ms, \
            StoreWriter(paths["disp"], DISPARITY, producer="test") as ds:  # fmt: skip
        for split, frames in ids.items():
            fw = fs.split(split, frames, map_shape=(H, W))
            mw = ms.split(split, frames, map_shape=(H, W))
            dw = ds.split(split, frames, map_shape=(H, W))
            for i, f in enumerate(frames):
                fw.write(i, left=image, right=image, calib=w.calib.as_array(), lidar=lidar.astype(np.float32),
                         labels=labels_to_columns(w.labels), plane=w.plane)  # fmt: skip
                mw.write(i, instance=w.instance, instances={"type": w.types, "label_index": np.zeros(1, np.int32),
                                                            "score": np.ones(1, np.float32)})  # fmt: skip
                dw.write(i, disparity=w.disparity if f != "000001" else np.zeros_like(w.disparity),
                         confidence=w.confidence, seconds=0.0)  # fmt: skip
                write_calib(kroot.calib(split, f), w.calib)
                write_labels(kroot.label_2(split, f), w.labels)
                write_image(kroot.image_2(split, f), image)
    return Stores(kroot.root, paths["frames"], paths["masks"], paths["disp"], w, ids)
