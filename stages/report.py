"""Stage report: the paper's tables (II-V) and figures (Fig. 5, precision-recall) -> ``report.dir``.

    python -m stages.report                              # this run: params.yaml + paths.metrics_dir
    python -m stages.report --all-experiments            # every experiment of `dvc exp show --json`
    python -m stages.report --exp-show shown.json        # a saved `dvc exp show --json`

As a DVC stage it reports the workspace run (its params and the metrics files in ``paths.metrics_dir``,
figures from ``paths.plots_dir``). By hand, ``--all-experiments`` pools every experiment DVC knows (the
ablation rows, their seeds) into the same tables: runs that differ only in ``seed`` become one row with
mean and spread. See :mod:`pipeline.report` for the layouts; the paper's numbers appear beside ours
only for KITTI data with the paper profile.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.report.experiments import Experiment, from_exp_show, from_files
from pipeline.report.write import write_report
from stages.config import PathsConfig, load_section, params_path, read_params, stage_parser


@dataclass(frozen=True)
class ReportConfig:
    dir: str  # the output folder (declared in dvc.yaml as the stage's output)


def experiments(args: Any, params_file: Path, metrics_dir: str) -> list[Experiment]:
    """The experiments to report: a saved or live ``dvc exp show --json``, else this workspace's run."""
    if args.exp_show:
        return from_exp_show(json.loads(Path(args.exp_show).read_text()))
    if args.all_experiments:
        shown = subprocess.run(["dvc", "exp", "show", "--json"], capture_output=True, text=True, check=True,
                               env={**os.environ, "DVC_NO_ANALYTICS": "1"})  # fmt: skip
        return from_exp_show(json.loads(shown.stdout))
    return [from_files(os.environ.get("DVC_EXP_NAME") or "workspace", params_file, metrics_dir)]


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--all-experiments", action="store_true", help="report every experiment of dvc exp show")
    parser.add_argument("--exp-show", default=None, help="a file holding `dvc exp show --json` output")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    cfg = load_section(params, "report", ReportConfig)
    exps = experiments(args, params_path(args.params), paths.metrics_dir)
    workspace = from_files("workspace", params_path(args.params), paths.metrics_dir)
    summary = write_report(exps, cfg.dir, figures_of=workspace, plots_dir=paths.plots_dir)
    print(f"report: {len(exps)} experiment(s), tables {', '.join(summary['tables']) or 'none'}, figures "
          f"{', '.join(summary['figures']) or 'none'} -> {cfg.dir}/report.md")  # fmt: skip
    for key, why in summary["skipped"].items():
        print(f"report: skipped {key}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
