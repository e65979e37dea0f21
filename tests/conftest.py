"""Shared fixtures: a real KITTI calibration (frame 000000 of the object training set, as published); and
the order the work starts in under ``--dist loadgroup``: the longest xdist groups first."""

from __future__ import annotations

import os

import pytest

from pipeline.kitti.calib import Calibration, parse_calib

# `pytest -n 2` gives each xdist worker one of the machine's cores: torch in the workers and in every process a
# test starts (stages under `dvc repro`, torchrun ranks, killed and resumed runs) runs one thread, so the two
# workers' thread pools never contend for the cores (OpenMP's idle threads spin), and the tiny test networks
# (per-op overhead) run as fast as they can. The one place the tests set it; before any test imports torch.
os.environ["OMP_NUM_THREADS"] = "1"

# KITTI object training/calib/000000.txt (published values).
KITTI_CALIB_000000 = """\
P0: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 0.000000000000e+00 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.797842000000e+02 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 4.575831000000e+01 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 -3.454157000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.981016000000e-03
P3: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.341081000000e+02 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 2.330660000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.201153000000e-03
R0_rect: 9.999128000000e-01 1.009263000000e-02 -8.511932000000e-03 -1.012729000000e-02 9.999406000000e-01 -4.037671000000e-03 8.470675000000e-03 4.123522000000e-03 9.999556000000e-01
Tr_velo_to_cam: 6.927964000000e-03 -9.999722000000e-01 -2.757829000000e-03 -2.457729000000e-02 -1.162982000000e-03 2.749836000000e-03 -9.999955000000e-01 -6.127237000000e-02 9.999753000000e-01 6.931141000000e-03 -1.143899000000e-03 -3.321029000000e-01
Tr_imu_to_velo: 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
"""


# The xdist groups (one work unit each under --dist loadgroup) that start first, in this order: the smoke run's
# build and checks on one worker; on the other, the kill, fan-out, detector-stage and stereo-stage tests and the
# static checks (together a little longer than the build: on a fresh clone numba compiles every kernel in it and
# mypy has no cache) and then the smoke run's second half, which needs the build; then the other module fixtures.
# Every other test follows, in collection order.
FIRST = ("numba-synth", "numba-other", "smoke", "kill", "fanout", "detector_stages", "static", "stereo_stages",
         "smoke-overrides", "submission")
# Pure-function modules that compile numba kernels in process, into this checkout's cache (.cache/numba), first:
# every test project copies that cache when it is made (tests/shared.py: seed_numba_cache), so on a fresh clone
# the projects made after them load the kernels instead of each compiling them again (the renderer's alone ~11 s).
NUMBA_FIRST = {
    "numba-synth": ("tests/synth/test_synth_frame.py", "tests/synth/test_synth_raycast.py"),
    "numba-other": ("tests/clouds/test_clouds_build.py", "tests/clouds/test_points_planes.py", "tests/eval_kitti/test_iou.py",
                    "tests/eval_kitti/test_kitti_parity.py", "tests/detector/test_detector_ops.py"),
}  # fmt: skip


def pytest_configure(config: pytest.Config) -> None:
    if getattr(config.option, "dist", None) == "loadgroup":
        config.option.loadscopereorder = False  # xdist would order the units by their number of tests


def _group(item: pytest.Item) -> str | None:
    mark = item.get_closest_marker("xdist_group")
    return str(mark.args[0]) if mark is not None and mark.args else None


@pytest.hookimpl(tryfirst=True)  # before xdist names each item's group in its node id
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        path = item.nodeid.split("::")[0]
        for group, modules in NUMBA_FIRST.items():
            if path in modules and _group(item) is None:
                item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: FIRST.index(g) if (g := _group(item)) in FIRST else len(FIRST))


@pytest.fixture
def kitti_calib_text() -> str:
    return KITTI_CALIB_000000


@pytest.fixture
def kitti_calib() -> Calibration:
    return parse_calib(KITTI_CALIB_000000, "000000.txt")
