"""The infer_stereo stage on tiny real stores: the metrics file says what it measured, keeps timings
out, does not change on a re-run, a failed run leaves the previous output intact, and an empty val
split is a clear error."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

import pipeline.stereo.run as stereo_run
import stages.infer_stereo as infer_stage
from pipeline.stereo.config import StereoConfig, StereoTrainConfig
from pipeline.stereo.model import HD3Stereo
from pipeline.stereo.persist import save_stereo_model
from pipeline.train import seed_everything
from stages import depth_gt, ingest, mask_gt, synthesize
from stages.compose_params import compose
from stages.config import load_section

# the integration tier; the module fixture is built once: its tests share one xdist worker (--dist loadgroup)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("stereo_stages")]
ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "masks=labels", "data.synth.n_train=2", "data.synth.n_val=2", "data.synth.scale=0.25"]


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Tiny synthetic stores plus an untrained tiny stereo model file, in a scratch project dir."""
    root = tmp_path_factory.mktemp("stereo_stage")
    params_file = root / "params.yaml"
    params_file.write_text(compose(TINY, conf_dir=ROOT / "conf"))
    cwd = Path.cwd()
    os.chdir(root)
    try:
        for stage in (synthesize, ingest, depth_gt, mask_gt):
            stage.main(["--params", str(params_file)])
        params = yaml.safe_load(params_file.read_text())
        seed_everything(0)
        stereo = load_section(params, "stereo", StereoConfig)
        config = stereo.net_config(load_section(params, "profile.stereo", StereoTrainConfig))
        save_stereo_model(Path(params["paths"]["stereo_models"]) / "car.pt", HD3Stereo(config), config, {})
        yield root
    finally:
        os.chdir(cwd)


@pytest.fixture()
def in_project(project: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(project)
    return project


def _metrics(project: Path) -> dict:
    return json.loads((project / "data/metrics/stereo.json").read_text())


def test_metrics_record_settings_and_baselines_and_no_timings(in_project: Path) -> None:
    infer_stage.main(["--params", "params.yaml"])
    m = _metrics(in_project)
    s = m["settings"]
    assert s["gt"] == "sparse" and "LiDAR" in s["gt_description"]
    assert s["far_depth_m"] == 20.0
    assert s["d1"]["abs_px"] == 3.0 and s["d1"]["rel"] == 0.05
    assert s["test_masks"]["name"] == "labels" and s["test_masks"]["oracle"] is True
    assert "ORACLE" in s["test_masks"]["note"]
    assert "seconds_per_frame" not in json.dumps(m)  # timings live beside the store, not in git
    timing = json.loads((in_project / "data/derived/disparity/timing.json").read_text())
    assert timing["groups"]["car"]["network_seconds_per_frame"] > 0
    assert timing["groups"]["car"]["sgbm_seconds_per_frame"] > 0
    for name in ("sgbm", "row_median", "constant"):
        b = m["baselines"][name]
        for key in ("epe_subsets", "d1_subsets", "absrel", "silog"):
            assert set(b[key]) == {"all", "fg", "fg_far"}, (name, key)
    assert 0 < m["baselines"]["sgbm"]["no_match_rate"]["all_pixels"] < 1
    assert set(m["confidence"]["bands"]) == {"0-20m", "20-40m", "40+m"}


def test_rerun_leaves_the_metrics_file_unchanged(in_project: Path) -> None:
    infer_stage.main(["--params", "params.yaml"])
    first = (in_project / "data/metrics/stereo.json").read_bytes()
    infer_stage.main(["--params", "params.yaml"])
    assert (in_project / "data/metrics/stereo.json").read_bytes() == first


def test_failed_run_leaves_the_previous_output_intact(in_project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    infer_stage.main(["--params", "params.yaml"])
    out = in_project / "data/derived/disparity"
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    metrics_before = (in_project / "data/metrics/stereo.json").read_bytes()

    def dies_mid_way(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise KeyboardInterrupt("killed")  # the run dies while inferring, before any store is complete

    monkeypatch.setattr(stereo_run, "infer_store", dies_mid_way)  # the library runner the stage calls
    with pytest.raises(KeyboardInterrupt):
        infer_stage.main(["--params", "params.yaml"])
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    assert (in_project / "data/metrics/stereo.json").read_bytes() == metrics_before


def test_empty_val_split_is_a_clear_error(project: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    params = yaml.safe_load((project / "params.yaml").read_text())
    for key in ("synthetic_root", "depth_gt", "masks_gt", "stereo_models"):
        params["paths"][key] = str(project / params["paths"][key])
    params["data"]["root"] = str(project / params["data"]["root"])
    params["data"]["splits"] = ["train"]  # a frames store without a val split
    params["masks"]["store"] = params["paths"]["masks_gt"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.chdir(tmp_path)
    ingest.main(["--params", "params.yaml"])
    with pytest.raises(ValueError, match="val split is missing or has no frames"):
        infer_stage.main(["--params", "params.yaml"])
    # a test-time masks store without val (built from the train-only frames) beside frames with val
    params["paths"]["masks_gt"] = str(tmp_path / "masks_train.zarr")
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    mask_gt.main(["--params", "params.yaml"])
    params["data"]["splits"] = ["train", "val"]
    params["masks"]["store"] = params["paths"]["masks_gt"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    ingest.main(["--params", "params.yaml"])
    with pytest.raises(ValueError, match=r"masks=labels: the test-time mask store .*masks_train.zarr has no val split"):
        infer_stage.main(["--params", "params.yaml"])


def test_train_stage_logs_dense_val_metrics_and_epoch_lines(in_project: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stages import train_stereo

    train_stereo.main(["--group", "car", "--params", "params.yaml"])
    err = capsys.readouterr().err
    assert "epoch 1/1  step 1/1" in err and "val_dense/epe" in err and "left ~" in err
    logged = json.loads((in_project / "data/logs/stereo_car/metrics.json").read_text())
    assert "val" not in logged and {"epe", "d1", "epe_fg", "level0_epe"} <= set(logged["val_dense"])
    assert (in_project / "data/models/stereo/car.pt").is_file()
    assert not (in_project / "data/checkpoints/stereo_car").exists()


def test_shared_epochs_train_one_decoder_then_both_split_ones(in_project: Path, capsys: pytest.CaptureFixture[str]
                                                                ) -> None:  # fmt: skip
    """profile.stereo.shared_epochs=1 of 2: a single-decoder phase, then the split model started from it;
    one model file with both phases' steps, one continuous log, no checkpoints left."""
    from pipeline.stereo.persist import load_stereo_model
    from stages import train_stereo

    params = yaml.safe_load((in_project / "params.yaml").read_text())
    params["profile"]["stereo"].update(epochs=2, shared_epochs=1)
    for key in ("stereo_models", "logs_dir", "checkpoints_dir"):
        params["paths"][key] = str(in_project / "shared" / key)
    (in_project / "shared.yaml").write_text(yaml.safe_dump(params))
    train_stereo.main(["--group", "car", "--params", "shared.yaml"])
    err = capsys.readouterr().err
    assert "shared epoch 1/1  step 1/1" in err and "split epoch 1/1  step 1/1" in err
    model, meta = load_stereo_model(in_project / "shared/stereo_models/car.pt")
    assert model.config.split and len(model.decoders) == 2
    assert meta["steps"] == 2 and meta["shared_epochs"] == 1
    assert [(h["phase"], h["epoch"], h["step"]) for h in meta["history"]] == [("shared", 0, 1), ("split", 1, 2)]
    tsv = in_project / "shared/logs_dir/stereo_car/plots/metrics/train/total.tsv"
    assert [line.split("\t")[0] for line in tsv.read_text().splitlines()[1:]] == ["1", "2"]
    assert not (in_project / "shared/checkpoints_dir/stereo_car").exists()


def test_shared_epochs_must_leave_a_split_epoch(in_project: Path) -> None:
    from stages import train_stereo
    from stages.config import ParamsError

    params = yaml.safe_load((in_project / "params.yaml").read_text())
    params["profile"]["stereo"].update(epochs=2, shared_epochs=2)
    with pytest.raises(ParamsError, match=r"profile.stereo.shared_epochs' must be in 0..1"):
        train_stereo.train("car", params)


def test_shared_epochs_run_killed_in_the_split_phase_resumes_to_the_same_model(
    in_project: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run that dies in its split phase (after the shared phase and one split epoch) and is started
    again ends with the weights of an uninterrupted run: the shared phase comes back from its final
    checkpoint, the split phase from its last one."""
    import torch

    import pipeline.stereo.training as training
    from pipeline.train import StepInfo
    from stages import train_stereo

    def params_for(name: str) -> dict:
        params = yaml.safe_load((in_project / "params.yaml").read_text())
        params["profile"]["stereo"].update(epochs=3, shared_epochs=1)
        params["paths"]["stereo_models"] = str(in_project / name / "models")
        params["paths"]["logs_dir"] = str(in_project / name / "logs")
        params["paths"]["checkpoints_dir"] = str(in_project / "resume_ckpt")
        return params

    train_stereo.train("car", params_for("clean"))
    real_fit, calls = training.fit, []

    def dying_fit(*args: object, **kwargs: object) -> object:
        calls.append(1)
        if len(calls) == 2:  # the split phase: die after its first epoch's checkpoint
            inner = kwargs.get("on_step")  # the stage's own hook, if any (its epoch lines are fit's)

            def on_step(info: StepInfo) -> None:
                if inner is not None:
                    inner(info)  # type: ignore[operator]
                if info.step == 2:
                    raise RuntimeError("killed")

            kwargs["on_step"] = on_step
        return real_fit(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(training, "fit", dying_fit)
    with pytest.raises(RuntimeError, match="killed"):
        train_stereo.train("car", params_for("resumed"))
    assert (in_project / "resume_ckpt/stereo_car/shared/last.pt").is_file()
    assert (in_project / "resume_ckpt/stereo_car/split/last.pt").is_file()
    monkeypatch.setattr(training, "fit", real_fit)
    train_stereo.train("car", params_for("resumed"))
    a = torch.load(in_project / "clean/models/car.pt", weights_only=False)
    b = torch.load(in_project / "resumed/models/car.pt", weights_only=False)
    sa, sb = a["state_dict"], b["state_dict"]
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    steps = [line.split("\t")[0] for line in (in_project / "resumed/logs/stereo_car/plots/metrics/train/total.tsv")
             .read_text().splitlines()[1:]]  # fmt: skip
    assert steps == ["1", "2", "3"]
