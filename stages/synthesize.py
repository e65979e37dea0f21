"""Stage synthesize: generate the embedded synthetic KITTI-format dataset into ``paths.synthetic_root``.

    python -m stages.synthesize        # reads params.yaml: data.name, data.synth, profile.workers

With ``data=kitti`` the synthetic data is not needed: the stage writes only a note into its output
directory (DVC needs the declared output to exist) and the pipeline reads the real root instead.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.progress import summary_line
from pipeline.store import staged_dir
from pipeline.synth.config import SynthConfig
from pipeline.synth.writer import synthesize
from stages.config import DataConfig, PathsConfig, ProfileConfig, load_section, read_params, stage_parser


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    data = load_section(params, "data", DataConfig)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    out = Path(paths.synthetic_root)
    if data.name != "synthetic":
        with staged_dir(out) as tmp:
            (tmp / "NOT_USED.txt").write_text(f"data={data.name}: the pipeline reads {data.root}\n")
        print(f"data={data.name}: no synthetic data generated")
        return
    synth = load_section(params, "data.synth", SynthConfig)
    summary = synthesize(out, synth, workers=profile.workers, progress=True)
    for split, n in summary["frames"].items():  # one line per split
        levels = summary["difficulty_by_split"].get(split, {})
        print(summary_line("synthesize", split, frames=n, **{f"{c} easy/moderate/hard": "/".join(map(str, d.values()))
                                                            for c, d in levels.items()}), flush=True)  # fmt: skip
    print(summary_line("synthesize", None, **{"points per scan": summary["points_per_scan"],
                                              "bytes per frame": summary["bytes_per_frame"],
                                              "time": (summary["seconds_per_frame"], "s/frame")}), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
