"""The params schema of the stereo domain: section ``stereo`` (:class:`StereoConfig`: the network's
structure and loss, the paper's method switches) and section ``profile.stereo`` (:class:`StereoTrainConfig`:
its size and schedule). The values live in ``conf/stereo/`` and ``conf/profile/``; nothing here has a
default. The stage loads both and asks them for the network, the loss and the schedule.

The schema itself imports no torch (the factories import the network, loss and training modules when
called), so a stage that only reads a value of it, such as the stereo merge, does not load torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pipeline.stereo.model import StereoNetConfig
    from pipeline.stereo.training import LossFn
    from pipeline.train import TrainSchedule


@dataclass(frozen=True)
class StereoTrainConfig:
    """Section ``profile.stereo``: network size and training schedule of the stereo models."""

    width: float
    tree_levels: list[int]
    decoder_channels: int
    epochs: int
    batch_size: int
    lr: float
    milestones: list[int]
    gamma: float
    crop: list[int]
    swap_flip: bool
    grad_clip: float | None
    ema_decay: float | None
    checkpoint_every: int
    log_every: int
    num_workers: int
    val_frames: int
    nproc: int
    device: str
    warmup_steps: int  # linear LR warm-up (steps); with lr_schedule "cosine" a per-step schedule
    lr_schedule: str  # "step": x gamma at epoch milestones | "cosine": to 0 over the run
    level_diagnostic_frames: int  # val frames of the per-level EPE diagnostic (0: off)
    levels: int | None  # pyramid levels decoded from first_level on (None: down to the finest)
    first_level: int  # coarse pyramid levels not decoded (0: from stride 64, as published; 1: from 32)
    shared_epochs: int  # of epochs: first trained with one decoder, which then starts both split
    # decoders (the paper starts both from one pretrained HD3); 0: split from the start

    def decoded_levels(self) -> slice:
        """The pyramid levels the network decodes, as a slice of the per-level lists of the stereo
        section (``corr_range``, ``level_weights``): ``first_level`` skips coarse levels, ``levels`` keeps
        that many from there (None: down to the finest)."""
        stop = None if self.levels is None else self.first_level + self.levels
        return slice(self.first_level, stop)

    def schedule(self, seed: int) -> TrainSchedule:
        """The whole run's schedule; each phase takes its share of the epochs."""
        from pipeline.train import TrainSchedule

        return TrainSchedule(
            epochs=self.epochs, batch_size=self.batch_size, lr=self.lr, milestones=tuple(self.milestones),
            gamma=self.gamma, checkpoint_every=self.checkpoint_every, log_every=self.log_every,
            num_workers=self.num_workers, seed=seed, grad_clip=self.grad_clip, ema_decay=self.ema_decay,
            drop_last=True, warmup_steps=self.warmup_steps, lr_schedule=self.lr_schedule,
        )  # fmt: skip


@dataclass(frozen=True)
class StereoModelConfig:
    split: bool  # split foreground / background decoders (the paper's Sec. III-B)
    confidence: str
    corr_range: list[int]  # per pyramid level, coarse to fine
    fuse_embeddings: bool


@dataclass(frozen=True)
class StereoLossConfig:
    lambda_fg: float | None
    alpha: float  # weight of the point-cloud loss L_pc
    level_weights: list[float]  # per pyramid level, coarse to fine
    pc_beta: float
    decomposition: str
    fg_depth_weight: float  # L_fg weights its pixels by depth ** p (pipeline.stereo.losses.depth_weights)


@dataclass(frozen=True)
class StereoConfig:
    """Section ``stereo``: structure, loss and initialisation of the stereo network."""

    name: str
    model: StereoModelConfig
    loss: StereoLossConfig
    init_checkpoint: str | None
    sync_split_decoders: bool  # start both split decoder chains from the same weights (paper)

    def net_config(self, train: StereoTrainConfig) -> StereoNetConfig:
        """The network: structure from this section, size from ``profile.stereo``: its ``first_level`` and
        ``levels`` pick the decoded levels of ``model.corr_range``, e.g. 5 of the published 6 for a
        stride-4 output at half the training cost."""
        from pipeline.stereo.model import StereoNetConfig

        return StereoNetConfig(
            width=train.width, split=self.model.split, corr_range=tuple(self.model.corr_range[train.decoded_levels()]),
            tree_levels=tuple(train.tree_levels), decoder_channels=train.decoder_channels,
            confidence=self.model.confidence,  # type: ignore[arg-type]
            fuse_embeddings=self.model.fuse_embeddings, first_level=train.first_level,
        )  # fmt: skip

    def loss_function(self, train: StereoTrainConfig) -> LossFn:
        """The training loss, with the level weights of the decoded levels."""
        from pipeline.stereo.training import make_loss

        loss = self.loss
        return make_loss(level_weights=loss.level_weights[train.decoded_levels()], lambda_fg=loss.lambda_fg,
                         alpha=loss.alpha, pc_beta=loss.pc_beta, decomposition=loss.decomposition,
                         fg_depth_weight=loss.fg_depth_weight)  # fmt: skip

    def phase_epochs(self, train: StereoTrainConfig) -> tuple[int, int]:
        """(shared, split) epochs: a split model trains its first ``shared_epochs`` with one decoder; a
        single-decoder model trains all ``epochs`` in one phase (it is all shared)."""
        shared = train.shared_epochs if self.model.split else 0
        if not 0 <= shared < train.epochs:
            raise ValueError(f"params key 'profile.stereo.shared_epochs' must be in 0..{train.epochs - 1} "
                             f"(profile.stereo.epochs - 1), got {train.shared_epochs}")  # fmt: skip
        return shared, train.epochs - shared
