"""The detection stage declares (``params:`` of ``detect_shard`` in dvc.yaml) every ``detector`` key it reads.

``detect_shard`` loads the whole ``detector`` section but declares only the keys detection uses, so a
training-only knob does not re-run detection. What detection reads of the section is what
:func:`pipeline.detector.run.detect_store` asks of it: ``point_sampling()`` and ``detect_config()``.
The test records the fields those two read, and checks that the loop asks nothing else of the config, so a
knob added to either without its dvc.yaml line (whose change would then not re-run detection) fails here."""

from __future__ import annotations

import inspect
import re
from pathlib import Path
from typing import Any

import yaml

from pipeline.detector import run
from pipeline.detector.config import DetectorConfig
from stages.config import load_section
from tests.stage_params import resolve_stages

ROOT = Path(__file__).resolve().parents[2]


class _Recorder:
    """Stands in for a config: every attribute read is recorded and answered by the real one."""

    def __init__(self, obj: Any) -> None:
        self._obj = obj
        self.read: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        self.read.add(name)
        return getattr(self._obj, name)


def test_detection_declares_every_detector_key_it_reads() -> None:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    stages = resolve_stages(params)
    shard = next(v for k, v in stages.items() if k.startswith("detect_shard@"))
    declared = {k.split(".", 1)[1].split(".")[0] for k in shard["params"] if k.startswith("detector.")}
    # detect_store asks the config for these two and nothing else
    used = set(re.findall(r"\bdet\.(\w+)", inspect.getsource(run.detect_store)))
    assert used == {"detect_config", "point_sampling"}, used
    rec = _Recorder(load_section(params, "detector", DetectorConfig))
    DetectorConfig.point_sampling(rec)  # type: ignore[arg-type]
    DetectorConfig.detect_config(rec)  # type: ignore[arg-type]
    assert rec.read and rec.read <= declared, rec.read - declared
    # and the declared keys are read (no stale declaration re-runs detection for nothing)
    assert declared == rec.read, declared - rec.read
