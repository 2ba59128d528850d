"""Video input and output: stereo MP4s made from the random-dot generator, read back in every layout, and run."""
import csv
import json
import math

import cv2
import numpy as np
import pytest

from osn.cli import main
from osn.data import StereoVideo, random_dot

FPS = 5
FRAMES = 6
MAX_DISP = 16                   # px of the 64x128 views
SIZE = ["--height", "64", "--width", "128", "--max-disp", str(MAX_DISP), "--quiet"]


@pytest.fixture(scope="module")
def dots():
    """Random dots made at 32x64 and doubled (2x2 px dots, even disparities), which MP4 compression keeps."""
    def double(a, nearest=cv2.INTER_NEAREST):
        return cv2.resize(a, (128, 64), interpolation=nearest)
    return [dict(left=double(f.left), right=double(f.right), disp=2 * double(f.disp))
            for f in random_dot(frames=FRAMES, height=32, width=64, max_disp=MAX_DISP // 2, seed=1)]


def write_video(path, images, fps=FPS):
    """RGB float images as an mp4v MP4 (the codec opencv-python-headless writes)."""
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert writer.isOpened()
    for image in images:
        writer.write(cv2.cvtColor((np.clip(image, 0, 1) * 255).round().astype(np.uint8), cv2.COLOR_RGB2BGR))
    writer.release()
    return str(path)


def squeeze(view, axis):
    h, w = view.shape[:2]
    return cv2.resize(view, (w // 2, h) if axis == 1 else (w, h // 2), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def videos(dots, tmp_path_factory):
    """One file per layout: {name: (arguments, the first frame's name)}."""
    root = tmp_path_factory.mktemp("videos")

    def packed(name, axis, *, half=False, swap=False):
        views = [(f["right"], f["left"]) if swap else (f["left"], f["right"]) for f in dots]
        images = [np.concatenate([squeeze(v, axis) if half else v for v in pair], axis=axis) for pair in views]
        return write_video(root / f"{name}.mp4", images)

    return {
        "sbs": ["--video", packed("sbs", 1)],
        "tab": ["--video", packed("tab", 0), "--layout", "tab"],
        "sbs half": ["--video", packed("sbs_half", 1, half=True), "--half"],
        "tab half swapped": ["--video", packed("tab_half_swap", 0, half=True, swap=True), "--layout", "tab", "--half",
                             "--swap"],
        "two files": ["--left-video", write_video(root / "left.mp4", [f["left"] for f in dots]),
                      "--right-video", write_video(root / "right.mp4", [f["right"] for f in dots])],
    }


def read_rows(out):
    with open(out / "metrics.csv") as f:
        return list(csv.DictReader(f))


def epe(out, frame, dots):
    """osn's (or SGBM's) end-point error on a frame, from its 16-bit PNG, against the generator's ground truth."""
    disp = cv2.imread(str(out / "disp" / f"{frame:06d}.png"), cv2.IMREAD_UNCHANGED) / 256.0
    return float(np.abs(disp - dots["disp"]).mean())


def video_frames(path):
    capture = cv2.VideoCapture(str(path))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    images = []
    while (image := capture.read()[1]) is not None:
        images.append(image)
    return count, images


@pytest.mark.parametrize("layout", ["sbs", "tab", "sbs half", "tab half swapped", "two files"])
def test_every_layout_reads_the_views_the_generator_drew(videos, dots, layout, tmp_path):
    """SGBM on the decoded views finds the generator's disparities: a swapped, misread or unstretched view would
    not (SGBM searches positive disparities only)."""
    assert main(["run", *videos[layout], "--method", "sgbm", "--out", str(tmp_path), "--video-out", "none",
                 *SIZE]) == 0
    rows = read_rows(tmp_path)
    assert [r["name"] for r in rows] == [f"{i:06d}_{i / FPS:.3f}s" for i in range(FRAMES)]
    constant = np.mean([np.abs(f["disp"] - np.median(f["disp"])).mean() for f in dots])
    errors = [epe(tmp_path, i, dots[i]) for i in range(FRAMES)]
    assert np.mean(errors) < 0.5 * constant, (errors, constant)


def test_start_end_and_stride_pick_the_frames_by_number_or_time(videos, dots, tmp_path):
    assert main(["run", *videos["sbs"], "--start", "1", "--end", "1s", "--stride", "2", "--method", "sgbm",
                 "--out", str(tmp_path), "--video-out", "none", *SIZE]) == 0
    rows = read_rows(tmp_path)
    assert [r["name"] for r in rows] == ["000001_0.200s", "000003_0.600s"]      # 1 s is frame 5, not included
    video = StereoVideo(videos["sbs"][1], start="0.4s", stride=3)
    assert len(video) == 2 and video.fps == FPS / 3
    frames = list(video)
    assert [f.name for f in frames] == ["000002_0.400s", "000005_1.000s"]
    for f, i in zip(frames, (2, 5)):                                            # the frames are the ones named
        error = {k: np.abs(f.left - dots[k]["left"]).mean() for k in (i - 1, i)}
        assert error[i] < 0.5 * error[i - 1], error
    assert [f.name for f in video.after(1)] == ["000005_1.000s"]


@pytest.mark.parametrize("mode", ["disp", "side"])
def test_osn_on_a_video_writes_pngs_a_colour_video_and_metrics(videos, dots, mode, tmp_path):
    frames = 3
    assert main(["run", *videos["sbs"], "--frames", str(frames), "--out", str(tmp_path), "--video-out", mode,
                 *SIZE]) == 0
    assert sorted(p.name for p in (tmp_path / "disp").iterdir()) == [f"{i:06d}.png" for i in range(frames)]
    count, images = video_frames(tmp_path / "disparity.mp4")
    assert count == len(images) == frames
    assert cv2.VideoCapture(str(tmp_path / "disparity.mp4")).get(cv2.CAP_PROP_FPS) == FPS     # the input's
    assert images[0].shape == (64, 256 if mode == "side" else 128, 3)
    rows = read_rows(tmp_path)
    assert len(rows) == frames and all(math.isfinite(float(r["loss"])) for r in rows)
    assert all(math.isfinite(epe(tmp_path, i, dots[i])) for i in range(frames))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == frames and summary["interrupted"] is False


def test_two_videos_of_different_lengths_stop_at_the_shorter_with_a_warning(dots, tmp_path, capsys):
    left = write_video(tmp_path / "left.mp4", [f["left"] for f in dots])
    right = write_video(tmp_path / "right.mp4", [f["right"] for f in dots[:4]])
    assert main(["run", "--left-video", left, "--right-video", right, "--method", "sgbm", "--out",
                 str(tmp_path / "out"), "--video-out", "none", *SIZE]) == 0
    assert len(read_rows(tmp_path / "out")) == 4
    err = capsys.readouterr().err
    assert "osn: warning: " in err and "stopping at the shorter" in err


def test_swapped_views_get_a_warning(dots, tmp_path, capsys):
    video = write_video(tmp_path / "swapped.mp4", [np.concatenate([f["right"], f["left"]], axis=1) for f in dots])
    assert main(["run", "--video", video, "--frames", "1", "--method", "sgbm", "--out", str(tmp_path / "out"),
                 *SIZE]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("osn: warning: ") and "look swapped" in err[0] and "--swap" in err[0]
    assert main(["run", "--video", video, "--swap", "--frames", "1", "--method", "sgbm", "--out",
                 str(tmp_path / "fixed"), *SIZE]) == 0
    assert "warning" not in capsys.readouterr().err


def bad_videos(dots, root):
    """(arguments, the text the one-line message must hold)."""
    sbs = write_video(root / "sbs.mp4", [np.concatenate([f["left"], f["right"]], axis=1) for f in dots[:2]])
    odd = str(root / "odd.png")         # OpenCV's video writers crop odd sizes; it reads a PNG as a one-frame video
    cv2.imwrite(odd, np.zeros((64, 255, 3), np.uint8))
    empty = root / "empty.mp4"
    writer = cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (256, 64))
    writer.release()
    (root / "notes.mp4").write_text("not a video\n")
    wide = write_video(root / "wide.mp4", [np.zeros((64, 160, 3))] * 2)
    return [
        (["--video", str(root / "missing.mp4")], "missing.mp4: no such video file"),
        (["--video", str(root / "notes.mp4")], "notes.mp4: not a video file OpenCV can open"),
        (["--video", str(empty)], "empty.mp4"),
        (["--video", odd], "255 is odd"),
        (["--left-video", sbs, "--right-video", wide], "wide.mp4: frames of 160x64, the left video's are 256x64"),
        (["--video", sbs, "--start", "soon"], "start 'soon': expected a frame number or seconds"),
        (["--video", sbs, "--start", "2"], "no frames from frame 2 to 2"),
        (["--video", sbs, "--stride", "0"], "argument --stride: 0: must be at least 1"),
        (["--video", sbs, "--repeat", "2"], "--repeat: for image pairs"),
        (["--source", "random_dot", "--stride", "2"], "--stride: for video input"),
        (["--video", sbs, "--source", "random_dot"], "give one input, not --source and --video"),
        (["--video", sbs, "--max-disp", "300"], "--max-disp 300: above the images' width (128 px)"),
    ]


def test_bad_video_input_is_one_line_and_exit_2(dots, tmp_path, capsys):
    for args, text in bad_videos(dots, tmp_path):
        out = tmp_path / "out"
        assert main(["run", *args, "--out", str(out), "--quiet"]) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.startswith("osn: error: ") and "\n" not in err and text in err, (args, err)
        assert not out.exists(), args
