"""Stage train_seg: the segmentation network of ``masks=learned``, trained on the train split's GT masks.

    python -m stages.train_seg       # reads params.yaml: profile.seg, seed

The targets are the per-pixel classes of ``paths.masks_gt`` (background + the GT masks' classes), so
the same stage serves synthetic data and real KITTI; it does not depend on the ``masks`` choice.
Writes ``paths.seg_model`` and dvclive logs under ``paths.logs_dir``/seg; checkpoints go to
``paths.checkpoints_dir``/seg (a killed run resumes there; a finished run removes them).
"""

from __future__ import annotations

import shutil
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

import torch

from pipeline.masks.segment import (
    SegEvaluator,
    SegFrameSet,
    augment_seg,
    class_pixel_counts,
    class_weights,
    predict,
    seg_loss,
)
from pipeline.masks.segnet import SegNet, SegNetConfig, save_seg_model
from pipeline.progress import format_seconds, summary_line
from pipeline.train import MetricLogger, TrainSchedule, fit, seed_everything
from stages.config import ParamsError, PathsConfig, ProfileConfig, load_section, read_params, read_seed, stage_parser


def make_validation(val: SegFrameSet, device: str) -> Any:
    def val_fn(model: torch.nn.Module, epoch: int) -> dict[str, float]:
        ev = SegEvaluator(val.classes)
        for i in range(len(val)):
            s = val[i]
            cls, _, _ = predict(model, s["image"], device)  # type: ignore[arg-type]
            ev.add(cls, s["target"])
        r = ev.result()
        fg = r["foreground"]["foreground"]
        return {"miou_objects": r["miou_objects"], "fg_iou": fg["iou"], "fg_precision": fg["precision"],
                "fg_recall": fg["recall"]}  # fmt: skip

    return val_fn


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    cfg = profile.seg
    seed = read_seed(params)
    seed_everything(seed)
    train_set = SegFrameSet(paths.frames, paths.masks_gt, "train")
    n_val = len(SegFrameSet(paths.frames, paths.masks_gt, "val"))
    val_set = SegFrameSet(paths.frames, paths.masks_gt, "val", indices=list(range(min(cfg.val_frames, n_val))))
    config = SegNetConfig(classes=train_set.classes, width=cfg.width, levels=cfg.levels, input_scale=cfg.input_scale)
    model = SegNet(config)
    schedule = TrainSchedule(epochs=cfg.epochs, batch_size=cfg.batch_size, lr=cfg.lr, milestones=tuple(cfg.milestones),
                             gamma=cfg.gamma, checkpoint_every=cfg.checkpoint_every, log_every=cfg.log_every,
                             num_workers=cfg.num_workers, seed=seed, drop_last=True)  # fmt: skip

    counts = class_pixel_counts(train_set)
    weights = class_weights(counts, cfg.fg_weight, cfg.class_balance, cfg.class_weight_cap)
    print("train_seg: class weights " + ", ".join(
        f"{c} {w:.2f} ({n} px)" for c, w, n in zip(config.classes, weights, counts, strict=True) if n))  # fmt: skip
    weight_tensor = torch.as_tensor(weights, dtype=torch.float32)

    def loss_fn(m: torch.nn.Module, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        return {"total": seg_loss(m(batch["image"]), batch["target"], weight_tensor)}

    if not 0.0 <= cfg.focus_crop <= 1.0:
        raise ParamsError(f"profile.seg.focus_crop must be a probability in [0, 1], got {cfg.focus_crop}")
    focus = tuple(config.classes.index(c) for c in cfg.focus_classes if c in config.classes)
    ckpt_dir = Path(paths.checkpoints_dir) / "seg"
    start = time.perf_counter()
    result = fit(model, train_set, loss_fn, schedule, ckpt_dir, logger=MetricLogger(Path(paths.logs_dir) / "seg"),
                 val_fn=make_validation(val_set, cfg.device), augment=partial(augment_seg, crop=tuple(cfg.crop), focus=cfg.focus_crop, focus_classes=focus),
                 device=cfg.device, run_key={"seg": asdict(cfg), "classes": list(config.classes)},
                 restart_on_mismatch=True, report="train_seg")  # fmt: skip
    seconds = time.perf_counter() - start
    save_seg_model(paths.seg_model, result.model,  # type: ignore[arg-type]
                   {"steps": result.step, "history": result.history, "train_seconds": seconds,
                    "class_weights": dict(zip(config.classes, weights.tolist(), strict=True)),
                    "torch_threads": torch.get_num_threads()})  # fmt: skip
    shutil.rmtree(ckpt_dir, ignore_errors=True)
    last = result.history[-1] if result.history else {}
    print(summary_line("train_seg", None, steps=result.step, time=format_seconds(seconds),
                       **{k: v for k, v in last.items() if k.startswith(("train_epoch/", "val/"))}), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
