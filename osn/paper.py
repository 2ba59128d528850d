"""The numbers the paper reports (Zhong, Li, Dai 2018, §5), each with the table or figure it comes from.

They are what the notebooks print beside their own measurements, marked "reported": none of them is measured here.
Keys are osn.metrics' names: abs_rel, sq_rel, rmse (m), rmse_log, d1 (%), delta1 (fraction), bad1 (%), epe (px).
Tables and figures are numbered in the order the paper's LaTeX source places them; the label is given with each.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Reported:
    method: str
    source: str                        # where in the paper, e.g. "Table 1 (tab:kitti_vo)"
    values: dict[str, float] = field(default_factory=dict)
    note: str = ""


def _kitti(abs_rel, sq_rel, rmse, rmse_log, d1, delta1):
    return dict(abs_rel=abs_rel, sq_rel=sq_rel, rmse=rmse, rmse_log=rmse_log, d1=d1, delta1=delta1)


KITTI_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "delta1")   # the columns of Tables 1 and 2
KITTI_HEADERS = {"abs_rel": "Abs Rel", "sq_rel": "Sq Rel", "rmse": "RMSE", "rmse_log": "RMSE log", "d1": "D1_all",
                 "delta1": "delta<1.25"}

# §5.1, Table 1 (tab:kitti_vo): five KITTI VO sequences after priming; DispNet and MC-CNN (trained on Middlebury)
# not fine-tuned, SPS-st tuned on KITTI
KITTI_VO = [
    Reported("DispNet", "Table 1 (tab:kitti_vo)", _kitti(0.122, 1.938, 8.844, 0.189, 32.045, 0.877)),
    Reported("MC-CNN", "Table 1 (tab:kitti_vo)", _kitti(0.069, 1.229, 6.002, 0.264, 8.018, 0.932)),
    Reported("SPS-st", "Table 1 (tab:kitti_vo)", _kitti(0.060, 1.341, 5.521, 0.159, 4.970, 0.957)),
    Reported("Ours", "Table 1 (tab:kitti_vo)", _kitti(0.053, 0.540, 4.451, 0.137, 4.403, 0.959)),
]
# §5.3, Table 2 (tab:kitti_lstmvsconv), on the KITTI VO sequences of Table 1. The paper labels the first row
# "Type-3 net (without LSTMs)" although its own type 3 is "with LSTMs on, without backprop"; kept as printed.
ABLATION_KITTI = [
    Reported("Type-3 net (without LSTMs)", "Table 2 (tab:kitti_lstmvsconv)",
             _kitti(0.066, 1.580, 5.332, 0.167, 5.089, 0.957),
             note="labelled 'without LSTMs' in the paper, which defines type 3 as LSTMs on, backprop off"),
    Reported("Type-4 net (with LSTMs)", "Table 2 (tab:kitti_lstmvsconv)",
             _kitti(0.053, 0.540, 4.451, 0.137, 4.403, 0.959)),
]

# §5.2, text and Figure 7 (fig:synthia_mae): MAE (px) over the first 250 frames of each condition of one video
SYNTHIA_MAE = {"spring": 0.958, "dawn": 0.7991, "night": 1.2415}
SYNTHIA_FRAMES_PER_CONDITION = 250

# §5.4, Figure 9 (fig:result_mb): bad-pixel rate at 1 px (%), each pair repeated as a video
MIDDLEBURY_BAD1 = {
    "Aloe": {"Ours": 4.34, "SPS-st": 8.57, "MC-CNN": 16.72, "DispNet": 35.77},
    "Dolls": {"Ours": 6.88, "SPS-st": 15.54, "MC-CNN": 23.78, "DispNet": 44.52},
}
MIDDLEBURY = [Reported(method, "Figure 9 (fig:result_mb)", {"bad1": value}, note=scene)
              for scene, row in MIDDLEBURY_BAD1.items() for method, value in row.items()]

# §5.1: the protocol
KITTI_VO_SEQUENCES = 5             # §5.1: "we randomly select 5 KITTI VO sequences"
