"""`osn run` end to end on a tiny shifted pair: its files, its metrics, its flags, its errors."""
import csv
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from osn.cli import main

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
                 "--lstm-kernel", "--spike-factor"):
        assert flag in text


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
