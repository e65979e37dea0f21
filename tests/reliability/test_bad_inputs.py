"""Bad inputs of the reliability catalogue that no other test file covers: each gets its error, naming the
frame and the file (or store, array, key). The catalogue itself, with the cases tested elsewhere, is
:data:`tests.reliability.catalogue.CATALOGUE` (and the README's "Bad input" section)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.kitti.calib import Calibration
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.ingest import ingest
from pipeline.kitti.labels import read_labels
from pipeline.kitti.layout import KittiRoot, read_split
from pipeline.kitti.velodyne import write_velodyne
from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.stereo.persist import load_stereo_model, save_stereo_model
from pipeline.store import DISPARITY, FRAMES, StoreError, StoreReader, StoreWriter
from pipeline.train.checkpoint import save_model
from pipeline.train.errors import CheckpointError
from stages.config import ParamsError, read_params, read_seed
from tests.kitti.test_ingest import LABEL, make_root

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def kroot(tmp_path: Path, kitti_calib: Calibration) -> KittiRoot:
    return make_root(tmp_path, kitti_calib, [(20, 30), (22, 31), (21, 30)])


def _ingest(root: KittiRoot, out: Path) -> None:
    ingest(root.root, ["train", "val"], out, workers=1, progress=False)


def test_truncated_png(kroot: KittiRoot, tmp_path: Path) -> None:
    path = kroot.image_2("train", "000001")
    path.write_bytes(path.read_bytes()[:60])  # the header (and size) survive, the pixel data does not
    with pytest.raises(KittiFormatError, match=r"^frame 000001: .*image_2/000001\.png: not a readable image"):
        _ingest(kroot, tmp_path / "frames.zarr")


def test_nan_in_a_label(kroot: KittiRoot, tmp_path: Path) -> None:
    kroot.label_2("val", "000002").write_text(LABEL.replace("46.70", "nan"))
    with pytest.raises(KittiFormatError, match=r"^frame 000002: .*label_2/000002\.txt: line 1 has a non-finite field"):
        _ingest(kroot, tmp_path / "frames.zarr")


def test_label_file_that_is_not_text(tmp_path: Path) -> None:
    (tmp_path / "000004.txt").write_bytes(b"\xff\xfe\x00\x81 binary")
    with pytest.raises(KittiFormatError, match=r"000004\.txt: not a text file"):
        read_labels(tmp_path / "000004.txt")


def test_nan_in_a_velodyne_scan(kroot: KittiRoot, tmp_path: Path) -> None:
    write_velodyne(kroot.velodyne("train", "000000"), np.array([[1.0, 2.0, np.nan, 0.5]], np.float32))
    with pytest.raises(KittiFormatError, match=r"^frame 000000: .*velodyne/000000\.bin: scan holds non-finite values"):
        _ingest(kroot, tmp_path / "frames.zarr")


def test_split_list_with_a_non_numeric_entry(kroot: KittiRoot) -> None:
    kroot.split_file("val").write_text("000002\n2a\n")
    with pytest.raises(KittiFormatError, match=r"val\.txt: entry 2 \('2a'\) is not a numeric frame id"):
        read_split(kroot.split_file("val"))


def test_missing_kitti_root(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"KITTI root .*nowhere does not exist \(set data\.root\)"):
        ingest(tmp_path / "nowhere", ["train"], tmp_path / "frames.zarr", progress=False)


def _frames_store(path: Path, n: int = 3) -> None:
    with StoreWriter(path, FRAMES, producer="ingest", attrs={"classes": ["Car"]}) as st:
        w = st.split("train", [f"{i:06d}" for i in range(n)], map_shape=(8, 9))
        for i in range(n):
            w.write(i, left=np.full((8, 9, 3), i, np.uint8), right=np.zeros((8, 9, 3), np.uint8),
                    calib=np.zeros(81), lidar=np.ones((2, 4), np.float32))  # fmt: skip


def test_store_a_killed_writer_left(tmp_path: Path) -> None:
    """The temporary of an unfinished writer, put where the output belongs, is refused (no metadata)."""
    out = tmp_path / "frames.zarr"
    writer = StoreWriter(out, FRAMES, producer="ingest")
    writer.__enter__()
    w = writer.split("train", ["000000", "000001"], map_shape=(8, 9))
    w.write(0, left=np.zeros((8, 9, 3), np.uint8), right=np.zeros((8, 9, 3), np.uint8), calib=np.zeros(81),
            lidar=np.ones((2, 4), np.float32))  # fmt: skip
    shutil.copytree(writer.tmp, out)  # what a killed writer leaves, moved by hand to the declared path
    writer.__exit__(RuntimeError, RuntimeError("killed"), None)
    with pytest.raises(StoreError, match=r"frames\.zarr: cannot open store: Consolidated metadata"):
        StoreReader(out, FRAMES)


def test_damaged_chunk_names_store_array_and_frame(tmp_path: Path) -> None:
    out = tmp_path / "frames.zarr"
    _frames_store(out)
    shard = next(p for p in (out / "train" / "left").rglob("*") if p.is_file() and p.name != "zarr.json")
    shard.write_bytes(shard.read_bytes()[:-7])
    split = StoreReader(out, FRAMES).split("train")
    with pytest.raises(StoreError, match=r"frames\.zarr: split 'train', array 'left' \(frame 000002\) cannot be read"):
        split.map("left", 2)


def test_unknown_split_of_a_store(tmp_path: Path) -> None:
    _frames_store(tmp_path / "frames.zarr")
    with pytest.raises(StoreError, match=r"frames\.zarr: no split 'test'; it has \['train'\]"):
        StoreReader(tmp_path / "frames.zarr", FRAMES).split("test")


def test_disparity_map_of_the_wrong_shape(tmp_path: Path) -> None:
    """A disparity map larger than the frame's images, or unlike its confidence map, is refused by frame."""
    with pytest.raises(StoreError, match=r"frame 000000: map disparity 9x12 exceeds the store's \(8, 9\)"):
        with StoreWriter(tmp_path / "car.zarr", DISPARITY, producer="infer_stereo") as st:
            st.split("val", ["000000"], map_shape=(8, 9)).write(
                0, disparity=np.ones((9, 12), np.float32), confidence=np.ones((9, 12), np.float32), seconds=0.1)
    with pytest.raises(StoreError, match=r"frame 000000: map confidence is 7x9 but other maps of the frame are \(8, 9\)"):
        with StoreWriter(tmp_path / "car.zarr", DISPARITY, producer="infer_stereo") as st:
            st.split("val", ["000000"], map_shape=(8, 9)).write(
                0, disparity=np.ones((8, 9), np.float32), confidence=np.ones((7, 9), np.float32), seconds=0.1)
    with pytest.raises(StoreError, match=r"frame 000000: map disparity must be \(H, W\), got \(8, 9, 2\)"):
        with StoreWriter(tmp_path / "car.zarr", DISPARITY, producer="infer_stereo") as st:
            st.split("val", ["000000"], map_shape=(8, 9)).write(
                0, disparity=np.ones((8, 9, 2), np.float32), confidence=np.ones((8, 9), np.float32), seconds=0.1)
    assert not (tmp_path / "car.zarr").exists()


_TINY_NET = StereoNetConfig(width=0.125, split=True, corr_range=(4, 4), tree_levels=(1, 1, 1, 1, 1, 1, 1))


def test_stereo_model_file_of_another_architecture(tmp_path: Path) -> None:
    path = tmp_path / "car.pt"
    save_stereo_model(path, HD3Stereo(_TINY_NET), _TINY_NET, {})
    load_stereo_model(path)  # the file as written loads
    # its meta says a one-decoder network, its weights are of the split one
    save_stereo_model(path, HD3Stereo(_TINY_NET), StereoNetConfig(**{**_TINY_NET.__dict__, "split": False}), {})
    with pytest.raises(CheckpointError, match=r"car\.pt: does not match HD3Stereo: .*unexpected keys"):
        load_stereo_model(path)


def test_a_model_file_that_is_not_a_stereo_model(tmp_path: Path) -> None:
    save_model(tmp_path / "seg.pt", HD3Stereo(_TINY_NET), {"classes": ["Car"]})  # no stereo settings
    with pytest.raises(CheckpointError, match=r"seg\.pt: not a stereo model file"):
        load_stereo_model(tmp_path / "seg.pt")
    save_model(tmp_path / "future.pt", HD3Stereo(_TINY_NET), {"net": {**_TINY_NET.__dict__, "heads": 3}})
    with pytest.raises(CheckpointError, match=r"future\.pt: stereo network settings do not match this code"):
        load_stereo_model(tmp_path / "future.pt")


def test_missing_params_file_and_a_bad_seed(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match=r"nothere\.yaml: params file not found"):
        read_params(tmp_path / "nothere.yaml")
    (tmp_path / "list.yaml").write_text("- a\n- b\n")
    with pytest.raises(ParamsError, match=r"list\.yaml: expected a mapping"):
        read_params(tmp_path / "list.yaml")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for bad in (-1, "0", 1.5, True):
        with pytest.raises(ParamsError, match=r"'seed' must be a non-negative integer"):
            read_seed({**params, "seed": bad})


def test_disparity_map_unlike_its_frames_masks_is_refused_by_the_clouds(tmp_path: Path, kitti_calib: Calibration) -> None:
    """A disparity store written for other image sizes: stage clouds names the store, frame and both shapes."""
    from pipeline.clouds.build import build_clouds
    from pipeline.store import MASKS
    from tests.clouds.conftest import clouds_config

    h, w = 8, 10
    with StoreWriter(tmp_path / "frames.zarr", FRAMES, producer="ingest", attrs={"classes": ["Car"]}) as st:
        st.split("val", ["000004"], map_shape=(h, w)).write(
            0, left=np.zeros((h, w, 3), np.uint8), right=np.zeros((h, w, 3), np.uint8), calib=kitti_calib.as_array(),
            lidar=np.ones((2, 4), np.float32))  # fmt: skip
    with StoreWriter(tmp_path / "masks.zarr", MASKS, producer="mask_gt", attrs={"classes": ["Car"]}) as st:
        st.split("val", ["000004"], map_shape=(h, w)).write(
            0, instance=np.zeros((h, w), np.uint16),
            instances={"type": np.zeros(0, np.uint8), "label_index": np.zeros(0, np.int32), "score": np.zeros(0)})
    with StoreWriter(tmp_path / "car.zarr", DISPARITY, producer="infer_stereo") as st:
        st.split("val", ["000004"], map_shape=(h, w)).write(
            0, disparity=np.ones((h, w - 1), np.float32), confidence=np.ones((h, w - 1), np.float32), seconds=0.1)
    with pytest.raises(StoreError, match=r"car\.zarr: frame 000004 \(val\) disparity is \(8, 9\) but its masks in "
                                         r".*masks\.zarr are \(8, 10\)"):  # fmt: skip
        build_clouds(tmp_path / "frames.zarr", tmp_path / "masks.zarr", tmp_path / "clouds.zarr", ["Car"],
                     clouds_config(), disparity=tmp_path / "car.zarr", progress=False)  # fmt: skip
    assert not (tmp_path / "clouds.zarr").exists()
