"""The layers import downwards only: the library never imports a stage; benchmarks take the library's code and,
of ``stages/``, only the params layer (the loaders of a workspace's ``params.yaml`` and its composition).

A benchmark that imported a stage module's logic would break when the stage is thinned or renamed, and would
measure code no library test covers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.stage_deps import ROOT, _imported_names

# what of stages/ a benchmark may import: reading params is a stage's job (DESIGN), and a benchmark run
# against a workspace reads them the way a stage does
PARAMS_LAYER = frozenset({"stages", "stages.config", "stages.compose_params"})


def _stage_imports(path: Path, module: str) -> set[str]:
    names = _imported_names(path, module)
    return {n for n in names if n == "stages" or n.startswith("stages.")}


def _outside_params_layer(names: set[str]) -> set[str]:
    """Of ``names``, those outside the params layer (``from stages.config import x`` also yields
    ``stages.config.x``)."""
    inside = tuple(m + "." for m in PARAMS_LAYER - {"stages"})
    return {n for n in names if n not in PARAMS_LAYER and not n.startswith(inside)}


def test_the_library_imports_no_stage() -> None:
    bad = {}
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        found = _stage_imports(path, module)
        if found:
            bad[str(path.relative_to(ROOT))] = sorted(found)
    assert not bad, bad


def test_benchmarks_import_only_the_params_layer_of_stages() -> None:
    bad = {}
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        found = _outside_params_layer(_stage_imports(path, "benchmarks." + path.stem))
        if found:
            bad[path.name] = sorted(found)
    assert not bad, bad


def test_the_check_sees_a_stage_import(tmp_path: Path) -> None:
    """The scan is not blind: a benchmark importing a stage's helper is found."""
    bench = tmp_path / "bench_x.py"
    bench.write_text("from stages.train_stereo import main\nfrom stages.config import read_params\n")
    found = _outside_params_layer(_stage_imports(bench, "benchmarks.bench_x"))
    assert found == {"stages.train_stereo", "stages.train_stereo.main"}


def test_the_params_layer_imports_no_library_domain() -> None:
    """Every stage imports ``stages.config``, so each module it imports is a code dependency of every stage:
    an edit there would re-run the whole graph. It imports the class-group lookup only; a domain's schema
    (``data.synth``'s SynthConfig, the detector's, the stereo network's) is loaded by the stages that read it."""
    from tests.stage_deps import import_closure

    assert import_closure("stages.config") == {"stages/__init__.py", "stages/config.py", "pipeline/__init__.py",
                                               "pipeline/classes.py"}  # fmt: skip


@pytest.mark.integration  # a fresh interpreter: the test process has torch loaded already
def test_the_merge_stages_load_no_torch() -> None:
    """The merges of infer_stereo and detect read stores only: their stage modules, and the stereo params
    schema they read, import no torch (it costs every merge run 2-3 s); the shard stages import the network
    inside their functions. The same check sees torch where a module does load it."""
    probe = "import importlib, sys\nfor m in sys.argv[1:]: importlib.import_module(m)\nprint('torch' in sys.modules)"
    for modules, loaded in ((["stages.infer_stereo", "stages.detect", "pipeline.stereo.config"], "False"),
                            (["pipeline.stereo.run"], "True")):  # fmt: skip
        proc = subprocess.run([sys.executable, "-c", probe, *modules], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.strip() == loaded, modules


@pytest.mark.integration  # a fresh interpreter: the test process has torch._dynamo loaded already
def test_a_training_run_loads_no_torch_compiler() -> None:
    """fit's optimizer and LR schedules (pipeline/train/optim.py, PointRCNN's one-cycle AdamW) are not
    torch.optim's, whose optimizers import torch._dynamo when built (1.3-2.6 s per training process). The
    same probe sees it loaded once a torch.optim optimizer is built."""
    probe = """
import sys, tempfile, torch
from pipeline.detector.schedule import one_cycle_factory
from pipeline.train import TrainSchedule, fit
data = [(torch.randn(3), torch.randn(1)) for _ in range(4)]
net = torch.nn.Linear(3, 1)
def loss(model, batch):
    x, y = batch
    return {"total": ((model(x) - y) ** 2).mean()}
with tempfile.TemporaryDirectory() as ck:
    fit(net, data, loss, TrainSchedule(epochs=2, batch_size=2, lr=1e-2, milestones=(1,)), ck)
    fit(net, data, loss, TrainSchedule(epochs=1, batch_size=2, lr=1e-2), ck + "/oc", resume=False,
        optimizer_factory=one_cycle_factory(2, 10.0, 0.4, (0.95, 0.85), 0.001))
if sys.argv[1:] == ["torch.optim"]:
    torch.optim.SGD(net.parameters(), lr=0.1)
print("torch._dynamo" in sys.modules)
"""
    for args, loaded in (([], "False"), (["torch.optim"], "True")):
        proc = subprocess.run([sys.executable, "-c", probe, *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.strip().splitlines()[-1] == loaded, args
