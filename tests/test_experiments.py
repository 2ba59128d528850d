"""osn.experiments, osn.plot's experiment figures and osn.paper: the pieces the notebooks are made of."""
import json
import math

import matplotlib
import numpy as np
import pytest
import torch

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402

from osn import experiments as ex  # noqa: E402
from osn import record  # noqa: E402
from osn import PRESETS, load_checkpoint, paper, plot, save_checkpoint  # noqa: E402
from osn.config import ADDITIONS, METHODS, Config, differences, method_of  # noqa: E402
from osn.errors import MissingData, NoGPU, UsageError  # noqa: E402
from osn.data import FrameSequence, motorcycle, random_dot  # noqa: E402

TINY = dict(height=32, width=64, max_disp=16)


def rows_of(conditions, values):
    return [{"frame": i, "condition": c, "epe": v} for i, (c, v) in enumerate(zip(conditions, values))]


def test_config_keeps_the_preset_where_a_parameter_is_unset_and_stops_on_bad_input():
    assert ex.config("cpu", height=None, width="", device="") == PRESETS["cpu"]
    assert ex.config("cpu", height=64, width=96, seed=3).replace(seed=0) == PRESETS["cpu"].replace(height=64,
                                                                                                        width=96)
    assert (ex.config("cpu", small=True).height, ex.config("cpu", small=True).width) == ex.SMALL   # a CPU protocol
    assert ex.config("cpu", height=64, small=True).height == 64                  # a given size wins
    assert ex.config("paper", small=True) == PRESETS["paper"]                   # the other presets keep theirs
    with pytest.raises(UsageError, match="multiples of 16"):
        ex.config("cpu", height=40)
    with pytest.raises(UsageError, match="not one of"):
        ex.config("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(NoGPU, match="no CUDA GPU"):
            ex.config("gpu")


def test_scene_config_keeps_the_aspect_ratio_in_multiples_of_16_and_takes_the_scenes_range():
    cfg = ex.scene_config(PRESETS["cpu"].replace(height=256), motorcycle())                  # 741x500, GT up to 60 px
    assert (cfg.width, cfg.max_disp) == (384, 64)
    assert ex.scene_config(PRESETS["cpu"], motorcycle(), fit_width=False, max_disp=100).max_disp == 100


def test_missing_data_names_its_fetch_command(tmp_path):
    with pytest.raises(MissingData, match="get it with: python data_scripts/middlebury.py --root"):
        ex.require(tmp_path / "nowhere", "middlebury")
    assert ex.require(tmp_path, "middlebury") == tmp_path


def test_per_condition_means_over_the_first_frames_of_each():
    rows = rows_of(["a"] * 4 + ["b"] * 4, [1, 1, 9, 9, 2, 4, 9, 9])
    assert ex.per_condition(rows, "epe", first=2) == {"a": 1.0, "b": 3.0}
    assert ex.per_condition(rows, "epe") == {"a": 5.0, "b": 6.0}
    assert ex.condition_starts(rows) == [4]


def test_change_response_sees_the_rise_at_each_change_and_the_recovery():
    values = [1.0] * 10 + [5, 4, 3] + [1.5] * 7 + [6, 5, 4] + [1.2] * 7
    [dawn, night] = ex.change_response(rows_of(["s"] * 10 + ["d"] * 10 + ["n"] * 10, values), "epe", window=3)
    assert (dawn["frame"], dawn["condition"], night["frame"]) == (10, "d", 20)
    assert dawn["before"] == 1.0 and dawn["after"] == 4.0 and dawn["end"] == 1.5
    assert night["before"] == 1.5 and night["after"] == 5.0 and night["end"] == pytest.approx(1.2)


def sequence(n, tag):
    return FrameSequence(n, lambda i: f"{tag}{i}")


def test_kitti_split_primes_on_one_sequence_and_tests_on_unseen_ones():
    primer, tests = ex.kitti_split([("a", sequence(10, "a")), ("b", sequence(10, "b")), ("c", sequence(3, "c"))],
                                   4, primed=False)
    assert list(primer) == ["a0", "a1", "a2", "a3"]
    assert [(name, list(v)) for name, v in tests] == [("b", ["b0", "b1", "b2", "b3"]), ("c", ["c0", "c1", "c2"])]
    primer, [(name, test)] = ex.kitti_split([("a", sequence(10, "a"))], 4, primed=False)
    assert list(primer) == ["a0", "a1", "a2", "a3"] and list(test) == ["a4", "a5", "a6", "a7"]   # the next frames
    primer, tests = ex.kitti_split([("a", sequence(10, "a")), ("b", sequence(10, "b"))], None, primed=True)
    assert primer is None and [len(v) for _, v in tests] == [10, 10]


def test_tables_and_metrics_files(tmp_path):
    rows = [{"method": "osn", "epe": 1.23456, "d1": math.nan}, {"method": "sgbm", "epe": 2.0, "note": "x"}]
    text = record.write_table(rows, tmp_path, "t")
    assert text.splitlines()[0] == "| method | epe | d1 | note |"
    assert text.splitlines()[2] == "| osn | 1.235 |  |  |"
    assert (tmp_path / "t.md").read_text() == text
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "method,epe,d1,note"
    record.write_metrics({"a": np.float32(0.5), "b": math.inf, 3: [np.int64(2), tmp_path]}, tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert {k: v for k, v in metrics.items() if k != "tables"} == {"a": 0.5, "b": None, "3": [2, str(tmp_path)]}
    # the table is in metrics.json too, as the report reads it: every column, every row, non-finite as null
    assert metrics["tables"]["t"] == {"columns": ["method", "epe", "d1", "note"], "rows": [
        {"method": "osn", "epe": 1.23456, "d1": None, "note": None}, {"method": "sgbm", "epe": 2.0, "d1": None,
                                                                       "note": "x"}]}
    record.out_folder(tmp_path, fresh=True)                  # a notebook's next run there starts without them
    assert not (tmp_path / "metrics.json").exists() and (tmp_path / "t.csv").exists()


def test_photometric_error_is_small_with_the_true_disparity_and_larger_without():
    frame = random_dot(frames=1, **TINY)[0]
    right = ex.photometric_error(frame, frame.disp)
    wrong = ex.photometric_error(frame, frame.disp + 3)
    assert right < 0.1 and wrong > 3 * right


def test_osn_and_sgbm_are_scored_on_the_same_frames():
    cfg = ex.config("cpu", **TINY)
    video = random_dot(frames=3, **TINY)
    runs = [ex.run_osn(ex.session(cfg), video, keep=[0]), ex.run_sgbm(cfg, video)]
    for run in runs:
        assert [row["name"] for row in run.rows] == [f.name for f in video]
        assert sorted(run.disps) == ([0, 2] if run.method == "osn" else [2])
        assert run.has("epe") and run.has("photo") and not run.has("abs_rel")    # no focal and baseline
    assert runs[0].session.frames_seen == 3 and runs[1].session is None


def test_ablation_types_start_from_their_primed_net_and_only_2_and_4_learn(tmp_path):
    cfg = ex.config("cpu", **TINY)
    video = random_dot(frames=2, **TINY)
    lstm = ex.prime(cfg, video)
    save_checkpoint(lstm.session, tmp_path / "lstm.pt")
    paths, primes = ex.ablation_checkpoints(str(tmp_path / "lstm.pt"), "osn", cfg, video, tmp_path)
    assert list(primes) == [("osn", False)] and paths["osn", False] == tmp_path / "prime_osn_nolstm.pt"
    for kind, (has_lstm, learns) in ex.TYPES.items():
        run = ex.run_type(kind, "osn", paths, cfg, video)
        start = load_checkpoint(paths["osn", has_lstm]).model.state_dict()
        assert run.session.cfg.lstm == has_lstm and (run.session.cfg.adapt != "none") == learns
        same = all(torch.equal(v, run.session.model.state_dict()[k]) for k, v in start.items())
        assert same != learns, kind


def test_ablation_effects_compare_the_types_they_name():
    types = {1: {"epe": 4.0}, 2: {"epe": 2.0}, 3: {"epe": 3.0}, 4: {"epe": 1.0}}
    effects = {(e["effect"], e["types"]): e for e in ex.ablation_effects([types], "epe")}
    assert set(effects) == {("LSTM", "3 against 1"), ("LSTM", "4 against 2"), ("backprop", "2 against 1"),
                            ("backprop", "4 against 3")}
    lstm = effects["LSTM", "3 against 1"]
    assert (lstm["with"], lstm["without"], lstm["change"], lstm["gain"]) == (3.0, 4.0, -1.0, 0.25)
    assert lstm["helps in"] == "1 of 1 seeds" and math.isnan(lstm["gain sd"])
    assert effects["backprop", "4 against 3"]["gain"] == pytest.approx(2 / 3)
    worse = ex.ablation_effects([{**types, 4: {"epe": 5.0}}], "epe")
    assert [e["gain"] < 0 for e in worse] == [False, True, False, True]     # a type 4 that hurts shows as a loss


def test_ablation_effects_over_seeds_give_the_mean_gain_its_spread_and_where_it_helps():
    one = {1: {"epe": 4.0}, 2: {"epe": 2.0}, 3: {"epe": 3.0}, 4: {"epe": 1.0}}
    other = {1: {"epe": 2.0}, 2: {"epe": 2.0}, 3: {"epe": 3.0}, 4: {"epe": 1.0}}   # here the LSTM hurts type 1
    lstm = ex.ablation_effects([one, other], "epe")[0]
    assert lstm["types"] == "3 against 1" and (lstm["with"], lstm["without"]) == (3.0, 3.0)
    assert lstm["gain"] == pytest.approx((0.25 - 0.5) / 2)                   # the mean of the seeds' gains
    assert lstm["gain sd"] == pytest.approx(0.75 / 2 ** 0.5) and lstm["helps in"] == "1 of 2 seeds"
    assert ex.seed_means([one, other]) == {1: {"epe": 3.0}, 2: {"epe": 2.0}, 3: {"epe": 3.0}, 4: {"epe": 1.0}}


def test_methods_parameter_and_each_methods_config():
    assert ex.methods("sgbm, paper") == ["paper", "sgbm"] and ex.learners("paper,osn,sgbm") == ["paper", "osn"]
    with pytest.raises(UsageError, match="subset of paper,osn,sgbm"):
        ex.methods("paper,madnet")
    cfg = ex.config("cpu", **TINY)
    paper_cfg = ex.method_config(cfg, "paper")
    assert method_of(paper_cfg) == "paper" and method_of(cfg) == "osn"
    assert (paper_cfg.height, paper_cfg.width, paper_cfg.max_disp) == (cfg.height, cfg.width, cfg.max_disp)
    assert (paper_cfg.census, paper_cfg.matching_prior, paper_cfg.loss_scales, paper_cfg.upsample) == (0, 0, 1, "bilinear")
    assert (paper_cfg.lr, paper_cfg.rms_momentum) == (1e-3, 0)                  # §5: constant 0.001, RMSProp
    assert method_of(PRESETS["paper"]) == "paper" and (PRESETS["paper"].height, PRESETS["paper"].width) == (256, 512)
    assert method_of(cfg.replace(census=0)) is None                              # a mix is neither


def test_a_checkpoint_per_method(tmp_path):
    cfg = ex.config("cpu", **TINY)
    video = random_dot(frames=1, **TINY)
    pattern, runs = ex.prime_methods("paper,osn,sgbm", cfg, video, tmp_path)
    assert sorted(runs) == ["osn", "paper"] and pattern == str(tmp_path / "prime_{method}.pt")
    for m in runs:
        assert method_of(ex.session(cfg, pattern, m).cfg) == m
    with pytest.raises(UsageError, match="a checkpoint of paper, not of osn"):
        ex.session(cfg, str(tmp_path / "prime_paper.pt"), "osn")


def test_the_differences_table_is_every_field_the_methods_set():
    rows = differences()
    assert [r["field"] for r in rows] == [f for f in METHODS["osn"]]
    assert all(r["paper"] == METHODS["paper"][r["field"]] and r["osn"] == getattr(Config(), r["field"]) for r in rows)
    assert all(r["why"].startswith("osn:") for r in rows)       # each one of osn's additions, with its reason


def test_additions_go_from_the_paper_to_osn_and_the_rule_counts_only_held_out_scenes():
    steps = ex.addition_steps()
    names = list(ADDITIONS)
    assert sorted(f for fields, _ in ADDITIONS.values() for f in fields) == sorted(METHODS["osn"])
    cumulative = [s for s in steps if "+" in s]
    assert steps["paper"] == {} and steps[cumulative[-1]] == METHODS["osn"] and len(cumulative) == len(names)
    assert all(set(steps[a]) < set(steps[b]) for a, b in zip(cumulative, cumulative[1:]))
    assert f"{names[0]} alone" not in steps and steps[f"{names[1]} alone"] == {f: METHODS["osn"][f]
                                                                                for f in ADDITIONS[names[1]][0]}
    chosen = ADDITIONS[names[0]][1]
    held_out = ["street", "random dots", "Cones"]
    assert not set(held_out) & set(chosen)
    # the first addition lowers bad-1px on the scenes it was chosen on and on one of three held out: opt-in
    bad1 = {s: {sc: 10.0 for sc in [*chosen, *held_out]} for s in steps}
    bad1[cumulative[0]] = {**{sc: 1.0 for sc in chosen}, "street": 1.0, "random dots": 20.0, "Cones": 20.0}
    verdict = {(v["addition"], v["as"]): v for v in ex.addition_verdicts(bad1, steps)}
    first = verdict[names[0], "cumulative"]
    assert (first["held-out scenes"], first["helps on"], first["verdict"]) == (3, 1, "opt-in")
    assert verdict[names[0], "alone"]["helps on"] == 1                           # alone, the first is its own step
    bad1[cumulative[0]]["Cones"] = 1.0
    assert ex.addition_verdicts(bad1, steps)[0]["verdict"] == "keep"
    # with the cumulative steps only, an addition alone is not measured, so it has no row (but the first, its step)
    only = ex.addition_steps("cumulative")
    kinds = {(v["addition"], v["as"]) for v in ex.addition_verdicts({s: bad1[s] for s in only}, only)}
    assert kinds == {(a, "cumulative") for a in names} | {(names[0], "alone")}


def test_figures_return_their_artists():
    fig, axes = plt.subplots(1, 4)
    series = {"type 1": [2.0, 2.0, np.nan, 2.0], "type 2": [1.0, 1.0, 1.0, 1.0]}
    assert len(plot.curves(series, ax=axes[0], smooth=2)) == 5          # raw and smoothed per series, legend
    lines = plot.relative_error(series, "type 1", ax=axes[1])
    assert np.allclose(lines[0].get_ydata()[[0, 1, 3]], 0.5)             # (2 - 1) / 2
    assert len(plot.condition_changes(["a", "a", "b", "b"], ax=axes[2])) == 3
    frame = random_dot(frames=1, **TINY)[0]
    images = plot.image_row({"left": frame.left, "gt": frame.disp, "osn": frame.disp}, axes=axes[:3])
    assert len(images) == 3
    plt.close(fig)
    assert np.allclose(plot.running_mean([1, np.nan, 3], 3), [1, 2, 3])


def test_paper_rows_have_every_column_of_their_table():
    for row in paper.KITTI_VO + paper.ABLATION_KITTI:
        assert set(row.values) == set(paper.KITTI_METRICS) and row.source.startswith("Table")
    assert paper.KITTI_VO[-1].values == paper.ABLATION_KITTI[-1].values       # "Ours" is the type-4 row
    assert {r.note for r in paper.MIDDLEBURY} == {"Aloe", "Dolls"}
    assert paper.SYNTHIA_MAE == {"spring": 0.958, "dawn": 0.7991, "night": 1.2415}
