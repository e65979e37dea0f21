"""The disparity refinement options of the clouds (``min_confidence``, ``instance_fit``), by hand: a plane
with outliers is recovered, other pixels are untouched, the store names the options it was built with."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.clouds.build import (
    build_clouds,
    drop_unconfident,
    fit_instance_planes,
    refine_disparity,
    robust_plane,
)
from pipeline.store import CLOUDS, StoreReader
from tests.clouds.conftest import Stores, clouds_config

PARAMS = clouds_config(camera_height=1.6, min_inliers=50)


def test_robust_plane_recovers_a_plane_through_outliers() -> None:
    """d = 0.02 u - 0.01 v + 12 on 400 pixels, a fifth of them 4 px off: the fit is the plane, where a
    least-squares fit is pulled ~0.8 px."""
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 60, 400), rng.uniform(0, 30, 400)
    d = 0.02 * u - 0.01 * v + 12.0
    bad = rng.random(400) < 0.2
    noisy = np.where(bad, d + 4.0, d)
    a, b, c = robust_plane(u, v, noisy, np.ones(400))
    assert (a, b, c) == pytest.approx((0.02, -0.01, 12.0), abs=1e-6)
    ls = np.linalg.lstsq(np.stack([u, v, np.ones(400)], 1), noisy, rcond=None)[0]
    assert abs(ls[2] - 12.0) > 0.3  # the outliers pull an unweighted fit
    # a zero prior weight on the outliers alone suffices too; no weight at all gives the median constant
    assert robust_plane(u, v, noisy, (~bad).astype(float), iterations=0) == pytest.approx([0.02, -0.01, 12.0], abs=1e-9)
    assert robust_plane(u[:2], v[:2], np.array([3.0, 5.0]), np.ones(2)) == pytest.approx([0.0, 0.0, 3.0])


def test_fit_instance_planes_touches_only_foreground_instances_with_enough_pixels() -> None:
    h, w = 40, 60
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    plane = (0.05 * cols + 0.02 * rows + 8.0).astype(np.float32)
    d = np.full((h, w), 3.0, np.float32)  # background
    instance = np.zeros((h, w), np.uint16)
    instance[5:25, 5:35] = 1  # a car: the plane, with outliers and two invalid pixels
    instance[30:38, 40:58] = 2  # not of the group: keeps its values
    instance[2:4, 50:52] = 3  # a car of 4 pixels: too small to fit
    d[instance == 1] = plane[instance == 1]
    d[5:25:4, 5:35:3] += 2.5
    d[6, 6] = d[7, 7] = 0.0
    d[instance == 2] = 20.0 + np.arange(int((instance == 2).sum()), dtype=np.float32) % 3
    d[instance == 3] = np.array([1.5, 9.0, 2.0, 30.0], np.float32)
    conf = np.ones((h, w), np.float32)
    lookup = np.array([False, True, False, True])
    out = fit_instance_planes(d, conf, instance, lookup, min_disparity=1.0, min_pixels=20)
    car = (instance == 1) & (d > 0)
    np.testing.assert_allclose(out[car], plane[car], atol=1e-4)  # the outliers put back on the plane
    assert out[6, 6] == 0.0 and out[7, 7] == 0.0  # invalid stays invalid
    keep = ~(instance == 1)
    np.testing.assert_array_equal(out[keep], d[keep])
    assert d[5, 5] != plane[5, 5]  # the input is not modified in place


def test_drop_unconfident_and_the_order_of_the_options() -> None:
    d = np.full((4, 4), 10.0, np.float32)
    conf = np.array([[0.1, 0.6, 0.9, 0.2]] * 4, np.float32)
    fg = np.zeros((4, 4), bool)
    fg[:2] = True
    out = drop_unconfident(d, conf, fg, 0.5)
    assert (out[:2, [0, 3]] == 0).all() and (out[:2, [1, 2]] == 10).all() and (out[2:] == 10).all()
    np.testing.assert_array_equal(refine_disparity(d, conf, np.where(fg, 1, 0).astype(np.uint16),
                                                   np.array([False, True]), PARAMS), d)  # fmt: skip
    # the drop comes first, so the fit sees only the confident pixels: three of four foreground columns hold
    # 20 px at confidence 0.8, the fourth 10 px at 0.95; a fit over all of them pulls the fourth off 10
    d = np.tile(np.array([20.0, 20.0, 20.0, 10.0], np.float32), (8, 1))
    conf = np.tile(np.array([0.8, 0.8, 0.8, 0.95], np.float32), (8, 1))
    instance = np.zeros((8, 4), np.uint16)
    instance[:6] = 1
    lookup = np.array([False, True])
    both = refine_disparity(d, conf, instance, lookup, replace(PARAMS, min_confidence=0.9, instance_fit="plane",
                                                                 instance_fit_min_pixels=3))  # fmt: skip
    assert (both[:6, :3] == 0).all() and both[:6, 3] == pytest.approx(10.0) and (both[6:] == d[6:]).all()
    fit_all = refine_disparity(d, conf, instance, lookup, replace(PARAMS, instance_fit="plane",
                                                                    instance_fit_min_pixels=3))  # fmt: skip
    assert (np.abs(fit_all[:6, 3] - 10.0) > 1.0).all()  # fitting before the drop would move the kept column


def test_refinement_params_are_checked() -> None:
    with pytest.raises(ValueError, match="instance_fit must be one of"):
        replace(PARAMS, instance_fit="median")
    with pytest.raises(ValueError, match="min_confidence must lie in"):
        replace(PARAMS, min_confidence=1.5)
    with pytest.raises(ValueError, match="source 'lidar' has none"):
        replace(PARAMS, source="lidar", instance_fit="plane")
    assert PARAMS.refinement() == {} and not PARAMS.refines()


def test_refined_clouds_keep_an_exact_car_drop_an_unconfident_one_and_name_their_options(stores: Stores,
                                                                                         tmp_path) -> None:  # fmt: skip
    """The world's car is a plane of constant disparity at confidence 0.95 (0.8 elsewhere): a plane fit with a
    0.9 threshold gives the same points; a 0.96 threshold drops the car's points and keeps the ground."""
    runs = {"clean": PARAMS, "fitted": replace(PARAMS, instance_fit="plane", min_confidence=0.9),
            "dropped": replace(PARAMS, min_confidence=0.96)}  # fmt: skip
    for name, params in runs.items():
        build_clouds(stores.frames, stores.masks, tmp_path / f"{name}.zarr", ["Car"], params,
                     disparity=stores.disparity, progress=False)  # fmt: skip
    clean, fitted, dropped = (StoreReader(tmp_path / f"{n}.zarr", CLOUDS) for n in runs)
    points = {n: r.split("val").ragged("points", 0) for n, r in zip(runs, (clean, fitted, dropped), strict=True)}
    kinds = {n: r.split("val").ragged("points", 0, "kind") for n, r in zip(runs, (clean, fitted, dropped), strict=True)}
    assert (kinds["clean"] == 0).sum() > 50
    np.testing.assert_allclose(points["fitted"], points["clean"], atol=1e-4)
    assert (kinds["dropped"] == 0).sum() == 0 and (kinds["dropped"] == 1).sum() == (kinds["clean"] == 1).sum()
    assert "refinement" not in clean.attrs
    assert fitted.attrs["refinement"] == {"min_confidence": 0.9, "instance_fit": "plane", "instance_fit_min_pixels": 20}
    assert fitted.attrs["params"] == clean.attrs["params"]  # the construction knobs are the same
