"""Stereo videos for osn: synthetic sources with exact ground truth, and readers for the paper's datasets."""
from .folder import csv_list, folder, repeat
from .frame import Frame, FrameSequence, concat, noc_from_disparity, resize_frame
from .io import (DataError, read_disparity, read_image, read_kitti_png, read_pfm, write_kitti_png, write_pfm)
from .kitti import kitti_odometry, kitti_raw, kitti_stereo, velodyne_disparity
from .middlebury import middlebury, motorcycle
from .sceneflow import sceneflow
from .sources import SPECS, open_source
from .synthetic import CONDITIONS, driving, random_dot, seasons
from .synthia import synthia
from .video import LAYOUTS, StereoVideo

__all__ = ["Frame", "FrameSequence", "resize_frame", "concat", "noc_from_disparity", "open_source", "SPECS",
           "random_dot", "driving", "seasons", "CONDITIONS", "repeat", "folder", "csv_list", "kitti_raw",
           "kitti_odometry", "kitti_stereo", "velodyne_disparity", "middlebury", "motorcycle", "sceneflow", "synthia",
           "read_image", "read_disparity", "read_pfm", "write_pfm", "read_kitti_png", "write_kitti_png", "DataError",
           "StereoVideo", "LAYOUTS"]
