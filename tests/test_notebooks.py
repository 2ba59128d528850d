"""The notebooks (one per experiment of §5) run through papermill, in tiers.

Fast tier: every notebook with tiny parameters (a few frames at 32x64 on the CPU); what it records in metrics.json
must be there, finite and in range, and its figures written. Also: the committed notebooks carry no outputs, and a
notebook asked for a missing GPU or missing data stops with one line that says so.
Slow tier (`pytest -m paper`): each notebook at its CPU defaults, against the issue's bars.
"""
import json
import math
import sys
from pathlib import Path

import nbformat
import pytest
import torch

from conftest import SHARED_DATA, needs_shared
from osn import paper

papermill = pytest.importorskip("papermill")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["prime", "kitti_vo", "synthia", "ablation", "middlebury", "random_dot", "sceneflow"]
PARAMETERS = ["preset", "frames", "height", "width", "max_disp", "data", "checkpoint", "seed", "device", "out_dir"]
TINY = dict(frames=4, height=32, width=64)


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


# --- fast tier -----------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def primed(tmp_path_factory):
    """The prime notebook's tiny run: its metrics, its folder (prime.pt is the checkpoint of the others)."""
    out = tmp_path_factory.mktemp("notebooks") / "prime"
    return execute("prime", out, **TINY), out


def test_prime(primed):
    metrics, out = primed
    assert metrics["frames"] == 4 and metrics["updates"] == 4 and metrics["error"] == "epe"
    for key in ("loss_first", "loss_last", "error_first", "error_last", "seconds_per_frame"):
        assert within(metrics[key]) and metrics[key] > 0, key
    assert within(metrics["d1_first"], 0, 100) and within(metrics["d1_last"], 0, 100)
    assert (out / metrics["checkpoint"]).is_file() and len((out / "prime.csv").read_text().splitlines()) == 5
    check_figures(out, metrics)


def test_kitti_vo(tmp_path):
    metrics = execute("kitti_vo", tmp_path / "kitti_vo", **TINY)
    assert metrics["ground_truth"] and metrics["prime_frames"] == 4
    assert list(metrics["videos"].values()) == [4] * paper.KITTI_VO_SEQUENCES
    for method in ("osn", "sgbm"):
        check_kitti(metrics[method])
    assert metrics["reported"]["Ours"] == paper.KITTI_VO[-1].values
    assert "reported" in (tmp_path / "kitti_vo" / "kitti_vo.md").read_text()
    check_figures(tmp_path / "kitti_vo", metrics)


def test_synthia_from_the_primed_checkpoint(primed, tmp_path):
    checkpoint = str(primed[1] / "prime.pt")
    metrics = execute("synthia", tmp_path / "synthia", **TINY, checkpoint=checkpoint)
    assert metrics["checkpoint"] == checkpoint and not (tmp_path / "synthia" / "prime.pt").exists()
    assert list(metrics["mae"]) == ["spring", "dawn", "night"] and metrics["frames_per_condition"] == 4
    assert all(within(v, 0, 64) for m in ("mae", "sgbm_mae") for v in metrics[m].values())
    assert [(c["frame"], c["condition"]) for c in metrics["changes"]] == [(4, "dawn"), (8, "night")]
    assert all(within(c[k]) for c in metrics["changes"] for k in ("before", "after", "end"))
    check_figures(tmp_path / "synthia", metrics)


def test_ablation(primed, tmp_path):
    """The LSTM net from the prime notebook, the no-LSTM net primed in the notebook."""
    out = tmp_path / "ablation"
    metrics = execute("ablation", out, **TINY, checkpoint=str(primed[1] / "prime.pt"))
    assert metrics["prime_frames"] == {"nolstm": 4} and Path(metrics["checkpoints"]["nolstm"]).is_file()
    assert sorted(metrics["types"]) == ["1", "2", "3", "4"] and metrics["error"] == "epe"
    for values in metrics["types"].values():
        check_kitti(values)
        assert within(values["epe"], 0, 64)
    check_figures(out, metrics)


def test_middlebury_motorcycle_at_ground_truth_resolution(tmp_path):
    metrics = execute("middlebury", tmp_path / "middlebury", frames=3, height=32)
    scene = metrics["scenes"]["Motorcycle"]
    assert scene["ground_truth_size"] == [500, 741] and scene["input_size"] == [32, 48]   # the scene's aspect ratio
    assert metrics["counted_at"] == "ground-truth resolution"
    for method in ("osn", "sgbm"):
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
    assert (tmp_path / "middlebury" / "middlebury_regions.csv").is_file()
    check_figures(tmp_path / "middlebury", metrics)


def test_random_dot(tmp_path):
    metrics = execute("random_dot", tmp_path / "random_dot", **TINY)
    for method in ("osn", "sgbm"):
        assert within(metrics[method]["bad1_noc"], 0, 100) and within(metrics[method]["epe"], 0, 64)
    check_figures(tmp_path / "random_dot", metrics)


def test_sceneflow_stands_in_with_driving(tmp_path):
    metrics = execute("sceneflow", tmp_path / "sceneflow", **TINY)
    assert metrics["stand_in"] and len(metrics["shown"]) == 2
    assert all(within(row["epe"], 0, 64) and within(row["photo"], 0, 1) for row in metrics["shown"])
    check_figures(tmp_path / "sceneflow", metrics)


@needs_shared
def test_middlebury_runs_every_scene_under_a_root_of_several_years(tmp_path):
    metrics = execute("middlebury", tmp_path / "mb", frames=2, height=32, data=str(SHARED_DATA / "middlebury"))
    assert {"Motorcycle", "Art", "Cones", "tsukuba", "Plastic"} <= set(metrics["scenes"])
    assert all(within(s["osn"]["bad1"], 0, 100) and within(s["sgbm"]["bad1"], 0, 100)
               for s in metrics["scenes"].values())
    for method in ("osn", "sgbm"):   # the table's summary: each method's mean over the scenes
        values = [s[method]["bad1"] for s in metrics["scenes"].values()]
        assert metrics["mean"][method]["bad1"] == pytest.approx(sum(values) / len(values))
    assert f"mean of {len(metrics['scenes'])}" in (tmp_path / "mb" / "middlebury.md").read_text()


@needs_shared
def test_kitti_vo_without_ground_truth_shows_the_photometric_error(tmp_path):
    metrics = execute("kitti_vo", tmp_path / "kv", frames=3, height=32, width=96,
                      data=str(SHARED_DATA / "kitti_raw" / "2011_09_26"))
    assert not metrics["ground_truth"] and metrics["videos"] == {"2011_09_26_drive_0001_sync (frames 3-)": 3}
    assert within(metrics["osn"]["photo"], 0, 1) and within(metrics["sgbm"]["photo"], 0, 1)
    check_figures(tmp_path / "kv", metrics)


@needs_shared
def test_sceneflow_reads_a_sceneflow_folder(tmp_path):
    metrics = execute("sceneflow", tmp_path / "sf", **TINY, data=str(SHARED_DATA / "sceneflow"))
    assert not metrics["stand_in"] and metrics["frames"] == 2
    assert all(within(row["epe"]) for row in metrics["shown"])


def test_missing_data_names_the_command_that_fetches_it(tmp_path):
    with pytest.raises(papermill.PapermillExecutionError) as info:
        execute("sceneflow", tmp_path / "missing", **TINY, data=str(tmp_path / "nowhere"))
    assert info.value.ename == "SystemExit"
    assert "not found; get it with: python data_scripts/sceneflow.py --root" in info.value.evalue


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is here")
def test_gpu_preset_without_a_gpu_says_so(tmp_path):
    with pytest.raises(papermill.PapermillExecutionError) as info:
        execute("random_dot", tmp_path / "gpu", preset="gpu", frames=2)
    assert info.value.ename == "SystemExit" and "torch sees no CUDA GPU" in info.value.evalue
    assert not (tmp_path / "gpu" / "metrics.json").exists()


# --- slow tier: the CPU defaults against the bars ----------------------------------------------------------

@pytest.mark.paper
def test_paper_prime_converges(tmp_path):
    metrics = execute("prime", tmp_path / "prime")
    assert metrics["loss_last"] < metrics["loss_first"] and metrics["error_last"] < 0.5 * metrics["error_first"]


@pytest.mark.paper
def test_paper_kitti_vo(tmp_path):
    metrics = execute("kitti_vo", tmp_path / "kitti_vo")
    check_kitti(metrics["osn"])
    check_kitti(metrics["sgbm"])


@pytest.mark.paper
def test_paper_middlebury_osn_beats_sgbm_on_motorcycle(tmp_path):
    metrics = execute("middlebury", tmp_path / "middlebury")
    scene = metrics["scenes"]["Motorcycle"]
    assert scene["osn"]["bad1"] < scene["sgbm"]["bad1"], scene


@pytest.mark.paper
@needs_shared
def test_paper_middlebury_osn_beats_sgbm_on_every_shared_scene(tmp_path):
    metrics = execute("middlebury", tmp_path / "middlebury", data=str(SHARED_DATA / "middlebury"))
    worse = {name: (s["osn"]["bad1"], s["sgbm"]["bad1"]) for name, s in metrics["scenes"].items()
             if not s["osn"]["bad1"] < s["sgbm"]["bad1"]}
    assert not worse, worse


@pytest.mark.paper
def test_paper_random_dot_under_2_percent_bad1_noc(tmp_path):
    metrics = execute("random_dot", tmp_path / "random_dot")
    assert metrics["osn"]["bad1_noc"] < 2.0, metrics["osn"]


@pytest.mark.paper
def test_paper_season_curve_rises_at_each_change_and_falls_back(tmp_path):
    metrics = execute("synthia", tmp_path / "synthia")
    for change in metrics["changes"]:
        assert change["after"] > change["before"] and change["end"] < change["after"], change
    assert all(v < 1.5 for v in metrics["mae"].values()), metrics["mae"]


@pytest.mark.paper
def test_paper_ablation_backprop_and_lstm_help(tmp_path):
    types = execute("ablation", tmp_path / "ablation")["types"]
    assert types["4"]["epe"] < types["3"]["epe"], (types["3"], types["4"])
    assert types["2"]["epe"] < types["1"]["epe"], (types["1"], types["2"])


@pytest.mark.paper
def test_paper_sceneflow_stand_in_learns(tmp_path):
    metrics = execute("sceneflow", tmp_path / "sceneflow")
    assert metrics["photo_last10"] < metrics["photo_first"]
