"""KITTI: raw drives (sparse ground truth from the Velodyne), odometry sequences, the 2012/2015 stereo benchmarks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .folder import list_files
from .frame import Frame, FrameSequence, concat
from .io import DataError, calib_matrix, check_size, read_calib, read_image, read_kitti_png


def kitti_raw(path, *, velodyne: bool = True) -> FrameSequence:
    """<date>/<date>_drive_NNNN_sync (one drive) or <date> (all its drives, in order).

    Ground truth, where present: the depth benchmark's proj_depth/groundtruth/image_02 maps (copied into the
    drive folder), else (unless velodyne=False) the Velodyne scan projected into the rectified left colour camera.
    """
    path = Path(path)
    if (path / "image_02").is_dir():
        drives = [path]
    else:
        drives = sorted(p for p in path.glob("*_drive_*_sync") if (p / "image_02").is_dir())
        if not drives:
            raise DataError(f"{path}: neither a KITTI raw drive (image_02/) nor a date folder with *_drive_*_sync/")
    return concat(_raw_drive(d, velodyne) for d in drives)


def _raw_drive(drive: Path, velodyne: bool) -> FrameSequence:
    calib_file = drive.parent / "calib_cam_to_cam.txt"
    calib = read_calib(calib_file, keys=("P_rect_02", "P_rect_03", "R_rect_00"))
    p2, p3 = (calib_matrix(calib, k, (3, 4), calib_file) for k in ("P_rect_02", "P_rect_03"))
    focal, baseline = stereo_geometry(p2, p3)
    lefts, rights = list_files(drive / "image_02" / "data"), list_files(drive / "image_03" / "data")
    _same_count(drive, lefts, rights)
    annotated = drive / "proj_depth" / "groundtruth" / "image_02"
    scans = drive / "velodyne_points" / "data"
    projection = None
    if velodyne and scans.is_dir():
        velo_file = drive.parent / "calib_velo_to_cam.txt"
        extrinsic = read_calib(velo_file, keys=("R", "T"))
        rect = np.eye(4)
        rect[:3, :3] = calib_matrix(calib, "R_rect_00", (3, 3), calib_file)
        projection = p2 @ rect @ _rigid(calib_matrix(extrinsic, "R", (3, 3), velo_file),
                                        calib_matrix(extrinsic, "T", (3,), velo_file))   # velodyne -> image 2 pixels

    def ground_truth(stem, shape):
        if (annotated / f"{stem}.png").is_file():
            depth, valid = read_kitti_png(annotated / f"{stem}.png")               # same encoding: depth = v / 256
            check_size(depth, shape, annotated / f"{stem}.png")
            return np.where(valid, disparity_of_depth(depth, focal, baseline), np.nan).astype(np.float32), valid
        if projection is not None and (scans / f"{stem}.bin").is_file():
            return velodyne_disparity(read_velodyne(scans / f"{stem}.bin"), projection, shape=shape, focal=focal,
                                      baseline=baseline)
        return None, None

    return _sequence(lefts, rights, ground_truth, focal, baseline, prefix=drive.name)


def kitti_odometry(seq_dir, *, velodyne: bool = True) -> FrameSequence:
    """sequences/NN with image_2, image_3, calib.txt (P0-P3, Tr: velodyne -> cam0) and, optionally, velodyne/."""
    seq_dir = Path(seq_dir)
    if not (seq_dir / "image_2").is_dir():
        raise DataError(f"{seq_dir}: not a KITTI odometry sequence folder (no image_2/)")
    calib_file = seq_dir / "calib.txt"
    calib = read_calib(calib_file, keys=("P2", "P3"))
    p2, p3 = (calib_matrix(calib, k, (3, 4), calib_file) for k in ("P2", "P3"))
    focal, baseline = stereo_geometry(p2, p3)
    lefts, rights = list_files(seq_dir / "image_2"), list_files(seq_dir / "image_3")
    _same_count(seq_dir, lefts, rights)
    scans = seq_dir / "velodyne"
    projection = None
    if velodyne and scans.is_dir():
        if "Tr" not in calib:
            raise DataError(f"{seq_dir / 'calib.txt'}: calibration lacks Tr, needed for velodyne/")
        tr = calib_matrix(calib, "Tr", (3, 4), calib_file)
        projection = p2 @ _rigid(tr[:, :3], tr[:, 3])                             # velodyne -> cam 0 -> image 2

    def ground_truth(stem, shape):
        if projection is not None and (scans / f"{stem}.bin").is_file():
            return velodyne_disparity(read_velodyne(scans / f"{stem}.bin"), projection, shape=shape, focal=focal,
                                      baseline=baseline)
        return None, None

    return _sequence(lefts, rights, ground_truth, focal, baseline, prefix=seq_dir.name)


def kitti_stereo(root, *, year: int | None = None, occ: bool = True) -> FrameSequence:
    """The benchmarks' *_10.png pairs: 2015 image_2/image_3 + disp_occ_0/disp_noc_0, 2012 colored_0/colored_1 +
    disp_occ/disp_noc. root: the training (or testing) folder or the folder holding it; year None: from the folders.
    occ=True: all pixels with ground truth (noc from the noc maps); occ=False: the noc maps only."""
    root = Path(root)
    if (root / "training").is_dir():
        root = root / "training"
    found = 2015 if (root / "image_2").is_dir() else 2012 if (root / "colored_0").is_dir() else None
    if found is None or (year is not None and year != found):
        wanted = {2015: "image_2/", 2012: "colored_0/", None: "image_2/ or colored_0/"}[year]
        raise DataError(f"{root}: not a KITTI stereo{f' {year}' if year else ''} folder (no {wanted})")
    left_dir, right_dir, occ_dir, noc_dir, calib_dir, keys = {
        2015: ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam", ("P_rect_02", "P_rect_03")),
        2012: ("colored_0", "colored_1", "disp_occ", "disp_noc", "calib", ("P2", "P3"))}[found]
    lefts = list_files(str(root / left_dir / "*_10.png"))
    rights = [root / right_dir / p.name for p in lefts]
    for r in rights:
        if not r.is_file():
            raise DataError(f"{r}: the right image of {r.name} is missing")
    occ_dir, noc_dir = root / occ_dir, root / noc_dir

    def load(i: int) -> Frame:
        left, right = read_image(lefts[i]), read_image(rights[i])
        check_size(right, left.shape, rights[i], what="right image")
        stem, name = lefts[i].stem, lefts[i].name
        focal = baseline = None
        calib_file = root / calib_dir / f"{stem[:-3]}.txt"
        if calib_file.is_file():
            calib = read_calib(calib_file, keys=keys)
            p2, p3 = (calib_matrix(calib, k, (3, 4), calib_file) for k in keys)
            focal, baseline = stereo_geometry(p2, p3)
        disp = valid = noc = None
        gt_file = (occ_dir if occ else noc_dir) / name
        if gt_file.is_file():
            disp, valid = read_kitti_png(gt_file)
            check_size(disp, left.shape, gt_file)
            if (noc_dir / name).is_file():
                noc = valid & read_kitti_png(noc_dir / name)[1]
        return Frame(left=left, right=right, disp=disp, valid=valid, noc=noc, name=f"{found}/{stem}", focal=focal,
                     baseline=baseline)

    return FrameSequence(len(lefts), load)


def read_velodyne(path) -> np.ndarray:
    """(N, 4) float32 x, y, z, reflectance."""
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise DataError(f"{path}: {data.size} floats, not a multiple of 4 (x, y, z, reflectance)")
    return data.reshape(-1, 4)


def stereo_geometry(p2: np.ndarray, p3: np.ndarray) -> tuple[float, float]:
    """(focal length in px, baseline in m) of a rectified pair from its two 3x4 projection matrices (KITTI's
    P_rect_02 and P_rect_03, or P2 and P3): P3's translation is -focal x baseline relative to P2's."""
    return float(p2[0, 0]), float((p2[0, 3] - p3[0, 3]) / p2[0, 0])


def disparity_of_depth(depth, focal: float, baseline: float):
    """Disparity (px) of a depth (m) in a rectified pair: focal (px) x baseline (m) / depth; also depth of disparity."""
    return focal * baseline / depth


def velodyne_disparity(points: np.ndarray, projection: np.ndarray, *, shape, focal: float,
                       baseline: float) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, >=3) points with a 3x4 matrix to pixels (rounded, 0-based); the nearest point per pixel wins;
    disparity_of_depth(z), z the depth in the projecting camera. Points with z <= 0 are dropped."""
    h, w = shape[:2]
    uvz = np.c_[points[:, :3], np.ones(len(points))] @ projection.T              # (N, 3)
    z = uvz[:, 2]
    front = z > 0
    u = np.round(uvz[front, 0] / z[front]).astype(np.int64)
    v = np.round(uvz[front, 1] / z[front]).astype(np.int64)
    z = z[front]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    pixel, z = (v * w + u)[inside], z[inside]
    order = np.lexsort((z, pixel))
    pixel, z = pixel[order], z[order]
    first = np.r_[True, pixel[1:] != pixel[:-1]]
    disp = np.full(h * w, np.nan, np.float32)
    disp[pixel[first]] = disparity_of_depth(z[first], focal, baseline)
    disp = disp.reshape(h, w)
    return disp, np.isfinite(disp)


def _rigid(r, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = np.reshape(r, (3, 3)), np.reshape(t, 3)
    return m


def _same_count(where, lefts, rights):
    if len(lefts) != len(rights):
        raise DataError(f"{where}: {len(lefts)} left images but {len(rights)} right images")


def _sequence(lefts, rights, ground_truth, focal, baseline, *, prefix) -> FrameSequence:
    first_left, first_right = read_image(lefts[0]), read_image(rights[0])
    check_size(first_right, first_left.shape, rights[0], what="right image")

    def load(i: int) -> Frame:
        left, right = read_image(lefts[i]), read_image(rights[i])
        check_size(right, left.shape, rights[i], what="right image")
        disp, valid = ground_truth(lefts[i].stem, left.shape)
        return Frame(left=left, right=right, disp=disp, valid=valid, name=f"{prefix}/{lefts[i].stem}", focal=focal,
                     baseline=baseline)

    return FrameSequence(len(lefts), load)
