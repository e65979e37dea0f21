"""The GPU path, checked: CPU/device parity on identical weights, published-size forward timings, a
two-process DDP step and the tiny pipeline with ``device: cuda``; one Markdown table.

    python benchmarks/device_check.py --device cuda --out device_check.md   # one NVIDIA GPU, <= 8 minutes
    python benchmarks/device_check.py --device cpu --quick                  # CI-sized (tests/benchmarks)

Run from the repository root; it imports the installed ``pipeline`` (an editable install of this
checkout, or ``PYTHONPATH=.``). Legs, in this order, all inside a wall-time budget (``--budget-s``):

1. **Parity** on identical (seeded) weights: the ``tiny`` profile's stereo network, segmenter and
   PointRCNN, each run on the CPU and on ``--device`` with the same inputs, in float32 (TF32 off)
   and float64. Max abs differences of disparity / confidence / logits, of the segmenter's logits,
   and of the RPN outputs and the detector's boxes and scores after NMS (and their number). The
   decoded disparity and the detector's bins are arg-max decisions: in float32 a near-tie can flip
   on another device without any bug (one level pixel, half a metre), so the float64 run is the
   verdict and the float32 one is the figure a user sees. Point sampling (FPS, ball query, three-NN)
   runs on the CPU for either device (``pipeline/detector/ops.py``), so both runs use the same indices.
   A training step (loss + backward, eval mode: no dropout) of each network on the device beside the CPU.
2. **Forward timings**: the ``paper`` profile's stereo network at 1242 x 375 (padded to 1280 x 384 as
   inference does), its segmenter at 1242 x 375 and the published PointRCNN at 16,384 points
   (``detect_batch``: RPN, proposals, RCNN, NMS); warm-up, then the median of ``--repeats`` with
   ``torch.cuda.synchronize``; peak ``torch.cuda.max_memory_allocated``; beside the paper's 0.57 s per
   frame (whole method, RTX 2080 Ti). ``--quick`` uses the tiny networks at reduced sizes (stated).
3. **DDP**: two processes (``torch.multiprocessing`` spawn), both on ``cuda:0`` with NCCL when it
   accepts two ranks on one GPU, else gloo on the same GPU (the reason is in the table); gloo on CPU.
   One SGD step of the tiny stereo network on one sample per rank: replicas must agree exactly and
   match a single-process step on the mean of the two samples' losses.
4. **Pipeline**: ``dvc repro`` of the tiny configuration (tests/pipeline/test_smoke_pipeline.py) in a
   temporary copy with every ``device:`` key of the profile set to ``--device`` (and each ``nproc``
   capped at the GPU count). Skipped with ``--quick``.

``--out FILE`` writes the table to FILE and the raw figures to FILE with the suffix ``.json``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import yaml
from torch import nn

from pipeline.detector.config import DetectConfig, DetectorNetConfig, PointSampling, ProposalConfig, TargetConfig
from pipeline.detector.data import prepare_input
from pipeline.detector.model import PointRCNN, RCNNPhase, collate, detect_batch, rcnn_loss, rpn_loss
from pipeline.masks.segment import seg_loss
from pipeline.masks.segnet import SegNet, SegNetConfig
from pipeline.stereo.config import StereoConfig, StereoLossConfig, StereoModelConfig, StereoTrainConfig
from pipeline.stereo.images import pad_to_multiple
from pipeline.stereo.inference import synchronize
from pipeline.stereo.losses import stereo_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.train.distributed import DistContext, all_reduce_mean, distributed_context

ROOT = Path(__file__).resolve().parents[1]
PAPER_SECONDS = 0.57  # s per frame, whole method, RTX 2080 Ti (paper Sec. IV-C)
KITTI_HW = (375, 1242)
# The smoke run of tests/pipeline/test_smoke_pipeline.py (TINY there).
TINY = ["profile=tiny", "data.synth.n_train=4", "data.synth.n_val=2", "data.synth.n_test=2",
        "data.synth.scale=0.25", "clouds.source=lidar"]  # fmt: skip
SEG_CLASSES = ("background", "Car", "Pedestrian", "Cyclist")  # the synthetic GT masks' classes
SEED = 0
# Parity tolerances (max abs difference, CPU vs device, same weights and inputs).
TOLERANCES: dict[str, dict[str, float]] = {
    "float32": {"disparity": 1e-3, "confidence": 1e-4, "logits": 1e-4, "seg_logits": 1e-4, "rpn": 1e-4,
                "boxes": 1e-3, "scores": 1e-4},
    "float64": {"disparity": 1e-6, "confidence": 1e-9, "logits": 1e-9, "seg_logits": 1e-9, "rpn": 1e-9,
                "boxes": 1e-6, "scores": 1e-9},
}  # fmt: skip
DDP_TOLERANCE = {"spread": 0.0, "reference": 1e-5}  # replicas bit-equal; vs the single-process step
# KITTI-like left camera for the point-cloud term of the stereo loss
P2 = np.array([[721.5, 0.0, 609.6, 44.9], [0.0, 721.5, 172.9, 0.2], [0.0, 0.0, 1.0, 0.003]])
FOCAL_U, BASELINE = 721.5, 0.54


@dataclass
class Row:
    """One line of the table."""

    check: str
    setting: str
    figure: str
    reference: str
    status: str  # pass | FAIL | flip (float32 near-tie, float64 passes) | info | skipped


# ---------------------------------------------------------------------------------------------------
# Configurations from the composed params (as the training stages build them)
# ---------------------------------------------------------------------------------------------------


def compose_text(overrides: list[str]) -> str:
    """params.yaml for Hydra ``overrides`` of conf/ (DVC's own composition, as ``dvc exp run`` writes it)."""
    from stages.compose_params import compose  # the one import from stages/

    return compose(overrides, conf_dir=ROOT / "conf")


def compose_params(overrides: list[str]) -> dict[str, Any]:
    return yaml.safe_load(compose_text(overrides))


def stereo_config(params: dict[str, Any]) -> StereoNetConfig:
    """The stereo network of ``profile.stereo`` and ``stereo.model`` (:meth:`StereoConfig.net_config`)."""
    st = params["stereo"]
    stereo = StereoConfig(name=st["name"], model=StereoModelConfig(**st["model"]), loss=StereoLossConfig(**st["loss"]),
                          init_checkpoint=st["init_checkpoint"], sync_split_decoders=st["sync_split_decoders"])  # fmt: skip
    return stereo.net_config(StereoTrainConfig(**params["profile"]["stereo"]))


def seg_config(params: dict[str, Any]) -> SegNetConfig:
    s = params["profile"]["seg"]
    return SegNetConfig(classes=SEG_CLASSES, width=s["width"], levels=s["levels"], input_scale=s["input_scale"])


def detector_config(params: dict[str, Any]) -> tuple[DetectorNetConfig, DetectConfig, ProposalConfig, TargetConfig]:
    """Network, test-time, training-proposal and target settings (stages/detector_common.py)."""
    det, prof = params["detector"], params["profile"]["detector"]
    net = DetectorNetConfig(
        classes=tuple(params["class_groups"]["car"]), use_confidence=det["use_confidence"],
        num_points=prof["num_points"], width=prof["width"], sa_npoints=tuple(prof["sa_npoints"]),
        sa_radii=tuple(tuple(r) for r in det["sa_radii"]), sa_nsamples=tuple(prof["sa_nsamples"]),
        loc_scope=det["loc_scope"], loc_bin_size=det["loc_bin_size"], num_head_bin=det["num_head_bin"],
        roi_points=prof["roi_points"], pool_extra_width=det["pool_extra_width"],
        rcnn_npoints=tuple(prof["rcnn_npoints"]), rcnn_radii=tuple(det["rcnn_radii"]),
        rcnn_nsample=prof["rcnn_nsample"], rcnn_loc_scope=det["rcnn_loc_scope"],
        rcnn_loc_bin_size=det["rcnn_loc_bin_size"], rcnn_num_head_bin=det["rcnn_num_head_bin"],
        depth_normalizer=det["depth_normalizer"], seg_threshold=det["seg_threshold"],
    )  # fmt: skip
    detect = DetectConfig(proposals=ProposalConfig(**det["test_proposals"]), score_threshold=det["score_threshold"],
                          final_nms=det["final_nms"])
    t = det["targets"]
    targets = TargetConfig(**t, rois_per_frame=prof["rois_per_frame"])
    return net, detect, ProposalConfig(**det["train_proposals"]), targets


# ---------------------------------------------------------------------------------------------------
# Inputs and weights
# ---------------------------------------------------------------------------------------------------


def seeded(build: Callable[[], nn.Module], seed: int = SEED) -> nn.Module:
    """``build()`` under a fixed torch seed, with every norm layer's affine weights and running statistics
    drawn too (the defaults are an identity, which would hide a wrong statistic), in eval mode."""
    torch.manual_seed(seed)
    model = build()
    gen = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm1d | nn.BatchNorm2d):
                n = m.num_features
                m.weight.copy_(0.5 + torch.rand(n, generator=gen))
                m.bias.copy_(0.1 * torch.randn(n, generator=gen))
                m.running_mean.copy_(0.1 * torch.randn(n, generator=gen))
                m.running_var.copy_(0.5 + torch.rand(n, generator=gen))
    return model.eval()


def stereo_inputs(b: int, h: int, w: int, seed: int = SEED) -> dict[str, torch.Tensor]:
    """A textured left image, the right one shifted by 8 px plus noise, box-shaped foreground masks,
    and a GT disparity; (B, 3, H, W) normalised images, (B, 1, H, W) mask and disparity (px)."""
    g = torch.Generator().manual_seed(seed)
    left = torch.nn.functional.avg_pool2d(torch.randn(b, 3, h + 2, w + 10, generator=g), 3, 1)
    right = left[..., 8 : 8 + w] + 0.05 * torch.randn(b, 3, h, w, generator=g)
    left = left[..., :h, :w].contiguous()
    fg = torch.zeros(b, 1, h, w)
    for i in range(b):
        for _ in range(3):
            y0, x0 = int(torch.randint(0, h // 2, (1,), generator=g)), int(torch.randint(0, w - w // 4, (1,), generator=g))
            fg[i, :, y0 : y0 + h // 3, x0 : x0 + w // 5] = 1.0
    gt = 8.0 + 4.0 * torch.rand(b, 1, h, w, generator=g)
    return {"left": left, "right": right, "fg": fg, "disparity": gt}


#: the synthetic frame's input sampling: PointRCNN's rule (detector.sampling's default; the parity and timing
#: checks compare devices on one fixed input, so the rule only has to be the same for both)
SAMPLING = PointSampling("pointrcnn", 40.0)


def detector_frame(num_points: int, net: DetectorNetConfig, sampling: PointSampling = SAMPLING,
                   seed: int = SEED) -> dict[str, Any]:  # fmt: skip
    """A synthetic rect-frame cloud (ground, clutter, three cars with their GT boxes) sampled to the
    network's input as the pipeline does (:func:`prepare_input`); the collated one-frame batch."""
    rng = np.random.default_rng(seed)
    boxes = np.array([[1.5, 1.6, 3.9, -3.0, 1.7, 12.0, 0.3], [1.5, 1.6, 3.9, 4.0, 1.7, 25.0, -1.2],
                      [1.5, 1.6, 3.9, -6.0, 1.7, 45.0, 1.5]])  # fmt: skip
    n = 2 * num_points
    ground = np.column_stack([rng.uniform(-20, 20, n), 1.7 + 0.03 * rng.standard_normal(n), rng.uniform(2, 70, n)])
    clutter = np.column_stack([rng.uniform(-20, 20, n // 4), rng.uniform(-1, 1.7, n // 4), rng.uniform(2, 70, n // 4)])
    objects = []
    for h, w, l, x, y, z, ry in boxes:
        m = num_points // 6
        a, bb, dy = rng.uniform(-l / 2, l / 2, m), rng.uniform(-w / 2, w / 2, m), rng.uniform(-h, 0, m)
        objects.append(np.column_stack([x + a * np.cos(ry) + bb * np.sin(ry), y + dy, z - a * np.sin(ry) + bb * np.cos(ry)]))
    xyz = np.concatenate([ground, clutter, *objects])
    points = np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]).astype(np.float32)
    raw, inp = prepare_input(points, num_points, net.use_confidence, rng, sampling)
    return collate([{"input": inp, "raw": raw, "boxes": boxes, "box_class": np.zeros(len(boxes), np.int64)}])


# ---------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------


@contextmanager
def exact_float32() -> Iterator[None]:
    """TF32 off (cuDNN convolutions and matmuls) inside the block: float32 means float32 on the GPU too."""
    saved = (torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32)
    torch.backends.cudnn.allow_tf32 = torch.backends.cuda.matmul.allow_tf32 = False
    try:
        yield
    finally:
        torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32 = saved


def to(obj: Any, device: torch.device, dtype: torch.dtype | None = None) -> Any:
    """Tensors inside dicts/lists moved to ``device``; floating ones cast to ``dtype`` when given."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device, dtype) if dtype is not None and obj.is_floating_point() else obj.to(device)
    if isinstance(obj, dict):
        return {k: to(v, device, dtype) for k, v in obj.items()}
    if isinstance(obj, list):
        return [to(v, device, dtype) for v in obj]
    return obj


def max_diff(a: Any, b: Any) -> float:
    """Max abs difference of two tensors / arrays (or lists of them), in float64 on the CPU."""
    if isinstance(a, list | tuple):
        return max((max_diff(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    x = torch.as_tensor(a.detach().cpu() if isinstance(a, torch.Tensor) else np.asarray(a)).double()
    y = torch.as_tensor(b.detach().cpu() if isinstance(b, torch.Tensor) else np.asarray(b)).double()
    if x.shape != y.shape:
        return math.inf
    return float((x - y).abs().max()) if x.numel() else 0.0


def fmt(x: float | None) -> str:
    if x is None:
        return "-"
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.2e}" if abs(x) < 1e-2 or abs(x) >= 1e4 else f"{x:.3f}"


def verdict(figures: dict[str, float], tol: dict[str, float]) -> str:
    return "pass" if all(figures[k] <= tol[k] for k in figures if k in tol) else "FAIL"


def time_it(fn: Callable[[], Any], device: torch.device, warmup: int, repeats: int) -> dict[str, Any]:
    """Median seconds of ``fn()`` after ``warmup`` calls (device synchronised around each) and the peak
    allocated device memory over the timed calls (None on the CPU)."""
    for _ in range(warmup):
        fn()
    synchronize(device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - start)
    peak = torch.cuda.max_memory_allocated(device) if device.type == "cuda" else None
    return {"seconds": statistics.median(times), "all_seconds": times, "peak_bytes": peak}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def first_line(exc: BaseException) -> str:
    """The exception in one line: its first line, and NCCL's "Last error" line where there is one."""
    lines = [ln.strip() for ln in f"{type(exc).__name__}: {exc}".splitlines() if ln.strip()]
    text = lines[0]
    for i, ln in enumerate(lines[:-1]):
        if ln.startswith("Last error"):
            text += f" / {lines[i + 1]}"
    return text[:400]


# ---------------------------------------------------------------------------------------------------
# 1. Parity
# ---------------------------------------------------------------------------------------------------


def parity_stereo(cfg: StereoNetConfig, device: torch.device, hw: tuple[int, int], dtype: torch.dtype) -> dict[str, float]:
    model = seeded(lambda: HD3Stereo(cfg)).to(dtype=dtype)
    other = copy.deepcopy(model).to(device)
    x = stereo_inputs(1, *hw)
    with torch.no_grad():
        a = model(*(to(x[k], torch.device("cpu"), dtype) for k in ("left", "right", "fg")))
        b = other(*(to(x[k], device, dtype) for k in ("left", "right", "fg")))
    tol = TOLERANCES[str(dtype).removeprefix("torch.")]["disparity"]
    off = (a["disparity"].double() - b["disparity"].cpu().double()).abs() > tol
    return {"disparity": max_diff(a["disparity"], b["disparity"]), "confidence": max_diff(a["confidence"], b["confidence"]),
            "logits": max_diff(a["logits"], b["logits"]), "disparity_px_beyond_tol": float(off.sum()),
            "pixels": float(off.numel())}  # fmt: skip


def parity_seg(cfg: SegNetConfig, device: torch.device, hw: tuple[int, int], dtype: torch.dtype) -> dict[str, float]:
    model = seeded(lambda: SegNet(cfg)).to(dtype=dtype)
    other = copy.deepcopy(model).to(device)
    image = stereo_inputs(1, *hw)["left"]
    with torch.no_grad():
        return {"seg_logits": max_diff(model(image.to(dtype)), other(image.to(device, dtype)))}


def parity_detector(net: DetectorNetConfig, detect: DetectConfig, device: torch.device, dtype: torch.dtype
                    ) -> dict[str, float]:  # fmt: skip
    model = seeded(lambda: PointRCNN(net)).to(dtype=dtype)
    other = copy.deepcopy(model).to(device)
    batch = detector_frame(net.num_points, net)
    cpu = torch.device("cpu")
    results = []
    with torch.no_grad():
        for m, dev in ((model, cpu), (other, device)):
            pts, raw = to(batch["points"], dev, dtype), to(batch["raw"], dev, dtype)
            out = m.rpn(pts)
            det = detect_batch(m.rpn, m.rcnn, pts, raw, detect, proposals=True)[0]
            results.append((out, det))
    (ra, da), (rb, db) = results
    same = len(da["boxes"]) == len(db["boxes"])
    return {
        "rpn": max(max_diff(ra["cls"], rb["cls"]), max_diff(ra["reg"], rb["reg"])),
        "proposals_cpu": float(len(da["proposals"])), "proposals_device": float(len(db["proposals"])),
        "boxes_cpu": float(len(da["boxes"])), "boxes_device": float(len(db["boxes"])),
        "boxes": max_diff(da["boxes"], db["boxes"]) if same else math.inf,
        "scores": max_diff(da["score"], db["score"]) if same else math.inf,
    }  # fmt: skip


def training_step(tiny: dict[str, Any], device: torch.device, hw: tuple[int, int]) -> dict[str, dict[str, float]]:
    """Loss and backward of each network on the CPU and on ``device`` (float32, TF32 off, eval mode so
    dropout and batch statistics do not differ): the losses and the largest gradient difference."""
    cpu = torch.device("cpu")
    net, _, train_props, targets = detector_config(tiny)
    stereo = seeded(lambda: HD3Stereo(stereo_config(tiny)))
    seg = seeded(lambda: SegNet(seg_config(tiny)))
    det = seeded(lambda: PointRCNN(net))
    x = stereo_inputs(2, *hw)
    frame = detector_frame(net.num_points, net)
    seg_target = (x["fg"][:, 0] > 0).long()
    weights = torch.tensor([1.0, 2.0, 2.0, 2.0])
    loss_cfg = tiny["stereo"]["loss"]

    def stereo_fn(m: nn.Module, d: torch.device) -> torch.Tensor:
        b = to(x, d)
        out = m(b["left"], b["right"], b["fg"])
        return stereo_loss(out, b["disparity"], b["fg"], lambda_fg=loss_cfg["lambda_fg"], alpha=loss_cfg["alpha"],
                           focal_u=torch.full((2,), FOCAL_U), baseline=torch.full((2,), BASELINE),
                           P2=torch.from_numpy(np.stack([P2, P2])))["total"]  # fmt: skip

    def seg_fn(m: nn.Module, d: torch.device) -> torch.Tensor:
        return seg_loss(m(x["left"].to(d)), seg_target.to(d), weights)

    def rpn_fn(m: nn.Module, d: torch.device) -> torch.Tensor:
        return rpn_loss(m.rpn, to(frame, d), net, targets)["total"]  # type: ignore[arg-type]

    def rcnn_fn(m: nn.Module, d: torch.device) -> torch.Tensor:
        np.random.seed(SEED)  # RCNNPhase draws its RoI sampling generator from NumPy's global one
        phase = RCNNPhase(m.rpn, m.rcnn, train_props, targets).eval()  # type: ignore[arg-type]
        return rcnn_loss(phase, to(frame, d))["total"]  # type: ignore[return-value]

    out: dict[str, dict[str, float]] = {}
    for name, model, fn in (("stereo", stereo, stereo_fn), ("seg", seg, seg_fn), ("rpn", det, rpn_fn),
                            ("rcnn", det, rcnn_fn)):  # fmt: skip
        losses, grads = [], []
        for d in (cpu, device):
            m = copy.deepcopy(model).to(d)
            loss = fn(m, d)
            loss.backward()
            losses.append(float(loss.detach()))
            grads.append([p.grad if p.grad is not None else torch.zeros_like(p) for p in m.parameters()])
        out[name] = {"loss_cpu": losses[0], "loss_device": losses[1], "loss": abs(losses[0] - losses[1]),
                     "grad": max_diff(grads[0], grads[1])}  # fmt: skip
    return out


# ---------------------------------------------------------------------------------------------------
# 2. Forward timings
# ---------------------------------------------------------------------------------------------------


def forward_timings(paper: dict[str, Any], tiny: dict[str, Any], device: torch.device, quick: bool,
                    repeats: int) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Seconds per frame and peak memory of the three networks' inference forwards (no grad, eval); each
    network is built, timed and freed in turn, so a peak is its own."""
    params = tiny if quick else paper
    warmup = 1 if quick else 2
    hw = (128, 384) if quick else KITTI_HW
    name = params["profile"]["name"]
    x = stereo_inputs(1, *hw)

    @torch.no_grad()
    def stereo() -> dict[str, Any]:
        # one frame padded to a multiple of 64, as pipeline/stereo/inference.py does
        cfg = stereo_config(params)
        torch.manual_seed(SEED)
        model = HD3Stereo(cfg).eval().to(device)
        (left, _), (right, _) = pad_to_multiple(x["left"], 64), pad_to_multiple(x["right"], 64)
        fg, _ = pad_to_multiple(x["fg"], 64, mode="constant")
        left, right, fg = left.to(device), right.to(device), fg.to(device)
        t = time_it(lambda: model(left, right, fg), device, warmup, repeats)
        t["setting"] = (f"{name} net (width {cfg.width}, {cfg.num_levels} levels, split {cfg.split}), "
                        f"{hw[1]} x {hw[0]} padded to {left.shape[-1]} x {left.shape[-2]}")  # fmt: skip
        return t

    @torch.no_grad()
    def seg() -> dict[str, Any]:
        cfg = seg_config(params)
        torch.manual_seed(SEED)
        model = SegNet(cfg).eval().to(device)
        image = x["left"].to(device)
        t = time_it(lambda: model(image), device, warmup, repeats)
        t["setting"] = f"{name} net (width {cfg.width}, {cfg.levels} levels, input scale {cfg.input_scale}), {hw[1]} x {hw[0]}"
        return t

    def detector() -> dict[str, Any]:
        net, detect, _, _ = detector_config(params)
        model = seeded(lambda: PointRCNN(net)).to(device)
        frame = detector_frame(net.num_points, net)
        pts, raw = frame["points"].to(device), frame["raw"].to(device)
        t = time_it(lambda: detect_batch(model.rpn, model.rcnn, pts, raw, detect), device, warmup, repeats)
        t["setting"] = (f"{name} net (width {net.width}), {net.num_points} points, SA {list(net.sa_npoints)}, "
                        f"RCNN on <= {detect.proposals.post_nms} RoIs")  # fmt: skip
        return t

    return {"stereo": stereo(), "seg": seg(), "detector": detector()}


# ---------------------------------------------------------------------------------------------------
# 3. DDP: two processes on one device
# ---------------------------------------------------------------------------------------------------


def _ddp_step(rank: int, backend: str, device: str, cfg: StereoNetConfig, folder: str) -> dict[str, Any]:
    if backend == "gloo" and device != "cpu":
        dist.init_process_group("gloo")  # the helper below reuses it (it would pick NCCL for CUDA)
    with distributed_context("cuda:0" if device != "cpu" else "cpu") as ctx:
        try:
            return _ddp_steps(rank, ctx, cfg)
        except Exception as exc:  # written before the helper leaves the group (which may hang after NCCL fails)
            _write_rank(folder, {"rank": rank, "error": first_line(exc), "trace": traceback.format_exc()[-2000:]})
            raise


def _write_rank(folder: str, result: dict[str, Any]) -> None:
    Path(folder, f"rank{result['rank']}.json").write_text(json.dumps(result))


def _ddp_steps(rank: int, ctx: DistContext, cfg: StereoNetConfig) -> dict[str, Any]:
    """The DDP step itself (see :func:`ddp_check`) inside the process group of ``ctx``."""
    dev = ctx.device
    x = stereo_inputs(2, 64, 128)
    model = seeded(lambda: HD3Stereo(cfg)).to(dev)  # eval mode: the two half-batches add up exactly
    reference = copy.deepcopy(model)
    ddp = nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    opt = torch.optim.SGD(model.parameters(), lr=1e-2)

    def loss_of(net: nn.Module, i: int) -> torch.Tensor:
        b = {k: v[i : i + 1].to(dev) for k, v in x.items()}
        out = net(b["left"], b["right"], b["fg"])
        return stereo_loss(out, b["disparity"], b["fg"], lambda_fg=0.7, alpha=0.0)["total"]

    def step() -> float:
        loss = loss_of(ddp, rank)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    synchronize(dev)
    start = time.perf_counter()
    loss = step()
    synchronize(dev)
    first = time.perf_counter() - start
    mean_loss = all_reduce_mean([loss], ctx)[0]
    flat = nn.utils.parameters_to_vector(model.parameters()).detach()
    rank0 = flat.clone()
    dist.broadcast(rank0, src=0)
    spread = (flat - rank0).abs().max().reshape(1)
    dist.all_reduce(spread, op=dist.ReduceOp.MAX)
    result: dict[str, Any] = {"rank": rank, "backend": dist.get_backend(), "device": str(dev), "loss": loss,
                              "mean_loss": mean_loss, "spread": float(spread), "first_step_seconds": first}  # fmt: skip
    if rank == 0:
        ref_opt = torch.optim.SGD(reference.parameters(), lr=1e-2)
        ref_loss = (loss_of(reference, 0) + loss_of(reference, 1)) / 2
        ref_loss.backward()
        ref_opt.step()
        ref_flat = nn.utils.parameters_to_vector(reference.parameters()).detach()
        result.update(reference_loss=float(ref_loss.detach()), reference=float((ref_flat - flat).abs().max()))
    times = []
    for _ in range(3):
        synchronize(dev)
        start = time.perf_counter()
        step()
        synchronize(dev)
        times.append(time.perf_counter() - start)
    result["step_seconds"] = statistics.median(times)
    return result


def _ddp_worker(rank: int, world: int, port: int, backend: str, device: str, folder: str, cfg: StereoNetConfig) -> None:
    os.environ.update({"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "RANK": str(rank),
                       "WORLD_SIZE": str(world), "LOCAL_RANK": str(rank)})  # fmt: skip
    torch.set_num_threads(1)
    torch.backends.cudnn.allow_tf32 = torch.backends.cuda.matmul.allow_tf32 = False  # vs the reference step
    try:
        result = _ddp_step(rank, backend, device, cfg, folder)
    except Exception as exc:  # reported in the table, with the end of the trace in the JSON
        result = {"rank": rank, "error": first_line(exc), "trace": traceback.format_exc()[-2000:]}
    _write_rank(folder, result)
    if dist.is_initialized():  # after a failed collective this may raise or hang: the result is written
        with suppress(Exception):
            dist.destroy_process_group()


def ddp_attempt(backend: str, device: str, cfg: StereoNetConfig, timeout: float) -> dict[str, Any]:
    """Two spawned ranks; their result files, or why there are none (a rank's error, a crash, a hang)."""
    crash = ""
    hung = False
    with tempfile.TemporaryDirectory(prefix="device_check_ddp_") as folder:
        ctx = mp.spawn(_ddp_worker, args=(2, free_port(), backend, device, folder, cfg), nprocs=2, join=False)
        deadline = time.monotonic() + timeout
        try:
            while not ctx.join(timeout=1.0):
                if time.monotonic() > deadline:
                    hung = True
                    break
        except Exception as exc:  # a rank died outside the worker's own handler (a signal, an abort)
            crash = first_line(exc)
        finally:
            for proc in ctx.processes:
                if proc.is_alive():
                    proc.kill()
                    proc.join()
        ranks = [json.loads(f.read_text()) for f in sorted(Path(folder).glob("rank*.json"))]
    errors = [r["error"] for r in ranks if "error" in r]
    if errors:  # the ranks' own words first: they name the cause (e.g. NCCL's duplicate GPU)
        return {"error": errors[0], "ranks": ranks}
    if crash or hung or len(ranks) < 2:
        why = crash or (f"timed out after {timeout:.0f} s" if hung else "a rank wrote no result")
        return {"error": why, "ranks": ranks}
    return {"ranks": ranks}


def ddp_check(device: torch.device, cfg: StereoNetConfig, timeout: float) -> dict[str, Any]:
    tries: list[dict[str, Any]] = []
    if device.type == "cuda":
        nccl = ddp_attempt("nccl", "cuda", cfg, timeout)
        tries.append({"backend": "nccl", **nccl})
        if "error" in nccl:
            tries.append({"backend": "gloo", **ddp_attempt("gloo", "cuda", cfg, timeout)})
    else:
        tries.append({"backend": "gloo", **ddp_attempt("gloo", "cpu", cfg, timeout)})
    return {"tries": tries}


# ---------------------------------------------------------------------------------------------------
# 4. The tiny pipeline on the device
# ---------------------------------------------------------------------------------------------------


def device_keys(tree: Any, prefix: str) -> Iterator[str]:
    """Dotted paths of every ``device`` key under ``tree`` (e.g. ``profile.stereo.device``)."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            path = f"{prefix}.{k}"
            if k == "device":
                yield path
            else:
                yield from device_keys(v, path)


def pipeline_overrides(device: torch.device) -> list[str]:
    """Every ``device:`` of the tiny profile set to ``device``; with CUDA, each section's ``nproc`` capped
    at the GPU count (one process per GPU: a second rank would ask for a GPU that is not there)."""
    base = compose_params(TINY)
    keys = list(device_keys(base["profile"], "profile"))
    out = [f"{k}={device.type}" for k in keys]
    if device.type == "cuda":
        gpus = torch.cuda.device_count()
        for k in keys:
            section = k.removesuffix(".device")
            node: Any = base
            for part in section.split("."):
                node = node[part]
            if isinstance(node, dict) and int(node.get("nproc", 1)) > gpus:
                out.append(f"{section}.nproc={gpus}")
    return out


def pipeline_leg(device: torch.device, timeout: float) -> dict[str, Any]:
    overrides = pipeline_overrides(device)
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    env.pop("NUMBA_CACHE_DIR", None)  # as the smoke test: the project picks its own
    dvc = shutil.which("dvc", path=env["PATH"])
    dvc_cmd = [dvc] if dvc else [sys.executable, "-m", "dvc"]
    result: dict[str, Any] = {"overrides": overrides}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="device_check_pipeline_") as tmp:
        repo = Path(tmp)
        for name in ("pipeline", "stages", "conf", "dvc.yaml", ".dvc", ".dvcignore", ".gitignore"):
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__", "tmp", "cache"))
            elif src.exists():
                shutil.copy2(src, repo / name)
        (repo / "params.yaml").write_text(compose_text([*TINY, *overrides]))
        subprocess.run(["git", "init", "-q"], cwd=repo, env=env, check=True)
        try:
            proc = subprocess.run([*dvc_cmd, "repro"], cwd=repo, env=env, capture_output=True, text=True,
                                  timeout=timeout)  # fmt: skip
        except subprocess.TimeoutExpired:
            result.update(ok=False, error=f"dvc repro timed out after {timeout:.0f} s")
            return {**result, "seconds": time.perf_counter() - start}
        result["seconds"] = time.perf_counter() - start
        result["stages_run"] = proc.stdout.count("Running stage")
        if proc.returncode != 0:
            tail = (proc.stdout[-1500:] + "\n" + proc.stderr[-2500:]).strip()
            lines = [ln for ln in tail.splitlines() if "Error" in ln or "error" in ln]
            result.update(ok=False, error=(lines[-1] if lines else tail.splitlines()[-1])[:300], log_tail=tail)
            return result
        result["ok"] = True
        data = repo / "data"
        try:
            timing = json.loads((data / "derived/disparity/timing.json").read_text())
            stereo = json.loads((data / "metrics/stereo.json").read_text())
            det = json.loads((data / "metrics/detection.json").read_text())
            result.update(infer_stereo_device=timing.get("device"), stereo_epe=stereo.get("epe"),
                          car_ap3d_moderate=det["ap"]["Car"]["loose"]["3d"]["R40"]["moderate"])  # fmt: skip
        except (OSError, KeyError, ValueError) as exc:
            result["metrics_error"] = first_line(exc)
    return result


# ---------------------------------------------------------------------------------------------------
# The table
# ---------------------------------------------------------------------------------------------------


def _stereo_row(s: dict[str, float], tol: dict[str, float]) -> tuple[str, str, str]:
    figures = {k: s[k] for k in ("disparity", "confidence", "logits")}
    fig = f"disparity {fmt(s['disparity'])} px, confidence {fmt(s['confidence'])}, logits {fmt(s['logits'])}"
    if s["disparity_px_beyond_tol"]:
        fig += f"; {s['disparity_px_beyond_tol']:.0f} of {s['pixels']:.0f} px beyond tolerance"
    return fig, f"<= {tol['disparity']:g} px, {tol['confidence']:g}, {tol['logits']:g}", verdict(figures, tol)


def _seg_row(g: dict[str, float], tol: dict[str, float]) -> tuple[str, str, str]:
    return f"logits {fmt(g['seg_logits'])}", f"<= {tol['seg_logits']:g}", verdict(g, tol)


def _detector_row(d: dict[str, float], tol: dict[str, float], dev: str) -> tuple[str, str, str]:
    same = d["boxes_cpu"] == d["boxes_device"] and d["proposals_cpu"] == d["proposals_device"]
    fig = (f"RPN outputs {fmt(d['rpn'])}; proposals {d['proposals_cpu']:.0f} / {d['proposals_device']:.0f}; "
           f"boxes after NMS {d['boxes_cpu']:.0f} / {d['boxes_device']:.0f} (cpu / {dev}), "
           f"box {fmt(d['boxes'])} m|rad, score {fmt(d['scores'])}")  # fmt: skip
    status = verdict({k: d[k] for k in ("rpn", "boxes", "scores")}, tol) if same else "FAIL"
    return fig, f"<= {tol['rpn']:g}, {tol['boxes']:g}, {tol['scores']:g}; same counts", status


def parity_rows(parity: dict[str, Any], dev: str, sizes: dict[str, str]) -> list[Row]:
    """Three rows per precision. A float32 row beyond tolerance whose float64 row passes is ``flip``: the
    arg-max decisions (disparity bin pair, detector bins, NMS order) met a near-tie that float32 rounding
    broke the other way; a device bug would show in float64 too."""
    rows = []
    nets = (("stereo", "stereo", "tiny net", lambda r, t: _stereo_row(r, t)),
            ("seg", "segmenter", "tiny net", lambda r, t: _seg_row(r, t)),
            ("detector", "detector", "tiny PointRCNN", lambda r, t: _detector_row(r, t, dev)))  # fmt: skip
    for dtype in ("float32", "float64"):
        note = "TF32 off" if dtype == "float32" else "the verdict"
        for key, label, what, build in nets:
            result = parity[key][dtype]
            setting = f"cpu vs {dev}, {what}, {sizes[key]}, {dtype}, {note}"
            if "error" in result:
                rows.append(Row(f"parity {label} {dtype}", setting, result["error"], "-", "FAIL"))
            else:
                rows.append(Row(f"parity {label} {dtype}", setting, *build(result, TOLERANCES[dtype])))
    status = {(r.check.split()[1], r.check.split()[2]): r.status for r in rows}
    for r in rows:
        _, label, dtype = r.check.split()
        if dtype == "float32" and r.status == "FAIL" and status[(label, "float64")] == "pass" and "Error" not in r.figure:
            r.status = "flip"
            r.figure += "; float64 agrees: float32 near-ties of arg-max decisions"
    rows.append(Row("point sampling", "FPS, ball query, three-NN", "computed on the CPU (numba, scipy) for either device",
                    "same indices for the same coordinates", "info"))  # fmt: skip
    return rows


def training_row(train: dict[str, Any], dev: str, sizes: dict[str, str]) -> Row:
    if "error" in train:
        return Row("training step", f"{dev}, float32", train["error"], "runs, finite", "FAIL")
    parts = [f"{k} {fmt(v['loss_device'])} (|d| {fmt(v['loss'])}, grad {fmt(v['grad'])})" for k, v in train.items()]
    finite = all(math.isfinite(v["loss_device"]) for v in train.values())
    return Row("training step", f"loss + backward on {dev} vs cpu, tiny nets, float32, eval mode, {sizes['stereo']}",
               "; ".join(parts), "runs, finite losses (|d| info)", "pass" if finite else "FAIL")  # fmt: skip


def timing_rows(timings: dict[str, Any], dev: str, card: str, tf32: bool) -> list[Row]:
    if "error" in timings:
        return [Row("forward timings", dev, timings["error"], f"paper {PAPER_SECONDS} s", "FAIL")]
    rows = []
    names = {"stereo": "forward stereo", "seg": "forward segmenter", "detector": "forward detector"}
    for key, name in names.items():
        t = timings[key]
        peak = f", peak {t['peak_bytes'] / 2**30:.2f} GiB" if t["peak_bytes"] is not None else ""
        rows.append(Row(name, f"{card}: {t['setting']}", f"{t['seconds']:.4f} s/frame{peak}", "-", "info"))
    total = sum(timings[k]["seconds"] for k in names)
    tf = f", TF32 cuDNN {'on' if tf32 else 'off'} (torch default)" if dev.startswith("cuda") else ""
    rows.append(Row("forward total", f"{card}: stereo + segmenter + detector (clouds excluded){tf}",
                    f"{total:.4f} s/frame", f"paper {PAPER_SECONDS} s/frame (whole method, RTX 2080 Ti)", "info"))  # fmt: skip
    return rows


def ddp_row(ddp: dict[str, Any], dev: str) -> Row:
    tries = ddp.get("tries", [])
    if "error" in ddp or not tries:
        return Row("DDP step", f"2 processes on {dev}", ddp.get("error", "not run"), "-", "FAIL")
    why = ""
    if tries[0]["backend"] == "nccl" and "error" in tries[0]:
        why = f"; NCCL failed ({tries[0]['error']}), gloo on the same device"
    last = tries[-1]
    if "error" in last:
        return Row("DDP step", f"2 processes on {dev}, {last['backend']}{why}", last["error"], "-", "FAIL")
    r0 = next(r for r in last["ranks"] if r["rank"] == 0)
    spread = max(r["spread"] for r in last["ranks"])
    fig = (f"step {r0['step_seconds']:.4f} s (first {r0['first_step_seconds']:.3f} s); replicas differ by {fmt(spread)}; "
           f"vs single-process step {fmt(r0['reference'])}; mean loss {r0['mean_loss']:.5f} / {r0['reference_loss']:.5f}")  # fmt: skip
    ok = spread <= DDP_TOLERANCE["spread"] and r0["reference"] <= DDP_TOLERANCE["reference"]
    return Row("DDP step", f"2 spawned ranks on {r0['device']}, {r0['backend']}{why}, tiny stereo, 1 sample per rank",
               fig, f"replicas == ; <= {DDP_TOLERANCE['reference']:g}", "pass" if ok else "FAIL")  # fmt: skip


def pipeline_row(pipe: dict[str, Any] | None, dev: str, reason: str) -> Row:
    if pipe is None:
        return Row("pipeline tiny", f"dvc repro of the tiny configuration, device {dev}", f"skipped: {reason}", "-",
                   "skipped")  # fmt: skip
    setting = f"dvc repro, tiny, {' '.join(pipe['overrides'])}"
    if not pipe.get("ok"):
        return Row("pipeline tiny", setting, pipe.get("error", "failed"), "runs end to end", "FAIL")
    fig = f"{pipe['stages_run']} stages in {pipe['seconds']:.0f} s"
    if "metrics_error" in pipe:
        fig += f"; metrics unread: {pipe['metrics_error']}"
    else:
        fig += (f"; infer_stereo on {pipe['infer_stereo_device']}; stereo EPE {pipe['stereo_epe']}; Car AP3D mod "
                f"{pipe['car_ap3d_moderate']:.2f} (2-step networks: the figures mean nothing)")  # fmt: skip
    return Row("pipeline tiny", setting, fig, "runs end to end", "pass")


def markdown(rows: list[Row], header: str) -> str:
    lines = [header, "", "| Check | Setting | Figure | Tolerance / reference | Status |", "|---|---|---|---|---|"]
    for r in rows:
        cells = [c.replace("|", "\\|") for c in (r.check, r.setting, r.figure, r.reference, r.status)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def guarded(fn: Callable[[], Any]) -> Any:
    """``fn()``, or ``{"error": ...}`` naming what went wrong (the table reports it; the script goes on)."""
    try:
        return fn()
    except Exception as exc:
        traceback.print_exc()
        return {"error": first_line(exc)}


LEGS = ("parity", "training", "timings", "ddp", "pipeline")
ROW_NAMES = {
    "parity": [f"parity {n} {d}" for d in ("float32", "float64") for n in ("stereo", "segmenter", "detector")]
    + ["point sampling"],
    "training": ["training step"],
    "timings": ["forward stereo", "forward segmenter", "forward detector", "forward total"],
    "ddp": ["DDP step"],
    "pipeline": ["pipeline tiny"],
}


def skipped(leg: str, reason: str) -> list[Row]:
    return [Row(name, "-", f"skipped: {reason}", "-", "skipped") for name in ROW_NAMES[leg]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--device", required=True, help="cuda | cuda:<i> | cpu")
    parser.add_argument("--quick", action="store_true", help="reduced sizes, no pipeline leg (the CI form)")
    parser.add_argument("--out", type=Path, help="write the table here and the raw figures beside it (.json)")
    parser.add_argument("--repeats", type=int, help="timed forwards per network (default 5, quick 2)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--legs", default=",".join(LEGS), help=f"comma-separated legs to run (default all: {','.join(LEGS)})")
    parser.add_argument("--budget-s", type=float, default=480.0, help="wall-time budget; the pipeline leg gets what is left")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    device = torch.device(args.device)
    if device.type not in ("cuda", "cpu"):
        parser.error(f"--device must be cuda, cuda:<i> or cpu, got {args.device!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available on this machine")
    legs = [leg.strip() for leg in args.legs.split(",") if leg.strip()]
    if not set(legs) <= set(LEGS):
        parser.error(f"--legs: unknown {sorted(set(legs) - set(LEGS))}; choose from {', '.join(LEGS)}")
    repeats = args.repeats or (2 if args.quick else 5)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    card = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    dev = str(device)
    tiny, paper = compose_params(TINY), compose_params(["profile=paper"])
    hw = (64, 128) if args.quick else (128, 384)
    net, detect, _, _ = detector_config(tiny)
    sizes = {"stereo": f"{hw[1]} x {hw[0]}", "seg": f"{hw[1]} x {hw[0]}", "detector": f"{net.num_points} points"}
    raw: dict[str, Any] = {"device": dev, "card": card, "torch": torch.__version__, "cuda": torch.version.cuda,
                           "quick": args.quick, "legs": legs, "tolerances": TOLERANCES, "ddp_tolerance": DDP_TOLERANCE,
                           "paper_seconds": PAPER_SECONDS, "tf32_cudnn": torch.backends.cudnn.allow_tf32}  # fmt: skip
    print(f"device check on {dev} ({card}), torch {torch.__version__}", file=sys.stderr)
    rows: list[Row] = []

    def done(leg: str) -> None:
        print(f"{leg} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    if "parity" in legs:
        parity: dict[str, Any] = {"stereo": {}, "seg": {}, "detector": {}}
        for dtype in (torch.float32, torch.float64):
            name = str(dtype).removeprefix("torch.")
            with exact_float32():
                parity["stereo"][name] = guarded(lambda: parity_stereo(stereo_config(tiny), device, hw, dtype))
                parity["seg"][name] = guarded(lambda: parity_seg(seg_config(tiny), device, hw, dtype))
                parity["detector"][name] = guarded(lambda: parity_detector(net, detect, device, dtype))
        raw["parity"] = parity
        rows += parity_rows(parity, dev, sizes)
        done("parity")
    else:
        rows += skipped("parity", "not in --legs")
    if "training" in legs:
        with exact_float32():
            raw["training_step"] = guarded(lambda: training_step(tiny, device, hw))
        rows.append(training_row(raw["training_step"], dev, sizes))
        done("training step")
    else:
        rows += skipped("training", "not in --legs")
    if "timings" in legs:
        raw["timings"] = guarded(lambda: forward_timings(paper, tiny, device, args.quick, repeats))
        rows += timing_rows(raw["timings"], dev, card, raw["tf32_cudnn"])
        done("timings")
    else:
        rows += skipped("timings", "not in --legs")
    if "ddp" in legs:
        raw["ddp"] = guarded(lambda: ddp_check(device, stereo_config(tiny), timeout=180.0 if args.quick else 90.0))
        rows.append(ddp_row(raw["ddp"], dev))
        done("DDP")
    else:
        rows += skipped("ddp", "not in --legs")
    left = args.budget_s - (time.perf_counter() - t0) - 10.0
    reason = ("--quick" if args.quick else "not in --legs" if "pipeline" not in legs
              else f"{left:.0f} s of the {args.budget_s:.0f} s budget left" if left < 60 else "")  # fmt: skip
    if reason:
        raw["pipeline"] = {"skipped": reason}
        rows.append(pipeline_row(None, dev, reason))
    else:
        pipe = guarded(lambda: pipeline_leg(device, left))
        raw["pipeline"] = pipe = {"overrides": [], **pipe}
        rows.append(pipeline_row(pipe, dev, reason))
        done("pipeline")

    raw["rows"] = [asdict(r) for r in rows]
    raw["seconds"] = time.perf_counter() - t0
    header = (f"Device check: {dev} ({card}), torch {torch.__version__}"
              f"{', CUDA ' + str(torch.version.cuda) if device.type == 'cuda' else ''}"
              f"{', quick' if args.quick else ''}; {raw['seconds']:.0f} s")  # fmt: skip
    table = markdown(rows, header)
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table)
        args.out.with_suffix(".json").write_text(json.dumps(raw, indent=1, default=str))
    return 0 if all(r.status != "FAIL" for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
