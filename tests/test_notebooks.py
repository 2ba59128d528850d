"""The notebooks (one per experiment of §5) run through papermill, in tiers.

Fast tier: every notebook with tiny parameters (two frames at 32x64 on the CPU); what it records in metrics.json
must be there, finite and in range, and its figures written. Also: the committed notebooks carry no outputs, and a
notebook asked for missing data stops with one line that says so (as for a missing GPU, which ex.config, the
notebooks' first call, raises: test_experiments).
Slow tier (`pytest -m paper`): each notebook at its CPU defaults, against the issue's bars; with OSN_RUNS=DIR,
on the runs of an earlier `osn report --preset cpu --out DIR` instead of its own.
"""
import json
import math
import os
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

from conftest import SHARED_DATA, needs_shared
from osn import paper

papermill = pytest.importorskip("papermill")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["prime", "kitti_vo", "synthia", "ablation", "middlebury", "random_dot", "sceneflow", "additions"]
PARAMETERS = ["preset", "methods", "frames", "height", "width", "max_disp", "data", "checkpoint", "seed", "device",
              "out_dir"]
TINY = dict(frames=2, height=32, width=64)
FRAMES = TINY["frames"]
LEARNERS = ("paper", "osn")
METHODS = (*LEARNERS, "sgbm")
LABELS = {"paper": "osn, the paper's method", "osn": "osn (defaults)", "sgbm": "StereoSGBM"}


@pytest.fixture(autouse=True)
def agg(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "agg")           # the kernel inherits it: figures are only saved


def execute(name: str, out: Path, **parameters) -> dict:
    """Run notebooks/<name>.ipynb with parameters, out_dir=out; return its metrics.json."""
    papermill.execute_notebook(str(NOTEBOOKS / f"{name}.ipynb"), str(out.parent / f"{out.name}.ipynb"),
                               parameters={**parameters, "out_dir": str(out)}, kernel_name="python3",
                               cwd=str(NOTEBOOKS), progress_bar=False)
    return json.loads((out / "metrics.json").read_text())


def within(value, lo=0.0, hi=math.inf) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi


def check_figures(out: Path, metrics: dict):
    assert metrics["figures"]
    for name in metrics["figures"]:
        assert (out / name).stat().st_size > 1000, name


def check_kitti(values: dict):
    assert within(values["abs_rel"]) and within(values["sq_rel"]) and within(values["rmse"], 0, 80)
    assert within(values["rmse_log"]) and within(values["d1"], 0, 100) and within(values["delta1"], 0, 1)


# --- the committed notebooks ---------------------------------------------------------------------------------------

def test_every_experiment_has_a_notebook():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.stem)
def test_committed_without_outputs_and_with_a_parameters_cell(path):
    nb = nbformat.read(path, as_version=4)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    code = [c for c in nb.cells if c.cell_type == "code"]
    carrying = [i for i, c in enumerate(code) if c.outputs or c.execution_count is not None]
    assert not carrying, f"{path.name}: code cells {carrying} carry outputs or execution counts; clear them"
    tagged = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and code.index(tagged[0]) == 1, "the second code cell, and only it, is tagged parameters"
    names = [line.split("=")[0].strip() for line in tagged[0].source.splitlines() if "=" in line]
    assert names[:len(PARAMETERS)] == PARAMETERS, "the common parameters first, in order; a notebook's own after them"


def test_the_python3_kernel_is_this_python():
    """papermill's kernel_name="python3" must start this interpreter (the venv's, which has osn): ipykernel's own
    kernelspec says "python", which jupyter_client replaces by sys.executable."""
    from jupyter_client.kernelspec import KernelSpecManager

    spec = KernelSpecManager().get_kernel_spec("python3")
    command = spec.argv[0]
    assert command in ("python", "python3") or Path(command).resolve() == Path(sys.executable).resolve(), (
        f"kernel python3 ({spec.resource_dir}) runs {command}, not {sys.executable}")


# --- fast tier: every notebook with both methods at tiny size -----------------------------------------------------

def check_rows(table: dict, methods=METHODS, column="method"):
    """A recorded table (metrics.json "tables") has a row of each method, under its label."""
    assert {LABELS[m] for m in methods} <= {row[column] for row in table["rows"]}, table["rows"]


@pytest.fixture(scope="module")
def primed(tmp_path_factory):
    """The prime notebook's tiny run: its metrics, its folder (prime_<method>.pt are the others' checkpoints)."""
    out = tmp_path_factory.mktemp("notebooks") / "prime"
    return execute("prime", out, **TINY), out


def test_prime(primed):
    metrics, out = primed
    assert metrics["frames"] == FRAMES and metrics["error"] == "epe"
    for m in METHODS:
        assert metrics[m]["updates"] == (0 if m == "sgbm" else FRAMES)
        for part in ("first", "last"):
            assert within(metrics[m][part]["epe"], 0, 64) and within(metrics[m][part]["d1"], 0, 100)
    for m in LEARNERS:
        assert within(metrics[m]["first"]["loss"]) and metrics[m]["seconds_per_frame"] > 0
        assert (out / metrics["checkpoints"][m]).is_file()
    check_rows(metrics["tables"]["prime"])
    assert len((out / "prime_frames.csv").read_text().splitlines()) == 1 + 3 * FRAMES     # per frame, not in the report
    assert "prime_frames" not in metrics["tables"]
    check_figures(out, metrics)


def test_the_checkpoints_are_of_their_method(primed):
    from osn import load_checkpoint
    from osn.config import method_of

    assert {m: method_of(load_checkpoint(primed[1] / f"prime_{m}.pt").cfg) for m in LEARNERS} == {m: m for m in LEARNERS}


def test_kitti_vo(tmp_path):
    metrics = execute("kitti_vo", tmp_path / "kitti_vo", **{**TINY, "frames": 1})
    assert metrics["ground_truth"] and metrics["prime_frames"] == 1
    assert list(metrics["videos"].values()) == [1] * paper.KITTI_VO_SEQUENCES
    for method in METHODS:
        check_kitti(metrics[method])
    assert metrics["reported"]["Ours"] == paper.KITTI_VO[-1].values
    table = metrics["tables"]["kitti_vo"]
    check_rows(table)
    assert any(row["source"].startswith("reported") and row["method"] == "Ours" for row in table["rows"])
    check_figures(tmp_path / "kitti_vo", metrics)


def test_synthia_from_the_primed_checkpoints(primed, tmp_path):
    checkpoint = str(primed[1] / "prime_{method}.pt")
    metrics = execute("synthia", tmp_path / "synthia", **TINY, checkpoint=checkpoint)
    assert metrics["checkpoint"] == checkpoint and not list((tmp_path / "synthia").glob("*.pt"))
    assert metrics["frames_per_condition"] == FRAMES
    for m in METHODS:
        assert list(metrics["mae"][m]) == ["spring", "dawn", "night"]
        assert all(within(v, 0, 64) for v in metrics["mae"][m].values())
    for m in LEARNERS:
        assert [(c["frame"], c["condition"]) for c in metrics["changes"][m]] == [(FRAMES, "dawn"), (2 * FRAMES, "night")]
        assert all(within(c[k]) for c in metrics["changes"][m] for k in ("before", "after", "end"))
    columns = metrics["tables"]["synthia"]["columns"]
    assert all(f"{LABELS[m]}: MAE (px)" in columns for m in METHODS) and any("reported" in c for c in columns)
    check_figures(tmp_path / "synthia", metrics)


def check_ablation(metrics: dict, seeds: list[int], learners=LEARNERS):
    """The four types and the four comparisons of each method run, their means over the seeds, and SGBM's row."""
    assert metrics["seeds"] == seeds and sorted(metrics["by_seed"]) == [str(k) for k in seeds]
    assert metrics["error"] == "epe" and sorted(metrics["types"]) == sorted(learners)
    for m in learners:
        assert sorted(metrics["types"][m]) == ["1", "2", "3", "4"]
        for kind, values in metrics["types"][m].items():
            check_kitti(values)
            assert within(values["epe"], 0, 64)
            assert values["epe"] == pytest.approx(sum(metrics["by_seed"][str(k)]["types"][m][kind]["epe"]
                                                      for k in seeds) / len(seeds))
        effects = metrics["effects"][m]
        assert [(e["effect"], e["types"]) for e in effects] == [
            ("LSTM", "3 against 1"), ("LSTM", "4 against 2"), ("backprop", "2 against 1"), ("backprop", "4 against 3")]
        for e in effects:   # each comparison is of the two types it names, and counts the seeds where it helps
            on, off = (int(t) for t in e["types"].split(" against "))
            assert e["with"] == metrics["types"][m][str(on)]["epe"] and e["without"] == metrics["types"][m][str(off)]["epe"]
            gains = [(s["types"][m][str(off)]["epe"] - s["types"][m][str(on)]["epe"]) / s["types"][m][str(off)]["epe"]
                     for s in metrics["by_seed"].values()]
            assert e["gain"] == pytest.approx(sum(gains) / len(gains))
            assert e["helps in"] == f"{sum(g > 0 for g in gains)} of {len(seeds)} seeds"
    check_kitti(metrics["sgbm"])   # SGBM once on each seed's test video: the reference row
    check_rows(metrics["tables"]["ablation"], (*learners, "sgbm"))
    check_rows(metrics["tables"]["ablation_effects"], learners)


def test_ablation(primed, tmp_path):
    """The LSTM nets from the prime notebook, the no-LSTM nets primed in the notebook: one seed."""
    out = tmp_path / "ablation"
    checkpoints = ",".join(str(primed[1] / f"prime_{m}.pt") for m in LEARNERS)
    metrics = execute("ablation", out, **TINY, checkpoint=checkpoints, seeds=1)
    assert metrics["by_seed"]["0"]["prime_frames"] == {f"{m} no-LSTM": FRAMES for m in LEARNERS}
    assert all(Path(metrics["by_seed"]["0"]["checkpoints"][f"{m} no-LSTM"]).is_file() for m in LEARNERS)
    check_ablation(metrics, [0])
    check_figures(out, metrics)


def test_ablation_over_seeds_of_a_methods_subset(tmp_path):
    """Every net primed here, once per seed; the tables give the seeds' means. `methods` picks the rows: osn's
    defaults and SGBM, not the paper's method."""
    out = tmp_path / "ablation"
    metrics = execute("ablation", out, **{**TINY, "frames": 1}, seed=3, seeds=2, methods="osn,sgbm")
    assert all(s["prime_frames"] == {f"osn {n}": 1 for n in ("LSTM", "no-LSTM")}
               for s in metrics["by_seed"].values())
    check_ablation(metrics, [3, 4], learners=["osn"])
    assert not any(LABELS["paper"] in json.dumps(t["rows"]) for t in metrics["tables"].values())
    assert (out / "ablation_effects_by_seed.csv").is_file()
    with pytest.raises(papermill.PapermillExecutionError) as info:   # one seed's primed nets, two seeds asked
        execute("ablation", tmp_path / "given", **TINY, checkpoint="x.pt", seeds=2)
    assert info.value.ename == "UsageError" and "give -p seeds 1" in info.value.evalue


def test_middlebury_motorcycle_at_ground_truth_resolution(tmp_path):
    metrics = execute("middlebury", tmp_path / "middlebury", frames=FRAMES, height=32)
    scene = metrics["scenes"]["Motorcycle"]
    assert scene["ground_truth_size"] == [500, 741] and scene["input_size"] == [32, 48]   # the scene's aspect ratio
    assert metrics["counted_at"] == "ground-truth resolution"
    for method in METHODS:
        values = scene[method]
        assert within(values["bad1"], 0, 100) and within(values["bad2"], 0, values["bad1"])
        assert within(values["bad1_noc"], 0, 100)
        regions = scene["regions"][method]
        assert all(within(regions[f"bad1_{r}"], 0, 100) for r in ("occ", "disc", "untex"))
        assert within(regions["share_disc"], 0, regions["share_nonocc"])
    # SGBM's one map is scored both ways: its regions' all and nonocc are the table's bad1 and bad1_noc
    sgbm, regions = scene["sgbm"], scene["regions"]["sgbm"]
    assert regions["bad1_all"] == pytest.approx(sgbm["bad1"])
    assert regions["bad1_nonocc"] == pytest.approx(sgbm["bad1_noc"])
    check_rows(metrics["tables"]["middlebury"])
    check_rows(metrics["tables"]["middlebury_regions"])
    check_figures(tmp_path / "middlebury", metrics)


def test_random_dot_runs_each_method_as_defined_and_means_the_seeds(tmp_path):
    metrics = execute("random_dot", tmp_path / "random_dot", **TINY, seed=3, seeds=2)
    assert metrics["seeds"] == [3, 4]
    for method in METHODS:
        assert within(metrics[method]["bad1_noc"], 0, 100) and within(metrics[method]["epe"], 0, 64)
        per_seed = [metrics["by_seed"][str(k)][method]["bad1_noc"] for k in metrics["seeds"]]
        assert metrics[method]["bad1_noc"] == pytest.approx(np.mean(per_seed))
        assert metrics["sd_bad1_noc"][method] == pytest.approx(np.std(per_seed, ddof=1))
    check_rows(metrics["tables"]["random_dot"])
    check_rows(metrics["tables"]["random_dot_by_seed"])
    check_figures(tmp_path / "random_dot", metrics)


def test_sceneflow_stands_in_with_driving(tmp_path):
    metrics = execute("sceneflow", tmp_path / "sceneflow", **TINY)
    frames = sorted({row["frame"] for row in metrics["shown"]})
    assert metrics["stand_in"] and [(row["frame"], row["method"]) for row in metrics["shown"]] == [
        (f, LABELS[m]) for f in frames for m in METHODS]
    assert all(within(row["epe"], 0, 64) and within(row["photo"], 0, 1) for row in metrics["shown"])
    check_rows(metrics["tables"]["sceneflow"])
    check_figures(tmp_path / "sceneflow", metrics)


def test_additions_steps_from_the_paper_to_osn(tmp_path):
    from osn.config import ADDITIONS, METHODS as FIELDS

    metrics = execute("additions", tmp_path / "additions", **{**TINY, "frames": 1}, steps="cumulative,alone")
    steps = list(metrics["steps"])
    assert steps[0] == "paper" and metrics["steps"]["paper"] == {}
    cumulative = [s for s in steps if "+" in s]
    assert len(cumulative) == len(ADDITIONS) and metrics["steps"][cumulative[-1]] == FIELDS["osn"]
    assert len(steps) == 1 + 2 * len(ADDITIONS) - 1                          # the first addition alone is its step
    assert set(metrics["bad1"]) == set(steps) and set(metrics["sgbm"]) == {"Motorcycle", "street", "random dots"}
    assert all(within(v, 0, 100) for row in metrics["bad1"].values() for v in row.values())
    assert [row["field"] for row in metrics["tables"]["differences"]["rows"]] == sorted(
        FIELDS["paper"], key=list(FIELDS["osn"]).index)
    verdicts = metrics["tables"]["additions_verdicts"]["rows"]
    assert {(v["addition"], v["as"]) for v in verdicts} == {(a, k) for a in ADDITIONS for k in ("cumulative", "alone")}
    check_figures(tmp_path / "additions", metrics)


@needs_shared
def test_middlebury_runs_every_scene_under_a_root_of_several_years(tmp_path):
    root = tmp_path / "middlebury"              # a scene of each year of the shared root, as the years lay them out
    for scene in ("2001/tsukuba", "2003/Cones", "2005/Art", "2006/Plastic", "2014/trainingQ/Motorcycle"):
        (root / scene).parent.mkdir(parents=True, exist_ok=True)
        (root / scene).symlink_to(SHARED_DATA / "middlebury" / scene)
    metrics = execute("middlebury", tmp_path / "mb", frames=1, height=32, data=str(root), methods="osn,sgbm")
    assert sorted(metrics["scenes"]) == sorted(["Motorcycle", "Art", "Cones", "tsukuba", "Plastic"])
    assert all(within(s["osn"]["bad1"], 0, 100) and within(s["sgbm"]["bad1"], 0, 100)
               for s in metrics["scenes"].values())
    for method in ("osn", "sgbm"):   # the table's summary: each method's mean over the scenes
        values = [s[method]["bad1"] for s in metrics["scenes"].values()]
        assert metrics["mean"][method]["bad1"] == pytest.approx(sum(values) / len(values))
    assert f"mean of {len(metrics['scenes'])}" in (tmp_path / "mb" / "middlebury.md").read_text()


@needs_shared
def test_kitti_vo_without_ground_truth_shows_the_photometric_error(tmp_path):
    metrics = execute("kitti_vo", tmp_path / "kv", frames=FRAMES, height=32, width=96,
                      data=str(SHARED_DATA / "kitti_raw" / "2011_09_26"))
    assert not metrics["ground_truth"] and metrics["videos"] == {f"2011_09_26_drive_0001_sync (frames {FRAMES}-)": FRAMES}
    assert all(within(metrics[m]["photo"], 0, 1) for m in METHODS)
    check_figures(tmp_path / "kv", metrics)


@needs_shared
def test_sceneflow_reads_a_sceneflow_folder(tmp_path):
    metrics = execute("sceneflow", tmp_path / "sf", **TINY, data=str(SHARED_DATA / "sceneflow"))
    assert not metrics["stand_in"] and metrics["frames"] == 2
    assert all(within(row["epe"]) for row in metrics["shown"])


def test_missing_data_names_the_command_that_fetches_it(tmp_path):
    with pytest.raises(papermill.PapermillExecutionError) as info:
        execute("sceneflow", tmp_path / "missing", **TINY, data=str(tmp_path / "nowhere"))
    assert info.value.ename == "MissingData"
    assert info.value.traceback[-1].count("\n") == 0 and "Traceback" not in "".join(info.value.traceback)  # one line
    assert "not found; get it with: python data_scripts/sceneflow.py --root" in info.value.evalue
    assert not (tmp_path / "missing" / "metrics.json").exists()


# --- slow tier: the CPU defaults, both methods, and the bars osn's defaults are held to ---------------------------

@pytest.fixture(scope="module")
def cpu_default(tmp_path_factory):
    """Each notebook at its CPU defaults (data as given), run once per test module: its metrics. With OSN_RUNS=DIR,
    the metrics of the earlier runs in DIR instead (an `osn report --preset cpu --out DIR`: DIR/<notebook>/; a run
    given data: DIR/<notebook>-<the data folder's name>/), so that the bars are checked on the report's runs; a test
    whose run DIR does not have skips, naming it."""
    runs, earlier = {}, os.environ.get("OSN_RUNS")

    def run(name: str, **parameters) -> dict:
        key = (name, *sorted(parameters.items()))
        if key not in runs:
            if earlier:
                saved = Path(earlier) / "-".join([name, *(Path(v).name for v in parameters.values())]) / "metrics.json"
                if not saved.is_file():
                    given = ", ".join(f"{k}={os.path.relpath(v)}" for k, v in parameters.items())
                    pytest.skip(f"OSN_RUNS={earlier} has no run of {name}{' with ' + given if given else ''}: "
                                f"no {saved}")
                runs[key] = json.loads(saved.read_text())
            else:
                runs[key] = execute(name, tmp_path_factory.mktemp(name) / name, **parameters)
        return runs[key]
    return run


@pytest.mark.paper
@pytest.mark.parametrize("name", [n for n in NAMES if n != "additions"])
def test_paper_every_table_carries_both_methods_and_sgbm(cpu_default, name):
    for table_name, table in cpu_default(name)["tables"].items():
        if "method" in table["columns"]:
            check_rows(table, LEARNERS if table_name == "ablation_effects" else METHODS)


@pytest.mark.paper
def test_paper_prime_converges(cpu_default):
    metrics = cpu_default("prime")
    for m in LEARNERS:
        first, last = metrics[m]["first"], metrics[m]["last"]
        assert last["loss"] < first["loss"] and last["epe"] < 0.5 * first["epe"], (m, first, last)


@pytest.mark.paper
def test_paper_kitti_vo(cpu_default):
    metrics = cpu_default("kitti_vo")
    for m in METHODS:
        check_kitti(metrics[m])


@pytest.mark.paper
def test_paper_middlebury_osn_beats_sgbm_on_motorcycle(cpu_default):
    scene = cpu_default("middlebury")["scenes"]["Motorcycle"]
    assert scene["osn"]["bad1"] < scene["sgbm"]["bad1"], \
        f"Motorcycle bad-1px: osn {scene['osn']['bad1']:.4g} %, SGBM {scene['sgbm']['bad1']:.4g} %"


@pytest.mark.paper
@needs_shared
def test_paper_middlebury_osn_beats_sgbm_on_every_shared_scene(cpu_default):
    metrics = cpu_default("middlebury", data=str(SHARED_DATA / "middlebury"))
    worse = {name: f"osn {s['osn']['bad1']:.4g} %, SGBM {s['sgbm']['bad1']:.4g} %"
             for name, s in metrics["scenes"].items() if not s["osn"]["bad1"] < s["sgbm"]["bad1"]}
    assert not worse, f"bad-1px not below SGBM's on {len(worse)} of {len(metrics['scenes'])}: {worse}"


@pytest.mark.paper
def test_paper_random_dot_osn_beats_sgbm(cpu_default):
    metrics = cpu_default("random_dot")
    assert metrics["osn"]["bad1_noc"] < metrics["sgbm"]["bad1_noc"], \
        f"bad-1px non-occluded: osn {metrics['osn']['bad1_noc']:.4g} %, SGBM {metrics['sgbm']['bad1_noc']:.4g} %"


@pytest.mark.paper
def test_paper_season_curve_rises_at_each_change_and_falls_back(cpu_default):
    metrics = cpu_default("synthia")
    for change in metrics["changes"]["osn"]:
        assert change["after"] > change["before"] and change["end"] < change["after"], \
            (f"osn's mean error at {change['condition']} (frame {change['frame']}, {change['window']}-frame windows): "
             f"before {change['before']:.4g}, after {change['after']:.4g}, at its end {change['end']:.4g} px")


@pytest.mark.paper
def test_paper_ablation_backprop_and_lstm_help_osn(cpu_default):
    effects = cpu_default("ablation")["effects"]["osn"]
    assert all(e["gain"] > 0 for e in effects if e["types"] in ("4 against 3", "2 against 1")), effects


@pytest.mark.paper
def test_paper_sceneflow_stand_in_learns(cpu_default):
    metrics = cpu_default("sceneflow")
    for m in LEARNERS:
        assert metrics[m]["photo"] < metrics["first"][m]["photo"], \
            f"{m}: photometric error {metrics['first'][m]['photo']:.4g} at first, {metrics[m]['photo']:.4g} at the end"


@pytest.mark.paper
@needs_shared
def test_paper_additions_on_every_shared_scene(cpu_default):
    metrics = cpu_default("additions", data=str(SHARED_DATA / "middlebury"))
    assert len(metrics["sgbm"]) == 14 and all(len(row) == 14 for row in metrics["bad1"].values())
