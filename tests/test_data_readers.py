"""Dataset readers, on tiny files written here in each dataset's layout and on the real samples in ../shared/data."""
import dataclasses

import cv2
import numpy as np
import pytest

from conftest import SHARED_DATA, needs_shared
from osn.data import (DataError, Frame, csv_list, folder, kitti_odometry, kitti_raw, kitti_stereo, middlebury,
                      motorcycle, open_source, repeat, sceneflow, synthia, write_kitti_png, write_pfm)

def image(h=12, w=16, seed=0):
    return (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)


def write(path, array):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), array)
    return path


def warp_error(frame, disp):
    h, w = disp.shape
    xs = (np.arange(w, dtype=np.float32)[None, :] - np.nan_to_num(disp)).astype(np.float32)
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, 1)
    error = np.abs(cv2.remap(frame.right, xs, ys, cv2.INTER_LINEAR) - frame.left).mean(2)
    return error[frame.noc & (xs >= 0)].mean()


def stereo_pair(h, w, d):
    """A textured left image and the right image it gives at constant disparity d: right(x) = left(x + d)."""
    wide = cv2.GaussianBlur(image(h, w + d, seed=1), (0, 0), 1.0)
    return np.ascontiguousarray(wide[:, :w]), np.ascontiguousarray(wide[:, d:])


# folder, csv, repeat

def test_folder_reads_sorted_pairs_with_ground_truth_of_any_format(tmp_path):
    (tmp_path / "D").mkdir()
    for i in range(3):
        write(tmp_path / "L" / f"{i:03d}.png", image(seed=i))
        write(tmp_path / "R" / f"{i:03d}.png", image(seed=i + 10))
        write_pfm(tmp_path / "D" / f"{i:03d}.pfm", np.full((12, 16), i + 1.0))
    seq = folder(tmp_path / "L", tmp_path / "R", tmp_path / "D", focal=50.0, baseline=0.1)
    frames = list(seq)
    assert len(seq) == 3 and [f.name for f in frames] == ["000", "001", "002"]
    assert frames[2].disp.tolist() == np.full((12, 16), 3.0).tolist() and frames[2].valid.all()
    assert frames[0].focal == 50.0 and frames[0].left.shape == (12, 16, 3)
    assert len(folder(str(tmp_path / "L" / "00[12].png"), str(tmp_path / "R" / "00[12].png"))) == 2
    single = folder(tmp_path / "L" / "001.png", tmp_path / "R" / "001.png")
    assert len(single) == 1 and single[0].disp is None


def test_folder_checks_its_input_up_front(tmp_path):
    write(tmp_path / "L" / "a.png", image())
    write(tmp_path / "L" / "b.png", image())
    write(tmp_path / "R" / "a.png", image(w=20))
    (tmp_path / "E").mkdir()
    with pytest.raises(DataError, match="nope: no such folder"):
        folder(tmp_path / "nope", tmp_path / "R")
    with pytest.raises(DataError, match="E: folder holds no"):
        folder(tmp_path / "E", tmp_path / "R")
    with pytest.raises(DataError, match="2 left images but 1 right"):
        folder(tmp_path / "L", tmp_path / "R")
    with pytest.raises(DataError, match="a.png: right image is 20x12, the images are 16x12"):
        folder(tmp_path / "L" / "a.png", tmp_path / "R" / "a.png")


def test_folder_ground_truth_of_the_wrong_size_or_kind_fails_on_read(tmp_path):
    write(tmp_path / "L" / "a.png", image())
    write(tmp_path / "R" / "a.png", image())
    (tmp_path / "G").mkdir()
    write_kitti_png(tmp_path / "G" / "a.png", np.ones((6, 8)))
    with pytest.raises(DataError, match="a.png: disparity is 8x6, the images are 16x12"):
        folder(tmp_path / "L", tmp_path / "R", tmp_path / "G")[0]
    write(tmp_path / "G8" / "a.png", np.zeros((12, 16), np.uint8))
    with pytest.raises(DataError, match="16-bit"):
        folder(tmp_path / "L", tmp_path / "R", tmp_path / "G8")[0]
    assert folder(tmp_path / "L", tmp_path / "R", tmp_path / "G8", gt_format="png", gt_scale=4)[0].disp is not None


def test_csv_list_resolves_paths_against_its_folder(tmp_path):
    write(tmp_path / "img" / "l.png", image())
    write(tmp_path / "img" / "r.png", image(seed=2))
    np.save(tmp_path / "img" / "d.npy", np.full((12, 16), 2.5, np.float32))
    (tmp_path / "list.csv").write_text("# left,right,gt\nimg/l.png, img/r.png, img/d.npy\n\nimg/r.png,img/l.png\n")
    frames = list(csv_list(tmp_path / "list.csv"))
    assert len(frames) == 2 and frames[0].disp[0, 0] == 2.5 and frames[1].disp is None
    (tmp_path / "bad.csv").write_text("img/l.png\n")
    with pytest.raises(DataError, match="bad.csv: line 1 has 1 fields"):
        csv_list(tmp_path / "bad.csv")
    (tmp_path / "gone.csv").write_text("img/l.png,img/x.png\n")
    with pytest.raises(DataError, match="x.png, which does not exist"):
        csv_list(tmp_path / "gone.csv")


def test_repeat_turns_a_pair_into_a_video_and_pairs_into_one_video():
    pair = Frame(left=np.zeros((2, 2, 3), np.float32), right=np.zeros((2, 2, 3), np.float32), name="Aloe")
    video = repeat(pair, 3)
    assert [f.name for f in video] == ["Aloe_0000", "Aloe_0001", "Aloe_0002"] and video[1].left is pair.left
    assert len(repeat(repeat(pair, 1), 4)) == 4
    two = repeat(iter([pair, dataclasses.replace(pair, name="Dolls")]), 2)
    assert [f.name for f in two] == ["Aloe_0000", "Aloe_0001", "Dolls_0000", "Dolls_0001"]


# KITTI

def kitti_date(tmp_path, *, h=40, w=60, frames=2, velodyne=True, p3="100 0 20 -40 0 100 15 0 0 0 1 0"):
    """calib with f = 100 px, B = (10 + 40) / 100 = 0.5 m, R_rect_00 a 90 degree roll, velodyne axes KITTI's."""
    date = tmp_path / "2011_01_01"
    date.mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 01-Jan-2011 00:00:00\nR_rect_00: 0 -1 0 1 0 0 0 0 1\n"
        f"P_rect_02: 100 0 20 10 0 100 15 0 0 0 1 0\nP_rect_03: {p3}\n")
    (date / "calib_velo_to_cam.txt").write_text("calib_time: x\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    drive = date / "2011_01_01_drive_0001_sync"
    for i in range(frames):
        write(drive / "image_02" / "data" / f"{i:010d}.png", image(h, w, i))
        write(drive / "image_03" / "data" / f"{i:010d}.png", image(h, w, i + 5))
    if velodyne:
        # velodyne x forward, y left, z up; camera (before R_rect) x = -y, y = -z, z = x
        points = np.array([[10, 0, 0, 1],          # cam (0, 0, 10): pixel (u 21, v 15), d = 50 / 10 = 5
                           [20, 0, 0.1, 1],        # cam (0, -0.1, 20), rolled (0.1, 0, 20): same pixel, hidden
                           [5, -1, 0.5, 1],        # cam (1, -0.5, 5), rolled to (0.5, 1, 5): (u 32, v 35), d = 10
                           [-10, 0, 0, 1],         # behind the camera: would land at u 19 if not dropped
                           [2, 5, 0, 1]], np.float32)  # outside the image
        scans = drive / "velodyne_points" / "data"
        scans.mkdir(parents=True)
        points.tofile(scans / "0000000000.bin")
    return date, drive


def test_kitti_raw_projects_the_velodyne_into_the_rectified_left_camera(tmp_path):
    date, drive = kitti_date(tmp_path)
    seq = kitti_raw(drive)
    frame = seq[0]
    assert frame.focal == 100 and frame.baseline == pytest.approx(0.5) and frame.name.endswith("/0000000000")
    assert frame.valid.sum() == 2
    assert frame.disp[15, 21] == pytest.approx(5.0) and frame.disp[35, 32] == pytest.approx(10.0)
    assert np.isnan(frame.disp[~frame.valid]).all() and not frame.valid[15, 19]
    assert seq[1].disp is None                               # no scan for frame 1
    assert kitti_raw(drive, velodyne=False)[0].disp is None
    assert len(kitti_raw(date)) == 2                         # a date folder: all its drives


def test_kitti_raw_prefers_the_depth_benchmarks_annotated_maps(tmp_path):
    _, drive = kitti_date(tmp_path)
    depth = np.zeros((40, 60), np.float32)
    depth[3, 4] = 12.5                                      # m: disparity 100 * 0.5 / 12.5 = 4
    (drive / "proj_depth/groundtruth/image_02").mkdir(parents=True)
    write_kitti_png(drive / "proj_depth/groundtruth/image_02/0000000000.png", depth)
    frame = kitti_raw(drive)[0]
    assert frame.valid.sum() == 1 and frame.disp[3, 4] == pytest.approx(4.0, abs=1e-3)


def test_kitti_raw_errors_name_the_file(tmp_path):
    _, drive = kitti_date(tmp_path / "a", p3="")
    with pytest.raises(DataError, match="calib_cam_to_cam.txt: calibration lacks P_rect_03"):
        kitti_raw(drive)
    _, drive = kitti_date(tmp_path / "b")
    (drive.parent / "calib_velo_to_cam.txt").unlink()
    with pytest.raises(DataError, match="calib_velo_to_cam.txt: no such calibration file"):
        kitti_raw(drive)
    (drive / "image_03" / "data" / "0000000001.png").unlink()
    with pytest.raises(DataError, match="2 left images but 1 right"):
        kitti_raw(drive, velodyne=False)
    with pytest.raises(DataError, match="neither a KITTI raw drive"):
        kitti_raw(tmp_path)


@needs_shared
def test_kitti_raw_reads_the_real_drive():
    seq = kitti_raw(SHARED_DATA / "kitti_raw" / "2011_09_26")
    assert len(seq) == 80
    frame = seq[79]
    assert frame.left.shape == frame.right.shape == (375, 1242, 3) and frame.disp is None
    assert frame.focal == pytest.approx(721.5377) and frame.baseline == pytest.approx(0.5327, abs=1e-4)
    assert frame.name == "2011_09_26_drive_0001_sync/0000000079"


def test_kitti_odometry_uses_tr_and_p2_for_the_velodyne(tmp_path):
    seq = tmp_path / "sequences" / "04"
    write(seq / "image_2" / "000000.png", image(30, 40))
    write(seq / "image_3" / "000000.png", image(30, 40, 1))
    p = "{} 0 20 {} 0 100 15 0 0 0 1 0"
    (seq / "calib.txt").write_text(f"P0: {p.format(100, 0)}\nP1: {p.format(100, -50)}\nP2: {p.format(100, 10)}\n"
                                   f"P3: {p.format(100, -40)}\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")
    (seq / "velodyne").mkdir()
    np.array([[10, 0, 0, 0], [4, -0.5, 0.25, 0]], np.float32).tofile(seq / "velodyne" / "000000.bin")
    frame = kitti_odometry(seq)[0]
    assert frame.focal == 100 and frame.baseline == pytest.approx(0.5)
    assert frame.valid.sum() == 2 and frame.disp[15, 21] == pytest.approx(5.0)
    assert frame.disp[9, 35] == pytest.approx(12.5)         # cam (0.5, -0.25, 4): u = 140 / 4, v = 35 / 4
    (seq / "calib.txt").write_text(f"P2: {p.format(100, 10)}\nP3: {p.format(100, -40)}\n")
    with pytest.raises(DataError, match="calib.txt: calibration lacks Tr"):
        kitti_odometry(seq)


@needs_shared
def test_kitti_odometry_reads_the_real_sequence():
    seq = kitti_odometry(SHARED_DATA / "kitti_odometry" / "sequences" / "00")
    assert len(seq) == 2 and seq[1].left.shape == (376, 1241, 3) and seq[1].disp is None
    assert seq[0].focal == pytest.approx(718.856) and seq[0].baseline == pytest.approx(0.5323, abs=1e-4)


@pytest.mark.parametrize("year", [2015, 2012])
def test_kitti_stereo_reads_the_benchmark_layouts(tmp_path, year):
    names = {2015: ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam", "P_rect_02", "P_rect_03"),
             2012: ("colored_0", "colored_1", "disp_occ", "disp_noc", "calib", "P2", "P3")}[year]
    root = tmp_path / "data" / "training"
    for name in ("000000_10.png", "000000_11.png"):
        write(root / names[0] / name, image())
        write(root / names[1] / name, image(seed=1))
    occ = np.full((12, 16), 7.25, np.float32)
    occ[0] = 0
    noc = occ.copy()
    noc[:, :3] = 0
    for folder_name, disp in ((names[2], occ), (names[3], noc)):
        (root / folder_name).mkdir()
        write_kitti_png(root / folder_name / "000000_10.png", disp)
    (root / names[4]).mkdir()
    (root / names[4] / "000000.txt").write_text(f"{names[5]}: 700 0 8 35 0 700 6 0 0 0 1 0\n"
                                                f"{names[6]}: 700 0 8 -350 0 700 6 0 0 0 1 0\n")
    seq = kitti_stereo(tmp_path / "data")
    assert len(seq) == 1                                    # only the _10 frames have ground truth
    frame = seq[0]
    assert frame.name == f"{year}/000000_10" and frame.focal == 700 and frame.baseline == pytest.approx(0.55)
    assert frame.valid.sum() == 11 * 16 and frame.disp[5, 5] == 7.25
    assert frame.noc.sum() == 11 * 13 and (frame.noc <= frame.valid).all()
    assert kitti_stereo(root, year=year, occ=False)[0].valid.sum() == 11 * 13
    with pytest.raises(DataError, match="not a KITTI stereo"):
        kitti_stereo(root, year=2012 if year == 2015 else 2015)


# Middlebury

@needs_shared
def test_middlebury_reads_every_year_with_its_scale():
    scenes = {f.name: f for f in middlebury(SHARED_DATA / "middlebury")}
    assert sorted(scenes, key=str.lower) == list(scenes) and len(scenes) == 12
    expected_max = {"Art": 224 / 3, "Cones": 220 / 4, "tsukuba": 14, "venus": 158 / 8}
    for name, value in expected_max.items():
        assert np.nanmax(scenes[name].disp) == pytest.approx(value)
    assert scenes["Motorcycle"].noc.mean() == pytest.approx(0.866, abs=0.01)
    for frame in scenes.values():                           # right warped by the ground truth gives the left back
        assert frame.focal is None and (frame.noc <= frame.valid).all()
        assert warp_error(frame, frame.disp) < 0.03 < warp_error(frame, frame.disp * 1.1) * 1.5, frame.name


@needs_shared
def test_middlebury_mirrors_a_scene_that_only_has_right_view_ground_truth():
    scene = SHARED_DATA / "middlebury" / "2006" / "Rocks1"
    frame = middlebury(scene)[0]
    left = cv2.cvtColor(cv2.imread(str(scene / "view5.png")), cv2.COLOR_BGR2RGB)
    assert np.allclose(frame.left, left[:, ::-1] / 255, atol=1e-6) and frame.name == "Rocks1"
    assert warp_error(frame, frame.disp) < 0.03


def test_middlebury_tiny_2005_mirror_and_2014_mask(tmp_path):
    left, right = stereo_pair(10, 460, 4)                   # width 460: third size, disparity PNGs / 3
    scene = tmp_path / "2006" / "Tiny"
    write(scene / "view1.png", left)
    write(scene / "view5.png", right)
    write(scene / "disp5.png", np.full((10, 460), 12, np.uint8))
    frame = middlebury(tmp_path)[0]
    assert np.nanmax(frame.disp) == 4 and warp_error(frame, frame.disp) < 0.01
    assert np.allclose(frame.left * 255, right[:, ::-1, ::-1], atol=0.5)

    scene = tmp_path / "2014" / "Small"
    left, right = stereo_pair(10, 30, 3)
    write(scene / "im0.png", left)
    write(scene / "im1.png", right)
    disp = np.full((10, 30), 3.0, np.float32)
    disp[0] = np.inf
    write_pfm(scene / "disp0GT.pfm", disp)
    mask = np.full((10, 30), 255, np.uint8)
    mask[:, :3] = 128
    write(scene / "mask0nocc.png", mask)
    frame = middlebury(scene)[0]
    assert frame.valid.sum() == 9 * 30 and frame.noc.sum() == 9 * 27 and np.nanmax(frame.disp) == 3
    write(tmp_path / "empty" / "im0.png", left)             # no im1.png: not a scene
    with pytest.raises(DataError, match="empty: no Middlebury scene"):
        middlebury(tmp_path / "empty")


def test_motorcycle_ships_with_scikit_image():
    frame = motorcycle()
    assert frame.left.shape == (500, 741, 3) and frame.left.dtype == np.float32 and frame.name == "Motorcycle"
    assert 0.9 < frame.valid.mean() < 0.95 and np.isnan(frame.disp[~frame.valid]).all()
    assert (frame.noc <= frame.valid).all() and warp_error(frame, frame.disp) < 0.03


# SceneFlow, Synthia

@needs_shared
def test_sceneflow_reads_the_real_pairs_rgba_and_occlusion():
    seq = sceneflow(SHARED_DATA / "sceneflow")
    frames = {f.name: f for f in seq}
    assert sorted(frames) == ["A-0032-0006", "dmb-0"]
    frame = frames["A-0032-0006"]
    assert frame.left.shape == (540, 960, 3) and frame.focal == 1050 and frame.valid.all()
    occluded = cv2.imread(str(SHARED_DATA / "sceneflow/flyingthings3d/occlusion/left/A-0032-0006.png"), 0) > 0
    assert np.array_equal(frame.noc, ~occluded)
    for frame in frames.values():
        assert warp_error(frame, frame.disp) < 0.02


def test_sceneflow_tiny_tree_mirrors_the_disparity_path(tmp_path):
    left, right = stereo_pair(8, 20, 2)
    base = tmp_path / "frames_finalpass" / "TRAIN" / "A" / "0000"
    write(base / "left" / "0006.png", left)
    write(base / "right" / "0006.png", right)
    disparity = tmp_path / "disparity" / "TRAIN" / "A" / "0000" / "left"
    disparity.mkdir(parents=True)
    write_pfm(disparity / "0006.pfm", np.full((8, 20), 2.0))
    frame = sceneflow(tmp_path)[0]
    assert frame.name == "TRAIN/A/0000/0006" and frame.disp.max() == 2 and warp_error(frame, frame.disp) < 0.01
    assert (frame.noc <= frame.valid).all() and not frame.noc[:, :2].any()
    write_pfm(disparity / "0006.pfm", np.full((4, 20), 2.0))
    with pytest.raises(DataError, match="0006.pfm: disparity is 20x4"):
        sceneflow(tmp_path)[0]
    with pytest.raises(DataError, match="no SceneFlow frames_cleanpass"):
        sceneflow(tmp_path, render="cleanpass")


def test_synthia_turns_depth_into_disparity_and_reads_the_condition(tmp_path):
    for condition, cm in (("SPRING", 1000), ("NIGHT", 500)):
        seq = tmp_path / f"SYNTHIA-SEQS-01-{condition}"
        for i in range(3):
            write(seq / "RGB/Stereo_Left/Omni_F" / f"{i:06d}.png", image(8, 128, i))
            write(seq / "RGB/Stereo_Right/Omni_F" / f"{i:06d}.png", image(8, 128, i + 1))
            depth = np.full((8, 128, 3), cm, np.uint16)
            depth[0] = 0
            write(seq / "Depth/Stereo_Left/Omni_F" / f"{i:06d}.png", depth)
    one = synthia(tmp_path / "SYNTHIA-SEQS-01-SPRING")[0]
    assert one.condition == "spring" and one.focal == pytest.approx(532.740352 / 10) and one.baseline == 0.8
    assert one.disp[4, 4] == pytest.approx(532.740352 / 10 * 0.8 / 10) and one.valid.sum() == 7 * 128
    assert [f.condition for f in synthia(tmp_path, frames_per_condition=1)] == ["spring", "night"]
    both = synthia(tmp_path, conditions=("night", "spring"), frames_per_condition=2)
    assert [f.condition for f in both] == ["night", "night", "spring", "spring"]
    assert both[0].disp[4, 4] == pytest.approx(2 * one.disp[4, 4])
    with pytest.raises(DataError, match="no sequence for dawn"):
        synthia(tmp_path, conditions=("dawn",))


# open_source

@needs_shared
def test_open_source_parses_every_reader_spec(tmp_path):
    assert len(open_source(f"kitti_raw:{SHARED_DATA}/kitti_raw/2011_09_26", frames=5)) == 5
    assert len(open_source(f"kitti_odometry:{SHARED_DATA}/kitti_odometry/sequences/00")) == 2
    assert len(open_source(f"middlebury:{SHARED_DATA}/middlebury/2005")) == 5
    both = open_source(f"middlebury:{SHARED_DATA}/middlebury/2006,{SHARED_DATA}/middlebury/2003", frames=3)
    assert [f.name for f in both] == ["Plastic", "Rocks1", "Cones"]   # one path after the other, each sorted
    assert len(open_source(f"sceneflow:{SHARED_DATA}/sceneflow", frames=1)) == 1
    left = SHARED_DATA / "kitti_odometry/sequences/00/image_2"
    assert len(open_source(f"folder:{left},{left.parent / 'image_3'}")) == 2


def test_open_source_specs_and_errors(tmp_path):
    assert [f.name for f in open_source("motorcycle", frames=2)] == ["Motorcycle_0000", "Motorcycle_0001"]
    write(tmp_path / "l.png", image())
    write(tmp_path / "r.png", image())
    (tmp_path / "pairs.csv").write_text("l.png,r.png\n")
    assert len(open_source(f"csv:{tmp_path / 'pairs.csv'}")) == 1
    with pytest.raises(DataError, match="unknown source 'kitti'.*random_dot.*csv:<file>"):
        open_source("kitti")
    with pytest.raises(DataError, match="nowhere: no such file or folder.*valid: random_dot"):
        open_source(f"middlebury:{tmp_path / 'nowhere'}")
    with pytest.raises(DataError, match="nowhere: no such file or folder"):
        open_source(f"middlebury:{tmp_path},{tmp_path / 'nowhere'}")
    with pytest.raises(DataError, match="folder needs <left>,<right>"):
        open_source(f"folder:{tmp_path}")
