"""Stage submission: the test split's KITTI result files -> ``submission.dir``/<submission.name>.zip.

    python -m stages.submission       # reads params.yaml: data.name, submission

Reads the merged result files that stage evaluate writes for every split but train
(``paths.detection_results``/test/<id>.txt), checks them against the frames store's test split (one file
per frame, 16 fields, known classes, finite values, 2D boxes inside each frame's image, positive sizes;
for ``data=kitti`` exactly 7,518 frames, see :mod:`pipeline.kitti.submission`) and writes the archive the
KITTI server takes. Without a test split in the frames store (``data.splits`` has no ``test``, as in the
synthetic data with ``data.synth.n_test: 0``) it writes only a note into the output folder
(DVC needs the declared output to exist), as stage synthesize does for ``data=kitti``; the same when
the detect stage wrote no test results at all (the test-time masks have no test split: ``masks=labels``).
A test results folder that misses frames is an error.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.kitti.submission import KITTI_TEST_FRAMES, write_submission
from pipeline.store import FRAMES, StoreReader
from stages.config import DataConfig, ParamsError, PathsConfig, load_section, read_params, stage_parser

NOTE = "NO_TEST_SPLIT.txt"


@dataclass(frozen=True)
class SubmissionConfig:
    name: str  # the archive's file name, without .zip (one per experiment: -S submission.name=<experiment>)
    dir: str  # the output folder (declared in dvc.yaml as the stage's output)


def run(params: dict[str, Any]) -> dict[str, Any]:
    """Write the submission folder; returns the summary of the archived results (empty without a test split)."""
    paths = load_section(params, "paths", PathsConfig)
    cfg = load_section(params, "submission", SubmissionConfig)
    if not cfg.name or "/" in cfg.name or cfg.name.startswith("."):
        raise ParamsError(f"params key 'submission.name' must be a plain file name, got {cfg.name!r}")
    data_name = load_section(params, "data", DataConfig).name
    out_dir = Path(cfg.dir)
    frames = StoreReader(paths.frames, FRAMES)
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir(parents=True)
    if "test" not in frames.splits:
        (out_dir / NOTE).write_text(f"{paths.frames} has no test split (splits {frames.splits}): nothing to "
                                    "submit. Add test to data.splits (synthetic data: and data.synth.n_test > 0).\n")  # fmt: skip
        print(f"submission: {paths.frames} has no test split; no archive written")
        return {}
    results = Path(paths.detection_results) / "test"
    if not results.is_dir():  # e.g. masks=labels: no GT masks for unlabelled frames, so no test clouds
        (out_dir / NOTE).write_text(f"{results} does not exist: the detect stage had no test clouds (the "
                                    "test-time masks store has no test split, as with masks=labels); nothing "
                                    "to submit.\n")  # fmt: skip
        print(f"submission: no test results in {results}; no archive written")
        return {}
    test = frames.split("test")
    shapes = {fid: test.image_shape(i) for i, fid in enumerate(test.frame_ids)}
    out = out_dir / f"{cfg.name}.zip"
    summary = write_submission(results, out, test.frame_ids, shapes,
                               expected_frames=KITTI_TEST_FRAMES if data_name == "kitti" else None)  # fmt: skip
    result = summary.as_dict()
    print(f"submission: {result['frames']} test frames, {result['total_detections']} detections "
          f"({json.dumps(result['detections'])}), {result['empty_frames']} frames without any -> {out}")  # fmt: skip
    return result


def main(argv: list[str] | None = None) -> int:
    args = stage_parser(__doc__ or "").parse_args(argv)
    run(read_params(args.params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
