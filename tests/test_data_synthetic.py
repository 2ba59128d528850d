"""Synthetic sources: the ground truth is exact (the right view warped by it gives back the left view, once the
right camera's exposure is matched), the occlusion masks are right, the sources are deterministic, the street looks
like a street, not noise, and it is as hard as real driving: each camera has its own exposure, white balance and
noise, the sky has no texture, thin posts stand in front of the background, and StereoSGBM fails on it about as
often as on KITTI."""
import cv2
import numpy as np
import pytest

from osn.baselines import sgbm
from osn.data import CONDITIONS, driving, open_source, random_dot, seasons
from osn.metrics import disparity_metrics

SIZE = dict(height=64, width=128)


def warped_right(frame, disp=None):
    """The right view sampled at x - d (bilinear): the left view where d is right."""
    disp = frame.disp if disp is None else disp
    h, w = disp.shape
    xs = (np.arange(w, dtype=np.float32)[None, :] - np.nan_to_num(disp)).astype(np.float32)
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, 1)
    return cv2.remap(frame.right, xs, ys, cv2.INTER_LINEAR)


def exposure_ratio(frame):
    """(3,) least-squares gain per colour that takes the warped right view to the left one on the noc pixels."""
    left, right = frame.left[frame.noc], warped_right(frame)[frame.noc]
    return (left * right).sum(0) / (right * right).sum(0)


def warp_error(frame, disp=None, gain=None):
    """Per-pixel mean |left - gain * right sampled at x - d| (gain: the right camera's exposure matched, or 1)."""
    return np.abs((1 if gain is None else gain) * warped_right(frame, disp) - frame.left).mean(2)


def autocorrelation(image):
    grey = image.mean(2)
    return np.corrcoef(grey[:, :-1].ravel(), grey[:, 1:].ravel())[0, 1]


def assert_frame_shapes(frame, h, w):
    assert frame.left.shape == frame.right.shape == (h, w, 3)
    assert frame.left.dtype == frame.right.dtype == frame.disp.dtype == np.float32
    assert frame.valid.dtype == frame.noc.dtype == bool and frame.valid.shape == (h, w)
    assert 0 <= frame.left.min() and frame.left.max() <= 1


def test_random_dot_ground_truth_is_exact_where_visible_and_wrong_where_occluded():
    frame = random_dot(frames=4, **SIZE)[3]
    assert_frame_shapes(frame, 64, 128)
    error = warp_error(frame)
    assert error[frame.noc].max() < 1e-6
    occluded = frame.valid & ~frame.noc
    assert occluded.any() and (frame.noc <= frame.valid).all()
    assert error[occluded].mean() > 0.3                     # random dots: half the occluded pixels differ
    assert len(np.unique(frame.disp)) >= 3 and frame.disp.max() <= 128 // 8


def test_random_dot_is_deterministic_moves_and_can_stand_still():
    a, b = random_dot(frames=6, seed=3, **SIZE), random_dot(frames=6, seed=3, **SIZE)
    assert np.array_equal(a[5].left, b[5].left) and np.array_equal(a[5].disp, b[5].disp)
    assert not np.array_equal(a[5].left, random_dot(frames=6, seed=4, **SIZE)[5].left)
    assert not np.array_equal(a[0].disp, a[5].disp)
    still = random_dot(frames=6, static=True, **SIZE)
    assert np.array_equal(still[0].left, still[5].left) and np.array_equal(still[0].disp, still[5].disp)
    assert len(a) == 6 and [f.name for f in a][:2] == ["random_dot/000000", "random_dot/000001"]


def test_driving_ground_truth_reconstructs_the_left_view():
    frame = driving(frames=12, **SIZE)[11]
    assert_frame_shapes(frame, 64, 128)
    gain = exposure_ratio(frame)
    error = warp_error(frame, gain=gain)
    occluded = frame.valid & ~frame.noc
    assert error[frame.noc].mean() < 0.03                   # noise, vignetting, motion blur, reflections on cars
    assert error[occluded].mean() > 3 * error[frame.noc].mean()
    assert warp_error(frame, frame.disp + 2, gain)[frame.noc].mean() > 2.5 * error[frame.noc].mean()
    assert (frame.noc <= frame.valid).all() and occluded.any()
    assert not frame.valid[0].all() and frame.valid[-1].all()           # sky unknown, road known
    assert np.isnan(frame.disp[~frame.valid]).all()


def test_driving_is_rectified_kitti_like_and_within_max_disp():
    frame = driving(frames=1, **SIZE)[0]
    assert frame.baseline == pytest.approx(0.54) and frame.focal == pytest.approx(0.581 * 128)
    assert np.nanmax(frame.disp) <= 128 / 8
    near = driving(frames=1, max_disp=6, **SIZE)[0]
    assert np.nanmax(near.disp) <= 6 and near.baseline < 0.54


def test_driving_is_deterministic_and_the_camera_moves():
    a = driving(frames=8, seed=1, **SIZE)
    assert np.array_equal(a[7].left, driving(frames=8, seed=1, **SIZE)[7].left)
    assert not np.array_equal(a[7].left, driving(frames=8, seed=2, **SIZE)[7].left)
    assert not np.array_equal(a[0].disp, a[7].disp, equal_nan=True)
    assert np.array_equal(a[3].left, driving(frames=400, seed=1, **SIZE)[3].left)   # a longer video, the same street


def test_driving_textures_are_smooth_patterns_not_noise():
    frame = driving(frames=3, height=96, width=192)[2]
    assert autocorrelation(frame.left) > 0.8
    assert autocorrelation(random_dot(frames=1, **SIZE)[0].left) < 0.1  # the check can tell noise apart
    assert frame.left.std() > 0.08                          # and there is something to match


def test_sparse_ground_truth_is_a_few_percent_along_scan_lines():
    dense, sparse = driving(frames=3, height=96, width=192)[2], driving(frames=3, height=96, width=192, sparse=True)[2]
    density = sparse.valid.mean()
    assert 0.01 < density < 0.1
    assert (sparse.valid <= dense.valid).all() and (sparse.noc <= sparse.valid).all()
    assert np.array_equal(sparse.disp[sparse.valid], dense.disp[sparse.valid])
    assert np.isnan(sparse.disp[~sparse.valid]).all()
    rows = np.nonzero(sparse.valid.any(1))[0]
    assert len(rows) > 30 and sparse.valid[rows].mean() < 0.2             # many lines, each sparse


def test_seasons_is_one_street_in_three_lights():
    n = 2
    video = seasons(frames_per_condition=n, **SIZE)
    frames = list(video)
    assert len(video) == 3 * n and [f.condition for f in frames] == [c for c in CONDITIONS for _ in range(n)]
    assert frames[n].name == "seasons/dawn/000000"
    spring, dawn, night = frames[1], frames[n + 1], frames[2 * n + 1]
    for other in (dawn, night):
        assert np.array_equal(other.disp, spring.disp, equal_nan=True)
        assert np.array_equal(other.noc, spring.noc) and np.array_equal(other.valid, spring.valid)
    brightness = [f.left.mean() for f in (spring, dawn, night)]
    assert brightness[0] > brightness[1] > brightness[2] and brightness[2] < 0.2
    assert spring.left[..., 2].mean() - spring.left[..., 0].mean() > dawn.left[..., 2].mean() - dawn.left[..., 0].mean()
    for frame in (spring, dawn, night):
        assert warp_error(frame, gain=exposure_ratio(frame))[frame.noc].mean() < 0.06


def test_open_source_makes_synthetic_sources_at_the_asked_size():
    frame = open_source("driving", frames=2, height=48, width=96)[1]
    assert frame.left.shape == (48, 96, 3)
    assert len(open_source("seasons", frames=2, height=32, width=64)) == 6
    assert len(open_source("random_dot", frames=3)) == 3
    assert open_source("random_dot", frames=1)[0].left.shape == (128, 256, 3)


def test_each_camera_has_its_own_exposure_and_white_balance():
    """The right view is the left one times a gain per colour (auto exposure, white balance) that is not 1, differs
    between the colours, and changes from frame to frame."""
    video = driving(frames=40, **SIZE)
    ratios = np.array([exposure_ratio(video[i]) for i in range(0, 40, 5)])     # (8, 3)
    assert (np.abs(ratios - 1).max(1) > 0.01).mean() >= 0.5
    assert (np.ptp(ratios, axis=1) > 0.01).mean() >= 0.5                        # white balance: per colour
    assert np.ptp(ratios[:, 0]) > 0.02 and np.abs(ratios - 1).max() < 0.2


def test_the_sky_is_plain_and_the_sensor_noisy():
    """The sky is a gradient over elevation only: on one row, the columns mirrored about the image centre (the same
    elevation, the same vignetting) differ by the sensor noise, which is there, and by nothing that survives a 5x5
    blur (clouds would)."""
    video = driving(frames=20, height=96, width=192)
    for frame in (video[i] for i in range(0, 20, 5)):
        sky = cv2.erode((~frame.valid).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        both = sky & sky[:, ::-1]
        assert both.sum() > 200
        smooth = cv2.blur(frame.left, (5, 5))
        assert np.abs(smooth - smooth[:, ::-1]).mean(2)[both].max() < 0.01
        assert 0.006 < np.abs(frame.left - frame.left[:, ::-1]).mean(2)[both].mean() < 0.02


def test_thin_posts_stand_in_front_of_the_background():
    """Sign posts 6 cm thick: within 12 m of the camera, ground truth one or two pixels wide (at 128x256) that is
    nearer than the background on both sides, on rows above one another."""
    video = driving(frames=60, height=128, width=256)
    thin = 0
    for frame in (video[i] for i in range(0, 60, 3)):
        d = np.nan_to_num(frame.disp, nan=0.0)
        centre, near = d[:, 2:-2], d[:, 2:-2] > frame.focal * frame.baseline / 12.0
        in_front = (centre > d[:, :-4] + 1) & (centre > d[:, 4:] + 1)           # of the pixels 2 px either side
        narrow = (centre > d[:, 1:-3] + 1) | (centre > d[:, 3:-1] + 1)           # and of one next to it
        thin += int(((near & in_front & narrow).sum(0) >= 8).any())
    assert thin >= 3


def test_sgbm_fails_on_the_street_about_as_often_as_on_kitti():
    """OpenCV SGBM (osn.baselines.sgbm, the search range a quarter of the width) at 128x256 on 15 frames of the
    street (seed 1): D1 over all pixels with ground truth measured at 3.6 %; KITTI puts SGBM at a few percent.
    The bar, 2-8 %, fails on the street before this one, where the same count gave 11.9 %: its leftmost quarter
    (where SGBM matches nothing) was full of a near wall and passing cars, and its sidewalk repeated exactly."""
    bad = count = 0
    video = driving(frames=150, height=128, width=256, seed=1)
    for frame in (video[i] for i in range(0, 150, 10)):
        pred = sgbm(frame.left, frame.right, max_disp=256 // 4)
        d1 = disparity_metrics(pred, frame.disp, frame.valid)["d1"]
        bad, count = bad + d1 * frame.valid.sum(), count + frame.valid.sum()
    assert 2 < bad / count < 8
