"""Stage report: the paper's tables (II-V) and figures (Fig. 5, precision-recall) -> ``report.dir``.

    python -m stages.report                              # this run: params.yaml + paths.metrics_dir
    python -m stages.report --all-experiments            # every experiment of `dvc exp show --json`
    python -m stages.report --exp-show shown.json        # a saved `dvc exp show --json`
    python -m stages.report --single-disparity other/data/derived/disparity   # + the split vs single Fig. 1

As a DVC stage it reports the workspace run (its params and the metrics files in ``paths.metrics_dir``,
figures from ``paths.plots_dir``; BEV views of ``report.bev_frames`` val frames per group from the frames,
clouds and detections stores). By hand, ``--all-experiments`` pools every experiment DVC knows (the
ablation rows, their seeds) into the same tables: runs that differ only in ``seed`` become one row with
mean and spread. See :mod:`pipeline.report` for the layouts; the paper's numbers appear beside ours
only for KITTI data with the paper profile.

The split vs single depth comparison on one car (the paper's Fig. 1) needs the disparity folders of two
experiments, one with split decoders and one without (e.g. ``dvc exp apply`` one, copy its
``paths.disparity_dir``, apply the other): pass both, or the other one's only (this run's stands in for
its own kind, from ``stereo.model.split``). Without them the figure is skipped, saying so.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.report.experiments import Experiment, from_exp_show, from_files
from pipeline.report.scenes import SceneInputs
from pipeline.report.write import write_report
from stages.config import PathsConfig, load_section, params_path, read_params, stage_parser


@dataclass(frozen=True)
class ReportConfig:
    dir: str  # the output folder (declared in dvc.yaml as the stage's output)
    bev_frames: int = 2  # val frames per class group drawn in bird's-eye view (0: none)


def experiments(args: Any, params_file: Path, metrics_dir: str) -> list[Experiment]:
    """The experiments to report: a saved or live ``dvc exp show --json``, else this workspace's run."""
    if args.exp_show:
        return from_exp_show(json.loads(Path(args.exp_show).read_text()))
    if args.all_experiments:
        shown = subprocess.run(["dvc", "exp", "show", "--json"], capture_output=True, text=True, check=True,
                               env={**os.environ, "DVC_NO_ANALYTICS": "1"})  # fmt: skip
        return from_exp_show(json.loads(shown.stdout))
    return [from_files(os.environ.get("DVC_EXP_NAME") or "workspace", params_file, metrics_dir)]


def scene_inputs(args: Any, params: dict[str, Any], paths: PathsConfig, cfg: ReportConfig) -> SceneInputs:
    """The stores of the per-frame figures; the comparison's two disparity folders from the command line."""
    groups = params.get("profile", {}).get("stereo_groups") or []
    class_groups = {g: list(params.get("class_groups", {}).get(g) or []) for g in groups}
    own_split = bool(params.get("stereo", {}).get("model", {}).get("split"))
    split_dir = args.split_disparity or (paths.disparity_dir if own_split and args.single_disparity else None)
    single_dir = args.single_disparity or (paths.disparity_dir if not own_split and args.split_disparity else None)
    compare = [("single decoder", single_dir), ("split decoders", split_dir)] if split_dir and single_dir else []
    return SceneInputs(frames=paths.frames, clouds_dir=paths.clouds_dir, detections_dir=paths.detections_dir,
                       class_groups=class_groups, bev_frames=cfg.bev_frames, masks_gt=paths.masks_gt,
                       compare=compare,
                       compare_why_not="needs the disparity stores of a split and a single-decoder experiment "
                                       "(--split-disparity / --single-disparity)")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--all-experiments", action="store_true", help="report every experiment of dvc exp show")
    parser.add_argument("--exp-show", default=None, help="a file holding `dvc exp show --json` output")
    parser.add_argument("--split-disparity", default=None, help="disparity folder of a split-decoder experiment")
    parser.add_argument("--single-disparity", default=None, help="disparity folder of a single-decoder experiment")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    cfg = load_section(params, "report", ReportConfig)
    exps = experiments(args, params_path(args.params), paths.metrics_dir)
    workspace = from_files("workspace", params_path(args.params), paths.metrics_dir)
    summary = write_report(exps, cfg.dir, figures_of=workspace, plots_dir=paths.plots_dir,
                           scenes=scene_inputs(args, params, paths, cfg))  # fmt: skip
    print(f"report: {len(exps)} experiment(s), tables {', '.join(summary['tables']) or 'none'}, figures "
          f"{', '.join(summary['figures']) or 'none'} -> {cfg.dir}/report.md")  # fmt: skip
    for key, why in summary["skipped"].items():
        print(f"report: skipped {key}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
