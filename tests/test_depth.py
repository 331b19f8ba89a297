import numpy as np

from pipeline.perception.depth import DepthEstimate, NoDepth, estimate_depth
from pipeline.perception.geometry import d455_depth_sigma_m


def test_ignores_background_pixels_inside_the_box():
    rng = np.random.default_rng(0)
    depth = np.full((60, 60), 14.0, np.float32)  # background wall at 14 m
    yy, xx = np.mgrid[0:60, 0:60] + 0.5
    disc = (xx - 30) ** 2 + (yy - 30) ** 2 <= 4.0**2
    depth[disc] = 5.0 + rng.normal(0, d455_depth_sigma_m(5.0), disc.sum())
    depth[(rng.random((60, 60)) < 0.2)] = 0.0  # holes
    est = estimate_depth(depth, (30.0, 30.0), 4.0)  # square window includes the wall in its corners
    assert isinstance(est, DepthEstimate)
    # Ball surface at 5 m plus the surface-to-centre offset; the wall (14 m) must not pull it.
    assert abs(est.z_m - (5.0 + 0.0223)) < 0.05
    assert 0.005 <= est.sigma_z_m < 0.2


def test_reports_no_depth_when_all_samples_invalid_or_too_close():
    depth = np.zeros((20, 20), np.float32)
    depth[8:12, 8:12] = 0.2  # nearer than the D455 minimum range
    est = estimate_depth(depth, (10.0, 10.0), 2.0)
    assert isinstance(est, NoDepth) and est.reason == "no_valid_samples"
    assert isinstance(estimate_depth(depth, (-50.0, 10.0), 2.0), NoDepth)


def test_sigma_grows_with_range():
    near = estimate_depth(np.full((9, 9), 2.0, np.float32), (4.5, 4.5), 3.0)
    far = estimate_depth(np.full((9, 9), 8.0, np.float32), (4.5, 4.5), 3.0)
    assert far.sigma_z_m > 4 * near.sigma_z_m
