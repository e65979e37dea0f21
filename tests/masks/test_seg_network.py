"""Segmentation network, instances from class maps, IoU/precision/recall, model files, a learning check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.masks.segment import (
    SegEvaluator,
    augment_seg,
    class_map,
    class_weights,
    instances_from_classes,
    predict,
    seg_classes,
    seg_loss,
)
from pipeline.masks.segnet import SegNet, SegNetConfig, load_seg_model, save_seg_model
from pipeline.train.errors import CheckpointError

CLASSES = ("background", "Car", "Pedestrian")


def test_any_image_size_comes_back_at_its_size() -> None:
    net = SegNet(SegNetConfig(CLASSES, width=0.125, levels=3))
    assert net(torch.zeros(2, 3, 37, 61)).shape == (2, 3, 37, 61)
    assert net.eval()(torch.zeros(1, 3, 8, 8)).shape == (1, 3, 8, 8)


def test_width_knob_scales_channels() -> None:
    small, big = SegNetConfig(CLASSES, width=0.25), SegNetConfig(CLASSES, width=1.0)
    assert small.channels() == [8, 16, 32, 64, 128] and big.channels() == [32, 64, 128, 256, 512]
    with pytest.raises(ValueError, match="background"):
        SegNetConfig(("Car", "Pedestrian"))


def test_class_table_and_class_map() -> None:
    mask_classes = ["Car", "Van", "Pedestrian", "DontCare"]
    assert seg_classes(mask_classes) == ("background", "Car", "Van", "Pedestrian")
    instance = np.array([[0, 1, 2], [3, 3, 0]], np.uint16)
    types = np.array([2, 0, 1], np.uint8)  # instance 1 Pedestrian, 2 Car, 3 Van
    np.testing.assert_array_equal(class_map(instance, types, mask_classes, seg_classes(mask_classes)),
                                  [[0, 3, 1], [2, 2, 0]])  # fmt: skip


def test_instances_are_connected_components_per_class() -> None:
    cls = np.zeros((10, 12), np.int64)
    cls[1:4, 1:4] = 1  # car A (9 px)
    cls[6:9, 8:11] = 1  # car B (9 px)
    cls[1:4, 4:6] = 2  # a pedestrian touching car A: another class, another instance
    cls[8, 0] = 2  # 1 px: dropped with min_area 2
    prob = np.full(cls.shape, 0.5, np.float32)
    prob[6:9, 8:11] = 0.9
    inst, kinds, scores = instances_from_classes(cls, prob, min_area=2)
    assert sorted(kinds.tolist()) == [1, 1, 2]
    assert inst[8, 0] == 0
    assert len({int(inst[2, 2]), int(inst[7, 9]), int(inst[2, 4])}) == 3
    assert scores[int(inst[7, 9]) - 1] == pytest.approx(0.9)


def test_iou_precision_recall_by_hand() -> None:
    ev = SegEvaluator(CLASSES)
    gt = np.array([[0, 0, 1, 1], [0, 2, 2, 0]])
    pred = np.array([[0, 1, 1, 0], [0, 2, 1, 0]])
    ev.add(pred, gt)
    r = ev.result({"car": ["Car"]})
    # Car: gt {(0,2),(0,3)}, pred {(0,1),(0,2),(1,2)}: tp 1, union 4
    assert r["iou"]["Car"] == pytest.approx(1 / 4)
    assert r["iou"]["Pedestrian"] == pytest.approx(1 / 2)  # gt 2 px, pred 1 px, tp 1
    fg = r["foreground"]["foreground"]  # gt fg 4 px, pred fg 4 px, both fg 3 px
    assert fg["precision"] == pytest.approx(3 / 4) and fg["recall"] == pytest.approx(3 / 4)
    car = r["foreground"]["car"]
    assert car["precision"] == pytest.approx(1 / 3) and car["recall"] == pytest.approx(1 / 2)


def test_augment_crops_pads_and_flips_consistently() -> None:
    img = np.zeros((6, 8, 3), np.uint8)
    img[:, :4, 0] = 255
    target = np.zeros((6, 8), np.int64)
    target[:, :4] = 1
    rng = np.random.default_rng(0)
    for _ in range(8):
        s = augment_seg({"image": img, "target": target}, rng, (4, 6))
        red = s["image"][0] > 0
        assert s["image"].shape == (3, 4, 6) and torch.equal(red, s["target"] == 1)
    big = augment_seg({"image": img, "target": target}, rng, (8, 10), flip=False)
    assert big["target"].shape == (8, 10)


def test_focus_crops_hold_the_small_class_and_focus_zero_draws_the_same_crops() -> None:
    img = np.zeros((40, 60, 3), np.uint8)
    target = np.zeros((40, 60), np.int64)
    target[30:33, 50:52] = 4  # a pedestrian of 6 pixels in a corner
    img[30:33, 50:52, 1] = 200
    uniform, focused = np.random.default_rng(3), np.random.default_rng(3)
    seen = 0
    for _ in range(20):
        s = augment_seg({"image": img, "target": target}, focused, (10, 12), flip=False, focus=1.0, focus_classes=(4,))
        assert (s["target"] == 4).any()  # every crop holds the pedestrian (moved inside the image)
        seen += int((augment_seg({"image": img, "target": target}, uniform, (10, 12), flip=False)["target"] == 4).any())
    assert seen < 20  # uniform crops miss it
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(5):  # focus 0 draws nothing extra: bit-identical crops to the plain call
        x = augment_seg({"image": img, "target": target}, a, (10, 12), focus=0.0, focus_classes=(4,))
        y = augment_seg({"image": img, "target": target}, b, (10, 12))
        assert torch.equal(x["target"], y["target"]) and torch.equal(x["image"], y["image"])
    none = augment_seg({"image": img, "target": np.zeros((40, 60), np.int64)}, a, (10, 12), focus=1.0, focus_classes=(4,))
    assert none["target"].shape == (10, 12)  # no such pixel: a uniform crop


def test_model_file_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = SegNet(SegNetConfig(CLASSES, width=0.125, levels=2)).eval()
    save_seg_model(tmp_path / "seg.pt", net, {"steps": 3})
    back, meta = load_seg_model(tmp_path / "seg.pt")
    x = torch.randn(1, 3, 16, 20)
    assert torch.equal(net(x), back(x)) and meta["steps"] == 3 and back.config == net.config
    torch.save({"not": "a model"}, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_seg_model(tmp_path / "bad.pt")


def test_learns_a_colour_rule() -> None:
    """Red pixels are cars, green pixels pedestrians: a few dozen steps learn it."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    images, targets = [], []
    for _ in range(4):
        t = rng.integers(0, 3, (4, 4)).repeat(4, 0).repeat(4, 1)
        img = np.zeros((16, 16, 3), np.uint8)
        img[t == 1, 0] = 220
        img[t == 2, 1] = 220
        images.append(img)
        targets.append(t)
    net = SegNet(SegNetConfig(CLASSES, width=0.125, levels=1))
    opt = torch.optim.Adam(net.parameters(), 2e-2)
    batch = [augment_seg({"image": i, "target": t}, rng, None, flip=False) for i, t in zip(images, targets)]
    x = torch.stack([b["image"] for b in batch])
    y = torch.stack([b["target"] for b in batch])
    for _ in range(30):
        opt.zero_grad()
        seg_loss(net(x), y, 2.0).backward()
        opt.step()
    cls, prob, fg = predict(net, images[0])
    assert (cls == targets[0]).mean() > 0.8  # chance: 1 / 3
    assert prob.min() >= 0 and prob.max() <= 1 and ((fg > 0.5) == (targets[0] > 0)).mean() > 0.8


def test_class_weights_balance_by_inverse_pixel_frequency() -> None:
    counts = np.array([1000, 400, 100, 0, 1])  # background, Car, Pedestrian, an absent class, a rare one
    np.testing.assert_allclose(class_weights(counts, 2.0, 0.0, 10.0), [1.0, 2.0, 2.0, 2.0, 2.0])
    # balance 0.5: Pedestrian sqrt(400 / 100) = 2 -> 4; the rare class sqrt(400) = 20, capped at 10 -> 20
    np.testing.assert_allclose(class_weights(counts, 2.0, 0.5, 10.0), [1.0, 2.0, 4.0, 20.0, 20.0])
    np.testing.assert_allclose(class_weights(counts, 1.0, 1.0, 1000.0), [1.0, 1.0, 4.0, 1000.0, 400.0])
    with pytest.raises(ValueError, match="balance"):
        class_weights(counts, 2.0, -1.0, 10.0)


def test_seg_loss_weights_a_class_by_its_weight() -> None:
    """Per-class weights enter the cross-entropy as torch's weighted mean: a pixel of a class weighted 3
    counts three times (hand-computed on two pixels)."""
    logits = torch.zeros(1, 3, 1, 2)
    logits[0, 1, 0, 0] = 1.0  # pixel 0: class 1 favoured; pixel 1: uniform
    target = torch.tensor([[[1, 2]]])
    l0 = -torch.log_softmax(logits[0, :, 0, 0], 0)[1]
    l1 = -torch.log_softmax(logits[0, :, 0, 1], 0)[2]
    got = seg_loss(logits, target, torch.tensor([1.0, 1.0, 3.0]))
    torch.testing.assert_close(got, (l0 + 3 * l1) / 4)
    torch.testing.assert_close(seg_loss(logits, target, 2.0), (l0 + l1) / 2)  # equal object weights cancel
