"""A change of any ``detector`` key re-runs detection.

``detect_shard`` loads the whole ``detector`` section (:func:`pipeline.detector.run.detect_store` asks it for
``point_sampling()`` and ``detect_config()``), so it declares the section whole: a knob added to the section
(its conf group and :class:`DetectorConfig`) needs no dvc.yaml line. That costs no cache hit: a key read only
by training re-runs ``train_detector`` (which declares the section too), and its new model, a dependency of
``detect_shard``, re-runs detection anyway."""

from __future__ import annotations

from pathlib import Path

import yaml

from tests.stage_params import resolve_stages

ROOT = Path(__file__).resolve().parents[2]


def _stages() -> dict[str, dict]:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    return resolve_stages(params)


def test_detection_and_training_declare_the_whole_detector_section() -> None:
    stages = _stages()
    shards = {k: v for k, v in stages.items() if k.startswith("detect_shard@")}
    trains = {k: v for k, v in stages.items() if k.startswith("train_detector@")}
    assert shards and trains
    for name, stage in [*shards.items(), *trains.items()]:
        assert "detector" in stage["params"], name
        # no narrow detector.* line beside it (a reader would take it for the list of keys read)
        assert not [k for k in stage["params"] if k.startswith("detector.")], name


def test_detection_depends_on_its_group_model() -> None:
    stages = _stages()
    for name, stage in stages.items():
        if not name.startswith("detect_shard@"):
            continue
        group = name.split("@", 1)[1].rsplit("-", 1)[0]
        (model,) = [o for o in stages[f"train_detector@{group}"]["outs"] if str(o).endswith(".pt")]
        assert model in stage["deps"], (name, model)
