"""Stage report: the paper's tables (II-V) and figures (Fig. 5, precision-recall) -> ``report.dir``.

    python -m stages.report                              # this run: params.yaml + paths.metrics_dir
    python -m stages.report --all-experiments            # every experiment of `dvc exp show --json`
    python -m stages.report --exp-show shown.json        # a saved `dvc exp show --json`
    python -m stages.report --all-experiments --all-commits --only main depth-s0 sgbm-s0   # just these
    python -m stages.report --single-disparity other/data/derived/disparity   # + the split vs single Fig. 1
    python -m stages.report --compare-with hd3b-s0       # Fig. 1 beside that experiment's depth (DVC cache)

As a DVC stage it reports the workspace run (its params and the metrics files in ``paths.metrics_dir``,
figures from ``paths.plots_dir``; BEV views of ``report.bev_frames`` val frames per group from the frames,
clouds and detections stores). By hand, ``--all-experiments`` pools every experiment DVC knows (the
ablation rows, their seeds) into the same tables: runs that differ only in ``seed`` become one row with
mean and spread. See :mod:`pipeline.report` for the layouts; the paper's numbers appear beside ours
only for KITTI data with the paper profile.

The split vs single depth comparison on one car (the paper's Fig. 1) needs the disparity of two
experiments, one with split decoders and one without; this run's stands in for its own kind (from
``stereo.model.split``). The other one's comes, in this order of precedence, from a folder on the command
line (``--split-disparity`` / ``--single-disparity``), from the experiment named by ``--compare-with``, or,
with ``--all-experiments`` / ``--exp-show``, from the experiment of the other kind that differs least from
this run (:func:`pipeline.report.experiments.comparison_partner`: same data and seed). An experiment's
disparity is read from the DVC cache at its commit (``dvc.api.DVCFileSystem``: the val split of
``<paths.disparity_dir>/car.zarr`` only), so nothing needs to be applied or checked out. Without a
second disparity the figure is skipped, saying so.

Whatever it reports, it also writes ``results.md``: the workspace run's headline numbers beside the stereo
baselines (:func:`pipeline.report.results.results_table` of the metrics in ``paths.metrics_dir``).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.report.experiments import (
    SPLIT_KEY,
    Experiment,
    comparison_partner,
    from_exp_show,
    from_files,
    select_entries,
)
from pipeline.report.results import load_metrics, results_table
from pipeline.report.scenes import SceneInputs
from pipeline.report.write import write_report
from stages.config import PathsConfig, load_section, params_path, read_class_group, read_params, stage_parser


@dataclass(frozen=True)
class ReportConfig:
    dir: str  # the output folder (declared in dvc.yaml as the stage's output)
    bev_frames: int = 2  # val frames per class group drawn in bird's-eye view (0: none)


def exp_show_entries(all_commits: bool = False) -> list[dict[str, Any]]:
    """A live ``dvc exp show --json`` of the current repository (``-A``: of every commit)."""
    shown = subprocess.run(["dvc", "exp", "show", "--json", *(["-A"] if all_commits else [])], capture_output=True,
                           text=True, check=True, env={**os.environ, "DVC_NO_ANALYTICS": "1"})  # fmt: skip
    entries: list[dict[str, Any]] = json.loads(shown.stdout)
    return entries


def exp_show() -> list[Experiment]:
    """The experiments of a live ``dvc exp show --json`` in the current repository."""
    return from_exp_show(exp_show_entries())


def shown_entries(args: Any) -> list[dict[str, Any]] | None:
    """The ``dvc exp show --json`` entries to report (``--exp-show`` file, else live with
    ``--all-experiments``), cut down to ``--only``'s names; None when the report is of this run alone."""
    if args.exp_show:
        entries = json.loads(Path(args.exp_show).read_text())
    elif args.all_experiments:
        entries = exp_show_entries(args.all_commits)
    else:
        return None
    try:
        return select_entries(entries, args.only) if args.only else entries
    except ValueError as err:
        raise SystemExit(f"report: --only: {err}") from None


def experiments(entries: list[dict[str, Any]] | None, params_file: Path, metrics_dir: str) -> list[Experiment]:
    """The experiments to report: those of ``entries`` (:func:`shown_entries`), else this workspace's run."""
    if entries is not None:
        return from_exp_show(entries)
    return [from_files(os.environ.get("DVC_EXP_NAME") or "workspace", params_file, metrics_dir)]


EXP_SHOW_COPY = "experiments.json"  # with --exp-show: that file, copied into the report folder
RESULTS = "results.md"  # this run's headline numbers beside the baselines (the README embeds the same table)
COMPARE_GROUP = "car"  # Fig. 1 shows one car
COMPARE_SPLIT = "val"
LABELS = {True: "split decoders", False: "single decoder"}


def fetch_disparity(rev: str, disparity_dir: str, dest: Path, repo: str = ".") -> Path:
    """Materialise the ``COMPARE_SPLIT`` split of ``<disparity_dir>/car.zarr`` at commit ``rev`` (an
    experiment's) under ``dest`` from the DVC cache; returns the disparity folder (``dest``). A commit
    without that store (or a cache without its files) raises FileNotFoundError naming both."""
    from dvc.api import DVCFileSystem

    store = f"{disparity_dir.rstrip('/')}/{COMPARE_GROUP}.zarr"
    root = dest / f"{COMPARE_GROUP}.zarr"
    try:
        fs = DVCFileSystem(repo, rev=rev)
        if not fs.exists(f"{store}/{COMPARE_SPLIT}"):
            raise FileNotFoundError(f"{store}/{COMPARE_SPLIT}")
        root.mkdir(parents=True, exist_ok=True)
        fs.get_file(f"{store}/zarr.json", str(root / "zarr.json"))
        fs.get(f"{store}/{COMPARE_SPLIT}", str(root / COMPARE_SPLIT), recursive=True)
    except Exception as err:  # noqa: BLE001 -- git, DVC and cache errors alike: the figure is skipped
        raise FileNotFoundError(f"no disparity store {store} at revision {rev} ({type(err).__name__}: {err})") from err
    return dest


def other_experiment(args: Any, own: Experiment, exps: list[Experiment]) -> Experiment | None:
    """The experiment whose disparity completes Fig. 1: the one ``--compare-with`` names (by name or rev
    prefix), else, when experiments are reported, :func:`comparison_partner`; else None."""
    if args.compare_with:
        named = [e for e in exps if args.compare_with == e.name or e.rev.startswith(args.compare_with)]
        if not named:
            raise SystemExit(f"report: --compare-with {args.compare_with!r}: no such experiment "
                             f"(known: {', '.join(e.name for e in exps) or 'none'})")  # fmt: skip
        return named[0]
    return comparison_partner(own, exps) if (args.all_experiments or args.exp_show) else None


@contextmanager
def scene_inputs(args: Any, params: dict[str, Any], paths: PathsConfig, cfg: ReportConfig, own: Experiment,
                 exps: list[Experiment]) -> Iterator[SceneInputs]:  # fmt: skip
    """The stores of the per-frame figures. Fig. 1's two disparity folders: ``--split-disparity`` /
    ``--single-disparity`` where given (this run's ``paths.disparity_dir`` standing in for its own kind),
    else this run's and :func:`other_experiment`'s, fetched into a temporary folder removed on exit."""
    groups = params.get("profile", {}).get("stereo_groups") or []
    class_groups = {g: read_class_group(params, g) for g in groups}
    own_split = bool(own.param(SPLIT_KEY))
    why_not = ("needs the disparity stores of a split and a single-decoder experiment (--split-disparity / "
               "--single-disparity, --compare-with, or --all-experiments with one of the other kind)")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="report-compare-") as tmp:
        dirs: dict[bool, tuple[str, str]] = {}
        if args.split_disparity or args.single_disparity:
            dirs[own_split] = (LABELS[own_split], paths.disparity_dir)
            for split, folder in ((True, args.split_disparity), (False, args.single_disparity)):
                if folder:
                    dirs[split] = (LABELS[split], folder)
        else:
            exp = other_experiment(args, own, exps)
            if exp is not None and bool(exp.param(SPLIT_KEY)) == own_split:
                why_not = f"experiment {exp.name!r} has the same decoder kind as this run ({LABELS[own_split]})"
            elif exp is not None:
                try:
                    folder = fetch_disparity(exp.rev, str(exp.param("paths.disparity_dir") or paths.disparity_dir),
                                             Path(tmp))  # fmt: skip
                    dirs = {own_split: (f"{LABELS[own_split]} (this run)", paths.disparity_dir),
                            not own_split: (f"{LABELS[not own_split]} ({exp.name})", str(folder))}  # fmt: skip
                    print(f"report: Fig. 1 compares this run with experiment {exp.name!r} ({exp.rev[:7]})")
                except FileNotFoundError as err:
                    why_not = str(err)
            elif args.all_experiments or args.exp_show:
                why_not = "no experiment of the other decoder kind with the same data and seed"
        compare = [dirs[False], dirs[True]] if len(dirs) == 2 else []  # single decoder first, as Fig. 1
        yield SceneInputs(frames=paths.frames, clouds_dir=paths.clouds_dir, detections_dir=paths.detections_dir,
                          class_groups=class_groups, bev_frames=cfg.bev_frames, masks_gt=paths.masks_gt,
                          compare=compare, compare_group=COMPARE_GROUP, compare_why_not=why_not)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--all-experiments", action="store_true", help="report every experiment of dvc exp show")
    parser.add_argument("--exp-show", default=None, help="a file holding `dvc exp show --json` output")
    parser.add_argument("--all-commits", action="store_true",
                        help="with --all-experiments: the experiments of every commit (dvc exp show -A)")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="report only these experiments (and commits, by branch name), e.g. main depth-s0")
    parser.add_argument("--split-disparity", default=None, help="disparity folder of a split-decoder experiment")
    parser.add_argument("--single-disparity", default=None, help="disparity folder of a single-decoder experiment")
    parser.add_argument(
        "--compare-with",
        default=None,
        help="experiment (name or rev) whose disparity, from the DVC cache, completes Fig. 1",
    )
    args = parser.parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    cfg = load_section(params, "report", ReportConfig)
    entries = shown_entries(args)  # read before the report dir is replaced (it may hold the --exp-show file)
    exps = experiments(entries, params_path(args.params), paths.metrics_dir)
    workspace = from_files("workspace", params_path(args.params), paths.metrics_dir)
    candidates = exps if (args.all_experiments or args.exp_show or not args.compare_with) else exp_show()
    with scene_inputs(args, params, paths, cfg, workspace, candidates) as scenes:
        summary = write_report(exps, cfg.dir, figures_of=workspace, plots_dir=paths.plots_dir, scenes=scenes)
    (Path(cfg.dir) / RESULTS).write_text(results_table(load_metrics(paths.metrics_dir)))
    if entries is not None and (args.exp_show or args.only):  # the input beside the report: every row traced
        (Path(cfg.dir) / EXP_SHOW_COPY).write_text(json.dumps(entries, indent=1) + "\n")
    print(f"report: {len(exps)} experiment(s), tables {', '.join(summary['tables']) or 'none'}, figures "
          f"{', '.join(summary['figures']) or 'none'} -> {cfg.dir}/report.md")  # fmt: skip
    for key, why in summary["skipped"].items():
        print(f"report: skipped {key}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
