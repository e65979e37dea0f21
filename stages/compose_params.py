"""Write params.yaml as the Hydra composition of conf/ -- what `dvc exp run` does before it runs stages.

    python -m stages.compose_params                      # the defaults (the committed params.yaml)
    python -m stages.compose_params stereo=hd3_single    # with Hydra overrides, for a plain `dvc repro`

`dvc repro` alone does not re-compose: after editing conf/, run this (or use `dvc exp run`).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from dvc.utils.hydra import compose_and_dump

CONF_DIR = "conf"
CONFIG_NAME = "config"


def compose(overrides: list[str] | None = None, conf_dir: str | Path = CONF_DIR) -> str:
    """The YAML text DVC writes to params.yaml for ``overrides`` (exactly DVC's own composition)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "params.yaml"
        compose_and_dump(str(out), str(Path(conf_dir).resolve()), None, CONFIG_NAME, ".", list(overrides or []))
        return out.read_text()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. profile=paper data.synth.seed=3")
    parser.add_argument("--out", default="params.yaml")
    args = parser.parse_args(argv)
    Path(args.out).write_text(compose(args.overrides))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
