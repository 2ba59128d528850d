"""`osn run` end to end on a tiny shifted pair: its files, its metrics, its flags, its errors."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import torch

from osn.cli import main
from osn.config import field_help

SHIFT = 6                       # px of the 48x96 images; the network sees them at 32x64
TINY = ["--height", "32", "--width", "64", "--max-disp", "16", "--quiet"]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A smooth random texture and its copy shifted by SHIFT px (right[x] = left[x + SHIFT]), with its GT."""
    root = tmp_path_factory.mktemp("pair")
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.random((48, 96 + SHIFT, 3)).astype(np.float32), (0, 0), 1.0)
    texture = (255 * (texture - texture.min()) / np.ptp(texture)).astype(np.uint8)
    for name, image in (("left", texture[:, :96]), ("right", texture[:, SHIFT:])):
        (root / name).mkdir()
        cv2.imwrite(str(root / name / "000000.png"), image)
    gt = np.full((48, 96), SHIFT * 256, np.uint16)
    gt[:, :SHIFT] = 0                                           # seen in the left view only
    (root / "gt").mkdir()
    cv2.imwrite(str(root / "gt" / "000000.png"), gt)
    return {k: str(root / k) for k in ("left", "right", "gt")}


def osn_run(pair, out, *extra):
    return main(["run", "--left", pair["left"], "--right", pair["right"], "--out", str(out), *extra])


def read_rows(out):
    with open(out / "metrics.csv") as f:
        return list(csv.DictReader(f))


def check_outputs(out, frames):
    pngs = sorted((out / "disp").glob("*.png"))
    assert [p.name for p in pngs] == [f"{i:06d}.png" for i in range(frames)]
    disp = cv2.imread(str(pngs[-1]), cv2.IMREAD_UNCHANGED)
    assert disp.dtype == np.uint16 and disp.shape == (48, 96)
    preview = cv2.imread(str(out / "preview.png"))
    assert preview.shape == (48, 96, 3)
    rows = read_rows(out)
    assert len(rows) == frames
    assert all(math.isfinite(float(r["epe"])) for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == frames
    assert summary["mean"]["epe"] == pytest.approx(np.mean([float(r["epe"]) for r in rows]), rel=1e-6)
    assert summary["mean_last_10pct"]["epe"] == pytest.approx(float(rows[-1]["epe"]), rel=1e-6)
    return disp, rows, summary


def test_run_writes_disparities_metrics_and_summary(pair, tmp_path):
    assert osn_run(pair, tmp_path, "--gt", pair["gt"], "--repeat", "3", *TINY) == 0
    _, rows, summary = check_outputs(tmp_path, 3)
    assert all(math.isfinite(float(r["loss"])) for r in rows)
    assert {"seconds", "status", "name"} <= set(rows[0])
    assert summary["mean"]["loss"] == pytest.approx(np.mean([float(r["loss"]) for r in rows]), rel=1e-6)
    assert summary["method"] == "osn"
    assert summary["config"]["height"] == 32 and summary["config"]["max_disp"] == 16
    assert summary["frames_seen"] == 3
    assert set(summary["versions"]) == {"osn", "torch", "numpy", "opencv"}


def test_sgbm_finds_the_shift(pair, tmp_path):
    assert osn_run(pair, tmp_path, "--gt", pair["gt"], "--repeat", "2", "--method", "sgbm", *TINY) == 0
    disp, rows, summary = check_outputs(tmp_path, 2)
    assert summary["method"] == "sgbm" and not rows[0].get("loss")
    assert summary["mean"]["epe"] < 0.5
    assert np.median(disp[:, 16:]) / 256 == pytest.approx(SHIFT, abs=0.25)    # at the image's resolution


def test_overwrite_replaces_old_results(pair, tmp_path):
    (tmp_path / "disp").mkdir()
    (tmp_path / "disp" / "000007.png").write_bytes(b"old")
    (tmp_path / "summary.json").write_text("{}")
    assert osn_run(pair, tmp_path, "--repeat", "2", "--method", "sgbm", *TINY) == 2
    assert osn_run(pair, tmp_path, "--repeat", "2", "--method", "sgbm", "--overwrite", *TINY) == 0
    assert sorted(p.name for p in (tmp_path / "disp").iterdir()) == ["000000.png", "000001.png"]
    assert json.loads((tmp_path / "summary.json").read_text())["frames"] == 2


def test_save_every_and_video_out_choose_what_is_written(pair, tmp_path):
    assert osn_run(pair, tmp_path / "a", "--repeat", "5", "--method", "sgbm", "--save-every", "2", *TINY) == 0
    assert sorted(p.name for p in (tmp_path / "a" / "disp").iterdir()) == ["000000.png", "000002.png", "000004.png"]
    video = cv2.VideoCapture(str(tmp_path / "a" / "disparity.mp4"))
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == 5 and video.get(cv2.CAP_PROP_FPS) == 10     # images: 10 fps
    assert osn_run(pair, tmp_path / "b", "--repeat", "2", "--method", "sgbm", "--save-every", "0", "--video-out",
                   "none", *TINY) == 0
    assert not list((tmp_path / "b" / "disp").iterdir()) and not (tmp_path / "b" / "disparity.mp4").exists()
    assert len(read_rows(tmp_path / "b")) == 2


def test_no_lstm_no_backprop_reach_the_config(pair, tmp_path):
    assert osn_run(pair, tmp_path, "--repeat", "2", "--no-lstm", "--no-backprop", *TINY) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["config"]["lstm"] is False and summary["config"]["adapt"] == "none"
    assert {r["status"] for r in read_rows(tmp_path)} == {"predicted"}


def test_every_adapt_mode_runs_from_the_command_line(pair, tmp_path):
    expected = {"full": {"updated"}, "every:2": {"updated", "predicted"}, "none": {"predicted"}}
    for mode in ("full", "mad", "every:2", "none"):
        assert osn_run(pair, tmp_path / mode.replace(":", "_"), "--repeat", "4", "--adapt", mode, *TINY) == 0
        statuses = {r["status"] for r in read_rows(tmp_path / mode.replace(":", "_"))}
        if mode == "mad":
            assert all(s.split(" ", 1)[0] == "updated" for s in statuses), statuses
        else:
            assert statuses == expected[mode], (mode, statuses)


def test_checkpoint_continues_with_its_config(pair, tmp_path):
    first, second = tmp_path / "first.pt", tmp_path / "second.pt"
    assert osn_run(pair, tmp_path / "a", "--repeat", "2", "--lr", "0.0005", "--save-checkpoint", str(first),
                   *TINY) == 0
    assert osn_run(pair, tmp_path / "b", "--repeat", "2", "--checkpoint", str(first), "--save-checkpoint",
                   str(second), "--quiet") == 0
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["config"]["height"] == 32 and summary["config"]["lr"] == 0.0005    # not the cpu preset's
    assert summary["frames_seen"] == 4
    assert torch.load(second, weights_only=False)["frames_seen"] == 4
    assert osn_run(pair, tmp_path / "c", "--checkpoint", str(first), "--no-lstm", "--quiet") == 2   # architecture


def test_help_lists_every_config_field(capsys):
    assert main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--height", "--max-disp", "--lr", "--seed", "--device", "--no-lstm", "--no-backprop",
                 "--lstm-kernel", "--max-failures"):
        assert flag in text
    helps = field_help()
    assert helps["max_failures"].endswith("before the last good weights are restored")   # its second line
    assert helps["upsample"].startswith("osn: cost to H x W") and "prediction" not in helps["upsample"]


def bad_inputs(pair, tmp_path):
    """(arguments, the text the one-line message must hold)."""
    d = tmp_path
    for name in ("two_left", "one_right", "empty", "wide_right", "wide_gt"):
        (d / name).mkdir()
    image = cv2.imread(pair["left"] + "/000000.png")
    cv2.imwrite(str(d / "two_left" / "a.png"), image)
    cv2.imwrite(str(d / "two_left" / "b.png"), image)
    cv2.imwrite(str(d / "one_right" / "a.png"), image)
    cv2.imwrite(str(d / "wide_right" / "a.png"), cv2.resize(image, (100, 48)))
    cv2.imwrite(str(d / "wide_gt" / "a.png"), np.ones((48, 100), np.uint16))
    (d / "junk.pt").write_bytes(b"not a checkpoint")
    (d / "done").mkdir()
    (d / "done" / "metrics.csv").write_text("frame\n")
    left, right, out = pair["left"], pair["right"], str(d / "out")
    cases = [
        (["--left", str(d / "nope"), "--right", right], str(d / "nope")),
        (["--left", str(d / "two_left"), "--right", str(d / "one_right")], "two_left"),
        (["--left", left, "--right", str(d / "wide_right")], str(d / "wide_right" / "a.png")),
        (["--left", left, "--right", right, "--gt", str(d / "wide_gt")], str(d / "wide_gt" / "a.png")),
        (["--left", str(d / "empty"), "--right", right], str(d / "empty")),
        (["--left", left, "--right", right, "--height", "30"], "nearest valid size: --height 32 --width"),
        ([], "--left and --right, or --source"),
        (["--left", left, "--right", right, "--checkpoint", str(d / "missing.pt")], str(d / "missing.pt")),
        (["--left", left, "--right", right, "--checkpoint", str(d / "junk.pt")], "not an osn checkpoint"),
        (["--left", left, "--right", right, "--adapt", "sometimes"], "adapt 'sometimes': expected full, mad"),
    ]
    cases = [(["run", *args, "--out", out, "--quiet"], text) for args, text in cases]
    cases.append((["run", "--left", left, "--right", right, "--out", str(d / "done")], str(d / "done")))
    if not torch.cuda.is_available():
        cases.append((["run", "--left", left, "--right", right, "--out", out, "--device", "cuda"], "no CUDA GPU"))
        cases.append((["run", "--left", left, "--right", right, "--out", out, "--preset", "gpu"], "no CUDA GPU"))
    return cases


def test_bad_input_is_one_line_and_exit_2(pair, tmp_path, capsys):
    for argv, text in bad_inputs(pair, tmp_path):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("osn: error: ") and "\n" not in err and text in err, (argv, err)
    assert not (tmp_path / "out" / "metrics.csv").exists()


def test_python_m_osn_reports_a_missing_file_without_traceback(pair, tmp_path):
    missing = str(tmp_path / "missing.png")
    proc = subprocess.run([sys.executable, "-m", "osn", "run", "--left", missing, "--right", pair["right"],
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"osn: error: {missing}: ") and proc.stderr.count("\n") == 1


def test_interrupt_keeps_the_frames_so_far(pair, tmp_path, monkeypatch):
    import osn.cli
    real = osn.cli.run_online

    def interrupted_after_two(session, frames):
        results = real(session, frames)
        yield next(results)
        yield next(results)
        raise KeyboardInterrupt

    monkeypatch.setattr(osn.cli, "run_online", interrupted_after_two)
    assert osn_run(pair, tmp_path, "--repeat", "5", *TINY) == 130
    assert len(read_rows(tmp_path)) == 2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 2 and summary["interrupted"] is True


RANDOM_DOTS = ["--source", "random_dot", "--height", "64", "--width", "128", "--quiet"]


@pytest.mark.parametrize("args, text", [
    (["--frames", "-3"], "argument --frames: -3: must be at least 1"),
    (["--lr", "nan"], "--lr nan: must be finite and above 0"),
    (["--mu", "-1"], "--mu -1.0: must be finite and at least 0"),
    (["--subpixel-size", "0.5"], "--subpixel-size 0.5: must be finite and at least 1 (the input's size)"),
    (["--median", "some"], "--median 'some': expected failed, all or none"),
    (["--correlation", "3"], "--correlation 3: expected 0 or a divisor of features (32)"),
    (["--max-disp", "100000"], "--max-disp 100000: above the images' width (128 px)"),
    (["--max-disp", "1000"], "--max-disp 1000: above the images' width (128 px)"),
    (["--max-disp", "0"], "--max-disp 0: must be positive"),
    (["--save-every", "-1"], "argument --save-every: -1: must be at least 0"),
    (["--repeat", "two"], "argument --repeat: 'two': expected a whole number"),
])
def test_a_bad_value_is_one_line_and_exit_2(args, text, tmp_path, capsys):
    assert main(["run", *RANDOM_DOTS, *args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("osn: error: ") and "\n" not in err and text in err, err
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("finished")
    assert main(["run", "--source", "random_dot", "--frames", "2", *TINY, "--out", str(out)]) == 0
    return out


def test_resume_refuses_what_it_cannot_continue(finished, tmp_path, capsys):
    edited = tmp_path / "edited"
    edited.mkdir()
    for name in ("metrics.csv", "checkpoint.pt"):
        (edited / name).write_bytes((finished / name).read_bytes())
    run = json.loads((finished / "run.json").read_text())
    run["args"]["features"] = 8
    (edited / "run.json").write_text(json.dumps(run))
    (tmp_path / "sgbm").mkdir()
    (tmp_path / "sgbm" / "run.json").write_text((finished / "run.json").read_text())
    cases = [
        (["--resume", str(tmp_path / "nothing")], "nothing: no run.json to resume from"),
        (["--resume", str(tmp_path / "sgbm")], "sgbm: no checkpoint.pt to resume from"),
        (["--resume", str(finished), "--lr", "0.001"], "drop --lr"),
        (["--resume", str(finished), "--overwrite"], "drop --overwrite"),
        (["--resume", str(edited)], "--features would change the checkpoint's architecture (features=32)"),
        (["--resume", str(finished)], "no frames after the 2 that"),
    ]
    for args, text in cases:
        assert main(["run", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.startswith("osn: error: ") and "\n" not in err and text in err, (args, err)


def python_m_osn(*args):
    """`python -m osn run ...` on one thread, so that every run of a comparison computes alike."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "osn", "run", *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


STOPPED_FRAMES = 8
STOPPED = ["--source", "random_dot", "--frames", str(STOPPED_FRAMES), *TINY, "--checkpoint-every", "3"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted")
    assert python_m_osn(*STOPPED, "--out", str(out)).wait(timeout=120) == 0
    return read_rows(out)


def without_seconds(rows):
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def stop(signum, code, out):
    """A `python -m osn run` stopped by signum after its third frame: the frames it kept."""
    proc = python_m_osn(*STOPPED, "--out", str(out))
    while len(read_rows(out) if (out / "metrics.csv").exists() else []) < 3:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.02)
    proc.send_signal(signum)
    assert proc.wait(timeout=60) == code
    stopped = len(read_rows(out))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["frames"] == stopped
    assert f"interrupted after {stopped} frames" in proc.stderr.read()
    return stopped


def test_sigterm_stops_a_run_as_an_interrupt_does(tmp_path):
    """The signal ends the frame in progress; the checkpoint and the summary are written."""
    assert 3 <= stop(signal.SIGTERM, 143, tmp_path / "out") < STOPPED_FRAMES
    assert (tmp_path / "out" / "checkpoint.pt").is_file()


def test_a_stopped_run_resumed_gives_the_rows_of_an_uninterrupted_one(uninterrupted, tmp_path):
    """An interrupt ends the frame in progress; --resume alone continues with the same rows, to the last digit, as
    the run that was not stopped."""
    out = tmp_path / "out"
    stopped = stop(signal.SIGINT, 130, out)
    assert 3 <= stopped < len(uninterrupted) == STOPPED_FRAMES
    assert python_m_osn("--resume", str(out)).wait(timeout=120) == 0
    rows = read_rows(out)
    assert without_seconds(rows) == without_seconds(uninterrupted)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == summary["frames_seen"] == len(rows) and summary["interrupted"] is False
    assert summary["mean"]["loss"] == pytest.approx(np.mean([float(r["loss"]) for r in rows]), rel=1e-6)
    assert sorted(p.name for p in (out / "disp").iterdir()) == [f"{i:06d}.png" for i in range(len(rows))]
    segments = [cv2.VideoCapture(str(out / name)).get(cv2.CAP_PROP_FRAME_COUNT)
                for name in ("disparity.mp4", "disparity-2.mp4")]
    assert segments == [stopped, len(rows) - stopped]


def test_a_run_stopped_mid_frame_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    """An interrupt from inside a frame (or a kill) may leave the session half-updated, so the checkpoint stays at
    its last --checkpoint-every save; the resumed run cuts metrics.csv back to it and plays the frames after it
    again."""
    import osn.cli
    args = ["--source", "random_dot", "--frames", "5", *TINY, "--checkpoint-every", "2", "--video-out", "none"]
    assert main(["run", *args, "--out", str(tmp_path / "whole")]) == 0
    real = osn.cli.run_online

    def interrupted_after_three(session, frames):
        results = real(session, frames)
        for _ in range(3):
            yield next(results)
        raise KeyboardInterrupt

    monkeypatch.setattr(osn.cli, "run_online", interrupted_after_three)
    out = tmp_path / "stopped"
    assert main(["run", *args, "--out", str(out)]) == 130
    assert len(read_rows(out)) == 3 and torch.load(out / "checkpoint.pt", weights_only=False)["frames_seen"] == 2
    monkeypatch.setattr(osn.cli, "run_online", real)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert without_seconds(read_rows(out)) == without_seconds(read_rows(tmp_path / "whole"))
