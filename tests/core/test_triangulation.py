"""RANSAC triangulation: exact on real calibrations, robust to outliers, correct bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from eh_core.cameras import OpenCVFisheyeCamera, PosedCamera
from eh_core.realdata import load_panoptic, load_shelf
from eh_core.metrics.joints import mpjpe
from eh_core.triangulation import TriangulationResult, triangulate


def _fisheye_ring(num_cameras: int, radius: float = 4.0) -> list[PosedCamera]:
    """GoPro-like 4K fisheye cameras (COLMAP OPENCV_FISHEYE) on a ring, looking at the centre."""
    cams = []
    for k in range(num_cameras):
        a = 2 * np.pi * k / num_cameras
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 2.0 + 0.5 * np.sin(2 * a)])
        K = np.array([[1800.0 + 30 * k, 0, 1920], [0, 1800.0 + 30 * k, 1080], [0, 0, 1]])
        model = OpenCVFisheyeCamera(K, (0.05, -0.01, 0.002, -0.0005), 3840, 2160)
        cams.append(PosedCamera.look_at(model, centre))
    return cams


def _project(cameras, points) -> np.ndarray:
    """(C, N, 2) pixels, NaN where a point does not land in the image."""
    pixels = np.stack([cam.world_to_pixel(points) for cam in cameras])
    inside = np.stack([cam.model.is_in_image(p) for cam, p in zip(cameras, pixels)])
    pixels[~inside] = np.nan
    return pixels


def _corrupt(cameras, pixels, rng, noise_px=2.0, outlier_rate=0.1):
    """2 px Gaussian noise, and ``outlier_rate`` of the observations replaced by a uniformly random
    pixel of the image (a gross 2D-estimator error). Returns pixels and the (C, N) outlier mask."""
    noisy = pixels + rng.normal(0.0, noise_px, pixels.shape)
    outlier = (rng.random(pixels.shape[:2]) < outlier_rate) & np.isfinite(pixels[..., 0])
    for c, cam in enumerate(cameras):
        idx = np.flatnonzero(outlier[c])
        noisy[c, idx] = rng.uniform((0, 0), (cam.model.width - 1, cam.model.height - 1), (idx.size, 2))
    return noisy, outlier


def test_shelf_actor2d_triangulates_back_to_actor3d(realdata):
    shelf = load_shelf(realdata / "shelf_mmpose")
    num_cameras = len(shelf.cameras)
    pixels = shelf.actor2d.reshape(num_cameras, -1, 2)
    truth = shelf.actor3d.reshape(-1, 3)
    result = triangulate(pixels, shelf.cameras)
    annotated = np.isfinite(truth).all(1)
    assert annotated.sum() == 84  # 2 actors x 3 frames x 14 joints are annotated in the excerpt
    assert np.array_equal(result.valid, annotated)
    error = np.linalg.norm(result.points3d[annotated] - truth[annotated], axis=1)
    # The acceptance bound. actor2D are the projections of actor3D, rounded by the dataset to
    # ~0.01 px; we measure 0.04 mm.
    assert error.max() < 1e-3
    assert np.nanmax(result.reprojection_error_px) < 0.1  # ~0.01 px rounding of actor2D
    assert result.inliers[:, annotated].all()  # every view is an inlier of an exact projection


def test_panoptic_noise_and_outliers_under_10mm(realdata):
    panoptic = load_panoptic(realdata / "panoptic" / "160906_band1")
    joints = panoptic.joints[panoptic.confidence > 0.1]  # (106, 3) reconstructed GT joints
    pixels = _project(panoptic.cameras, joints)  # 31 HD cameras, OpenCV distortion
    rng = np.random.default_rng(7)
    noisy, outlier = _corrupt(panoptic.cameras, pixels, rng)
    result = triangulate(noisy, panoptic.cameras)
    assert result.valid.all()
    # The acceptance bound is 10 mm; with 14-31 views per joint we measure ~2 mm.
    assert mpjpe(result.points3d, joints) < 0.010
    # Every outlier is rejected, except one that landed by chance within the threshold of the
    # true projection (a random pixel does so with probability ~6e-4): 25 px = 20 + noise margin.
    far = np.linalg.norm(noisy - pixels, axis=2) > 25.0
    assert not result.inliers[outlier & far].any()
    genuine = np.isfinite(pixels[..., 0]) & ~outlier
    assert result.inliers[genuine].mean() > 0.99  # 2 px noise is far inside 20 px
    # Outliers matter: all views, Huber-weighted but without RANSAC, has joints several times
    # further off (measured over five seeds: worst joint 38-115 mm against 4-8 mm).
    plain = triangulate(noisy, panoptic.cameras, method="dlt")
    worst = np.linalg.norm(result.points3d - joints, axis=1).max()
    assert np.linalg.norm(plain.points3d - joints, axis=1).max() > 3 * worst


def test_exact_fisheye_projections_are_recovered():
    rng = np.random.default_rng(0)
    cameras = _fisheye_ring(6)
    points = rng.uniform((-1.5, -1.5, 0.0), (1.5, 1.5, 2.0), (500, 3))
    result = triangulate(_project(cameras, points), cameras)
    assert result.valid.all()
    # float64 through a fisheye model: the ray/pixel round trip is exact to ~1e-9 px
    assert np.abs(result.points3d - points).max() < 1e-6
    assert result.reprojection_error_px.max() < 1e-6


def test_outliers_are_flagged_and_2px_noise_is_averaged():
    rng = np.random.default_rng(1)
    cameras = _fisheye_ring(8)
    points = rng.uniform((-1.5, -1.5, 0.0), (1.5, 1.5, 2.0), (3000, 3))
    pixels = _project(cameras, points)
    noisy, outlier = _corrupt(cameras, pixels, rng, noise_px=2.0, outlier_rate=0.2)
    result = triangulate(noisy, cameras)
    assert isinstance(result, TriangulationResult)
    assert result.points3d.shape == (3000, 3) and result.inliers.shape == (8, 3000)
    # Four or more good views remain for all but a handful of points at 20 % outliers.
    assert result.valid.mean() > 0.99
    far = np.linalg.norm(noisy - pixels, axis=2) > 25.0  # see the Panoptic test
    assert not result.inliers[outlier & far].any()
    # 2 px at f = 1800 px and 4 m is ~4.5 mm per view; 6+ views average it down to ~3 mm.
    assert mpjpe(result.points3d, points) < 0.006
    # The reported error is the mean pixel error through each camera's own model.
    n = int(np.flatnonzero(result.valid)[0])
    views = np.flatnonzero(result.inliers[:, n])
    own = [np.linalg.norm(cameras[c].world_to_pixel(result.points3d[n]) - noisy[c, n]) for c in views]
    assert result.reprojection_error_px[n] == pytest.approx(np.mean(own), rel=1e-9)


def test_min_views_missing_and_zero_confidence():
    cameras = _fisheye_ring(4)
    points = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.5], [0.5, 0.5, 0.5]])
    pixels = _project(cameras, points)
    pixels[2:, 0] = np.nan  # point 0: two views left
    pixels[1:, 1] = np.nan  # point 1: one view left -> cannot be triangulated
    conf = np.ones((4, 3))
    conf[0, 2] = 0.0  # conf 0 is missing, like NaN
    result = triangulate(pixels, cameras, conf)
    assert result.valid.tolist() == [True, False, True]
    assert np.isnan(result.points3d[1]).all() and np.isnan(result.reprojection_error_px[1])
    assert result.inliers[:, 0].tolist() == [True, True, False, False]
    assert not result.inliers[0, 2]
    assert np.abs(result.points3d[[0, 2]] - points[[0, 2]]).max() < 1e-6
    strict = triangulate(pixels, cameras, conf, min_views=3)
    assert strict.valid.tolist() == [False, False, True]
    assert np.isnan(strict.points3d[0]).all()


def test_confidence_weights_the_solution():
    cameras = _fisheye_ring(3)
    point = np.array([[0.2, 0.1, 1.2]])
    pixels = _project(cameras, point)
    pixels[0, 0] += (4.0, 0.0)  # a 4 px error in view 0, inside the inlier threshold
    trusted = triangulate(pixels, cameras, np.array([[1.0], [1.0], [1.0]]))
    distrusted = triangulate(pixels, cameras, np.array([[0.05], [1.0], [1.0]]))
    # Down-weighting the erroneous view moves the point towards the truth (by > 1 mm here).
    err_trusted = np.linalg.norm(trusted.points3d - point)
    err_distrusted = np.linalg.norm(distrusted.points3d - point)
    assert err_distrusted < err_trusted - 1e-3


def test_camera_pairs_are_sampled_beyond_twenty_cameras():
    rng = np.random.default_rng(2)
    cameras = _fisheye_ring(24)  # 276 pairs > 190: a seeded sample of 190 pairs
    points = rng.uniform((-1.0, -1.0, 0.5), (1.0, 1.0, 1.5), (400, 3))
    noisy, outlier = _corrupt(cameras, _project(cameras, points), rng, outlier_rate=0.3)
    first = triangulate(noisy, cameras)
    again = triangulate(noisy, cameras)
    assert np.array_equal(first.points3d, again.points3d)  # deterministic (seeded)
    far = np.linalg.norm(noisy - _project(cameras, points), axis=2) > 25.0  # see the Panoptic test
    assert first.valid.all() and not first.inliers[outlier & far].any()
    assert mpjpe(first.points3d, points) < 0.005  # ~2 px over ~17 good views


def test_bad_input_is_refused():
    cameras = _fisheye_ring(2)
    with pytest.raises(ValueError, match=r"points2d must be \(C, N, 2\)"):
        triangulate(np.zeros((2, 5)), cameras)
    with pytest.raises(ValueError, match="3 cameras for points2d of 2 views"):
        triangulate(np.zeros((2, 5, 2)), cameras + cameras[:1])
    with pytest.raises(ValueError, match="conf must be"):
        triangulate(np.zeros((2, 5, 2)), cameras, np.ones((2, 4)))
    with pytest.raises(ValueError, match="method"):
        triangulate(np.zeros((2, 5, 2)), cameras, method="svd")
    with pytest.raises(ValueError, match="min_views"):
        triangulate(np.zeros((2, 5, 2)), cameras, min_views=1)


def _near_and_far_views(rng, num_points=400):
    """Points seen by a ring of 6 cameras at 4 m, each observation with an OKS-like error: a
    pixel sigma proportional to the camera's focal length over the point's depth, i.e. about the
    same error in metres (3 cm) from every view. Returns cameras, points, noisy pixels, sigma."""
    cameras = _fisheye_ring(6)
    points = rng.uniform((-3.0, -3.0, 0.5), (3.0, 3.0, 1.5), (num_points, 3))  # near some cameras
    pixels = _project(cameras, points)
    depth = np.stack([np.linalg.norm(points - cam.center, axis=1) for cam in cameras])  # (C, N)
    sigma = 1800.0 * 0.03 / depth
    return cameras, points, pixels + rng.normal(0.0, 1.0, pixels.shape) * sigma[..., None], sigma


def test_noise_weights_views_by_their_expected_error_and_reports_the_uncertainty():
    rng = np.random.default_rng(5)
    cameras, points, noisy, sigma = _near_and_far_views(rng)
    # Gates and Huber scales wide enough that neither run rejects or robust-weights a view: the
    # difference is the weighting alone.
    wide = dict(inlier_threshold_px=1e4, refine_iterations=10)
    pixels = triangulate(noisy, cameras, huber_delta_px=1e4, **wide)
    weighted = triangulate(noisy, cameras, noise_px=sigma, huber_delta_sigmas=1e4, **wide)
    rms = lambda r: np.sqrt(np.mean(np.sum((r.points3d - points) ** 2, axis=1)))  # noqa: E731
    # In pixels the near views (large pixel errors) dominate; weighted, every view counts as its
    # metric precision, which is equal here: measured 3.14 vs 2.70 cm rms.
    assert rms(weighted) < 0.92 * rms(pixels), (rms(weighted), rms(pixels))
    # The uncertainty is the first-order 3D error: its rms matches the actual error's within 15 %.
    ratio = np.sqrt(np.mean(weighted.uncertainty**2)) / rms(weighted)
    assert 0.85 < ratio < 1.15, ratio


def test_the_sigma_gate_rejects_what_the_pixel_gate_lets_through():
    cameras = _fisheye_ring(6)
    point = np.array([[0.2, 0.1, 1.2]])
    pixels = _project(cameras, point)
    pixels[0, 0] += (10.0, 0.0)  # 10 px off: inside the 20 px gate, 20 sigmas of a 0.5 px keypoint
    sigma = np.full((6, 1), 0.5)
    plain = triangulate(pixels, cameras, noise_px=sigma)
    gated = triangulate(pixels, cameras, noise_px=sigma, inlier_threshold_sigmas=6.0)
    assert plain.inliers[:, 0].all()
    assert gated.inliers[:, 0].tolist() == [False] + [True] * 5
    assert np.linalg.norm(gated.points3d - point) < 1e-4 < np.linalg.norm(plain.points3d - point)
    with pytest.raises(ValueError, match="inlier_threshold_sigmas needs noise_px"):
        triangulate(pixels, cameras, inlier_threshold_sigmas=6.0)
    with pytest.raises(ValueError, match=r"noise_px must be \(C, N\)"):
        triangulate(pixels, cameras, noise_px=np.ones((4, 2)))
