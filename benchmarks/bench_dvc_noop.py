"""How long DVC takes to answer when there is nothing to do: `dvc stage list`, a no-op `dvc repro <stage>`
and a no-op `dvc repro`, on a tiny pipeline whose outputs all exist.

    python benchmarks/bench_dvc_noop.py                        # build a tiny state in a temp copy (~4 min)
    python benchmarks/bench_dvc_noop.py --state /tmp/tiny      # build it there once, reuse it after
    python benchmarks/bench_dvc_noop.py --state /tmp/tiny --sync   # reuse it with this tree's dvc.yaml and code
    python benchmarks/bench_dvc_noop.py --state /tmp/tiny --breakdown --libyaml-estimate
    python benchmarks/bench_dvc_noop.py --state .              # this workspace, after its own `dvc repro`

The state is what tests/pipeline/test_smoke_pipeline.py builds (the same tiny overrides, composed into
params.yaml, `dvc repro`, committed to a fresh git repository). Each command runs ``--repeats`` times;
the figures are medians of wall time and of CPU time (user + system of the command and its children),
with the load average before and after: the CPU time is the steadier figure on a shared machine.

``--breakdown`` runs one no-op `dvc repro` in-process and adds up the seconds DVC spends parsing each
YAML file (dvc.yaml, dvc.lock, params.yaml), which is where a no-op's time goes. ``--libyaml-estimate``
times the same no-op with DVC's YAML reads parsed by libyaml (PyYAML's C loader) instead of ruamel.yaml's
pure-Python parser: an estimate of what installing ruamel.yaml's C parser (ruamel.yaml.clib) would give.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ["profile=tiny", "data.synth.n_train=4", "data.synth.n_val=2", "data.synth.n_test=2",
        "data.synth.scale=0.25", "clouds.source=lidar"]  # fmt: skip  (tests/pipeline/test_smoke_pipeline.py)
COPIED = ("pipeline", "stages", "conf", "dvc.yaml", ".dvc", ".dvcignore", ".gitignore")
SYNCED = ("pipeline", "stages", "dvc.yaml", ".dvcignore", ".dvc/config")

# Run inside the measured interpreter: DVC's CLI with its YAML parsing timed per file, or replaced.
_WRAPPER = r"""
import atexit, collections, sys, time
import dvc.utils.serialize._yaml as Y
import dvc.utils.strictyaml as S
mode = sys.argv.pop(1)
acc = collections.defaultdict(lambda: [0, 0.0])
orig = Y.parse_yaml
def parse_yaml(text, path, typ="safe"):
    t = time.perf_counter()
    try:
        if mode == "libyaml" and typ == "safe":
            import yaml
            return yaml.load(text, Loader=yaml.CSafeLoader) or {}
        return orig(text, path, typ)
    finally:
        entry = acc[str(path).rsplit("/", 1)[-1]]
        entry[0] += 1
        entry[1] += time.perf_counter() - t
Y.parse_yaml = S.parse_yaml = parse_yaml
t0 = time.perf_counter()
@atexit.register
def _report():
    total = time.perf_counter() - t0
    for name, (n, s) in sorted(acc.items(), key=lambda kv: -kv[1][1]):
        print(f"BREAKDOWN {name} {n} {s:.3f}", file=sys.stderr)
    print(f"BREAKDOWN total 0 {total:.3f}", file=sys.stderr)
from dvc.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _env() -> dict[str, str]:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)  # the project picks its own
    return env


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(args, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=1800)
    if proc.returncode:
        raise SystemExit(f"{' '.join(args)} failed in {cwd}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def _copy(names: tuple[str, ...], dst: Path) -> None:
    for name in names:
        src, out = ROOT / name, dst / name
        if src.is_dir():
            shutil.rmtree(out, ignore_errors=True)
            shutil.copytree(src, out, ignore=shutil.ignore_patterns("__pycache__", "tmp", "cache"))
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, out)


def build_state(repo: Path) -> None:
    """A tiny pipeline with every output present, as the smoke test builds it."""
    from stages.compose_params import compose

    repo.mkdir(parents=True, exist_ok=True)
    _copy(COPIED, repo)
    (repo / "params.yaml").write_text(compose(TINY, conf_dir=ROOT / "conf"))
    _run(["git", "init", "-q"], repo)
    print(f"building the tiny state in {repo} (dvc repro) ...", flush=True)
    _run(["dvc", "repro"], repo)
    _commit(repo, "tiny")


def _commit(repo: Path, message: str) -> None:
    _run(["git", "add", "-A"], repo)
    status = _run(["git", "status", "--porcelain"], repo).stdout
    if status.strip():
        _run(["git", "-c", "user.name=bench", "-c", "user.email=bench@example.invalid", "commit", "-qm", message], repo)


def sync_state(repo: Path) -> None:
    """Bring this tree's dvc.yaml, .dvcignore, .dvc/config and code into ``repo``, then repro what changed."""
    _copy(SYNCED, repo)
    print(f"syncing {repo} with this tree (dvc repro of what changed) ...", flush=True)
    _run(["dvc", "repro"], repo)
    _commit(repo, "sync")


def _time(args: list[str], cwd: Path) -> tuple[float, float, str]:
    """Wall seconds, CPU seconds (user + system, children included) and the output of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = _run(args, cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout + proc.stderr


def measure(repo: Path, label: str, args: list[str], repeats: int) -> dict[str, float]:
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu, out = _time(args, repo)
        if "Running stage" in out:
            raise SystemExit(f"`{' '.join(args)}` is not a no-op in {repo}:\n{out[-2000:]}")
        if "WARNING" in out:
            print(f"  warning from `{' '.join(args)}`: {[ln for ln in out.splitlines() if 'WARNING' in ln][:3]}")
        walls.append(wall)
        cpus.append(cpu)
    row = {"wall": statistics.median(walls), "cpu": statistics.median(cpus), "min": min(walls), "max": max(walls)}
    print(f"{label:<28} wall {row['wall']:5.2f} s (min {row['min']:.2f}, max {row['max']:.2f})"
          f"   cpu {row['cpu']:5.2f} s   [{repeats} runs]", flush=True)  # fmt: skip
    return row


def breakdown(repo: Path, mode: str) -> dict[str, tuple[int, float]]:
    proc = _run([sys.executable, "-c", _WRAPPER, mode, "repro"], repo)
    parts = {}
    for line in proc.stderr.splitlines():
        if line.startswith("BREAKDOWN "):
            _, name, n, s = line.split()
            parts[name] = (int(n), float(s))
    return parts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--state", type=Path, help="tiny pipeline state to reuse (built there if absent)")
    parser.add_argument("--sync", action="store_true", help="copy this tree's dvc.yaml and code into --state first")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--stage", default="ingest", help="the stage of the one-stage no-op repro")
    parser.add_argument("--breakdown", action="store_true", help="seconds spent parsing each YAML file")
    parser.add_argument("--libyaml-estimate", action="store_true", help="the no-op with a C YAML parser")
    args = parser.parse_args(argv)

    tmp = None
    if args.state is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_dvc_noop_")
        repo = Path(tmp.name) / "project"
        build_state(repo)
    else:
        repo = args.state.resolve()
        if not (repo / "dvc.lock").is_file():
            build_state(repo)
        elif args.sync:
            sync_state(repo)
    try:
        _run(["dvc", "repro"], repo)  # warm the state db and the OS caches; must be a no-op from here on
        lock_lines = (repo / "dvc.lock").read_text().count("\n")
        print(f"state {repo}: dvc.yaml {(repo / 'dvc.yaml').read_text().count(chr(10))} lines, dvc.lock "
              f"{lock_lines} lines, {len(_run(['dvc', 'stage', 'list'], repo).stdout.splitlines())} stages; "
              f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")  # fmt: skip
        measure(repo, "dvc stage list", ["dvc", "stage", "list"], args.repeats)
        measure(repo, f"no-op dvc repro {args.stage}", ["dvc", "repro", args.stage], args.repeats)
        measure(repo, "no-op dvc repro", ["dvc", "repro"], args.repeats)
        if args.libyaml_estimate:
            wrapper = [sys.executable, "-c", _WRAPPER, "libyaml", "repro"]
            measure(repo, "no-op dvc repro (libyaml)", wrapper, args.repeats)
        if args.breakdown:
            modes = ["ruamel"] + (["libyaml"] if args.libyaml_estimate else [])
            for mode in modes:
                parts = breakdown(repo, mode)
                total = parts.pop("total")[1]
                text = ", ".join(f"{name} {n}x {s:.2f} s" for name, (n, s) in parts.items())
                print(f"YAML parsing ({mode}) in one no-op dvc repro of {total:.2f} s: {text}")
        print(f"load average after: {os.getloadavg()[0]:.2f}")
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main()
