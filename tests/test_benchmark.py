"""The benchmarks' --smallest runs print their tables with every column and finite, consistent numbers."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from osn.config import MAP_FIELDS

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
COLUMNS = ["size", "D", "mode", "s/frame", "frames/s", "peak memory (MiB)", "params", "GFLOP/frame", "GFLOP/s",
           "of matmul rate"]
PART_COLUMNS = ["size", "part", "forward s", "backward s", "GFLOP", "of matmul rate", "MiB in+out", "of bandwidth"]


def tables(stdout: str) -> list[list[dict]]:
    """Each Markdown table of the output as a list of row dicts."""
    found, current = [], []
    for line in stdout.splitlines() + [""]:
        if line.startswith("|"):
            current.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif current:
            found.append([dict(zip(current[0], r)) for r in current[2:]])
            current = []
    return found


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    """A benchmark in a subprocess, its output captured; torch's default there is 2 threads (OMP_NUM_THREADS), so
    that a --threads the benchmark honours can be seen."""
    return subprocess.run([sys.executable, str(BENCHMARKS / script), *args], capture_output=True, text=True,
                          timeout=300, check=True, env={**os.environ, "OMP_NUM_THREADS": "2"})


def number(text: str) -> float:
    return float(text.replace(",", "").rstrip("%"))


def printed_as(cell: str, value) -> bool:
    """The --json value is the printed cell: the same text, or the number to the cell's last digit (a % cell: the
    fraction in percent)."""
    if not isinstance(value, float):
        return cell == value if isinstance(value, str) else cell.replace(",", "") == str(value)
    text, scale = cell.replace(",", "").rstrip("%"), 100 if cell.endswith("%") else 1
    step = 10.0 ** -len(text.partition(".")[2])
    return float(text) == pytest.approx(value * scale, abs=0.5001 * step) or float(text) == pytest.approx(
        value * scale, rel=5e-4)


def test_online_step_prints_the_modes_and_the_parts(tmp_path):
    proc = run("online_step.py", "--smallest", "--threads", "1", "--json", str(tmp_path / "step.json"))
    assert proc.stdout.startswith("torch ") and "1 threads" in proc.stdout.splitlines()[0]
    modes, parts = tables(proc.stdout)
    assert list(modes[0]) == COLUMNS and list(parts[0]) == PART_COLUMNS
    assert [r["mode"] for r in modes] == ["forward", "full", "full+reference", "full+prior", "mad", "every:4",
                                        "none", "full+amp"]
    for r in modes:
        values = {k: number(r[k]) for k in COLUMNS[3:]}
        assert all(math.isfinite(v) and v >= 0 for v in values.values()), r
        assert values["frames/s"] == pytest.approx(1 / values["s/frame"], rel=0.01)
        assert values["GFLOP/frame"] > 0 and values["params"] > 1000
    flops = {r["mode"]: number(r["GFLOP/frame"]) for r in modes}
    assert flops["full"] > 2 * flops["forward"]                      # backward costs about 2 forwards
    assert flops["forward"] < flops["mad"] < flops["full"]           # one block's backward, not all of them
    assert flops["every:4"] == pytest.approx(flops["forward"] + (flops["full"] - flops["forward"]) / 4, rel=0.05)
    assert flops["none"] == pytest.approx(flops["forward"], rel=0.01)
    assert flops["full+reference"] > 1.2 * flops["full"]             # the fused first layer's saving
    names = [r["part"] for r in parts]
    assert names[0].startswith("Feature-Net") and any(n.startswith("volume + first 3D conv") for n in names)
    assert names[-1].startswith("RMSProp step")
    for r in parts:
        assert all(math.isfinite(number(r[k])) and number(r[k]) >= 0 for k in PART_COLUMNS[2:]), r
    # --json: the same tables unrounded (osn report --speed reads them), the machine's rates beside them
    result = json.loads((tmp_path / "step.json").read_text())
    assert result["machine"]["float32 matmul GFLOP/s"] > 0 and result["machine"]["memory bandwidth GB/s"] > 0
    assert "--smallest" in result["command"] and result["machine"]["threads"] == 1
    assert result["machine"]["cpu kernels"] == torch.backends.cpu.get_cpu_capability()   # speed depends on them
    for name, printed in (("modes", modes), ("parts", parts)):
        table = result["tables"][name]
        assert table["columns"] == list(printed[0]) and len(table["rows"]) == len(printed)
        assert all(printed_as(r[k], v[k]) for r, v in zip(printed, table["rows"]) for k in r), name


def test_adapt_modes_prints_error_and_speed_per_mode():
    proc = run("adapt_modes.py", "--sources", "driving", "--modes", "full,every:2,none", "--frames", "4",
               "--height", "32", "--width", "64", "--threads", "1")
    [rows] = tables(proc.stdout)
    assert [(r["source"], r["mode"], r["updates"]) for r in rows] == [("driving", "full", "4"),
                                                                       ("driving", "every:2", "2"),
                                                                       ("driving", "none", "0")]
    for r in rows:
        assert all(math.isfinite(number(r[k])) for k in ("EPE", "bad-3px %", "s/frame", "frames/s")), r


def test_real_scenes_scores_every_kind_of_shared_scene(shared_data, tmp_path):
    out = tmp_path / "real.json"
    proc = run("real_scenes.py", "--data", str(shared_data), "--height", "32", "--frames", "2", "--kitti-frames",
               "2", "--passes", "2", "--seeds", "2", "--scenes", "tsukuba,kitti,dmb", "--threads", "1", "--json",
               str(out), "--maps", str(tmp_path / "maps"))
    result = json.loads(out.read_text())
    table = result["tables"]["real_scenes"]
    assert set(result) >= {"title", "machine", "config"} and result["config"]["fields"]["height"] == 32
    assert result["machine"]["cpu kernels"] == torch.backends.cpu.get_cpu_capability()   # a seed's run differs by it
    assert result["command"].startswith("python benchmarks/real_scenes.py --data ")
    assert [r["scene"] for r in table["rows"]] == [r["scene"] for r in tables(proc.stdout)[0]]
    made = [line for line in proc.stderr.splitlines() if ": osn " in line]     # each row's line, as it was made
    assert [line.split(": osn ")[0] for line in made] == [f"{r['scene']} seed {r['seed']}" for r in table["rows"]]
    kinds = {"kitti_raw": "kitti raw", "middlebury": "middlebury", "sceneflow": "sceneflow"}
    assert {r["kind"] for r in table["rows"]} == {k for d, k in kinds.items() if (shared_data / d).is_dir()}
    for r in table["rows"]:
        assert list(r) == table["columns"] and r["size"].startswith("32x"), r
        assert all(0 <= r[f"{m} {k}"] < math.inf for m in ("osn", "sgbm") for k in ("photo", "EPE", "bad-1 %")), r
    for r in table["rows"]:        # KITTI's D1 on its "objects" alone, and of the net played once more, not learning
        objects = [r[f"{m} D1 objects %"] for m in ("osn", "sgbm")] + [r["osn D1 frozen %"]]
        assert all(0 <= v <= 100 for v in objects) if r["kind"] == "kitti raw" else objects == [None] * 3, r
    assert [r["seed"] for r in table["rows"]] == [0, 1] * (len(table["rows"]) // 2)     # each scene at two seeds
    assert sorted(p.stem for p in (tmp_path / "maps").glob("*.png")) == sorted(f"{r['scene']}_seed{r['seed']}"
                                                                            for r in table["rows"])
    against = result["tables"]["versus_sgbm"]["rows"]           # per scene: the seeds' mean against SGBM
    for v in against[:-1]:
        group = [r for r in table["rows"] if r["scene"] == v["scene"]]
        mine = [r[f"osn {v['measure']}"] for r in group]
        assert v["seeds"] == 2 and v["osn"] == pytest.approx(sum(mine) / 2)
        assert v["gap"] == pytest.approx(v["osn"] - group[0][f"sgbm {v['measure']}"])
        assert v["osn ahead"] == (v["gap"] < 0)
    assert against[-1]["scene"] == "all" and against[-1]["osn ahead"].endswith(f"of {len(against) - 1}")
    frames = [f for f in result["kitti_frames"]["rows"] if f["seed"] == 0]
    assert [(f["pass"], f["frame"][-2:]) for f in frames] == [(1, "00"), (1, "01"), (2, "01"), (2, "00")][:len(frames)]
    passes = [p for p in result["tables"]["kitti_passes"]["rows"] if p["seed"] == 0]  # each pass's means
    assert [(p["pass"], p["frames"]) for p in passes] == [(1, 2), (2, 2)][:len(frames) // 2]
    for p in passes:
        d1 = [f["osn D1 %"] for f in frames if f["pass"] == p["pass"]]
        assert p["osn D1 %"] == pytest.approx(sum(d1) / 2) and p["osn D1 % sd"] == pytest.approx(abs(d1[0] - d1[1]) / 2)
    # the record split by seed into two runs' files and merged again: the same tables; a different run is refused
    halves = [tmp_path / "seed0.json", tmp_path / "seed1.json"]
    for seed, half in enumerate(halves):
        part = json.loads(out.read_text())
        for rows in (part["tables"]["real_scenes"]["rows"], part["kitti_frames"]["rows"]):
            rows[:] = [r for r in rows if r["seed"] == seed]
        part["protocol"]["scenes"] = ["tsukuba,kitti", "kitti,dmb"][seed]     # filters that overlap: named once
        half.write_text(json.dumps(part))
    run("real_scenes.py", "--merge", *map(str, halves), "--json", str(tmp_path / "merged.json"))
    merged = json.loads((tmp_path / "merged.json").read_text())
    assert merged["tables"]["versus_sgbm"] == result["tables"]["versus_sgbm"]
    def passes_of(r):
        return sorted(r["tables"]["kitti_passes"]["rows"], key=lambda p: (p["scene"], p["seed"], p["pass"]))
    assert passes_of(merged) == passes_of(result) and merged["protocol"]["seeds"] == 2
    assert merged["protocol"]["scenes"] == "tsukuba,kitti,dmb" and "matching tsukuba,kitti,dmb:" in merged["title"]
    if shared_data.resolve() == (BENCHMARKS.parent.parent / "shared" / "data").resolve():   # the default folder:
        legacy = json.loads(halves[0].read_text())          # a file from before the protocol named it merges
        del legacy["protocol"]["data"]
        halves[0].write_text(json.dumps(legacy))
        run("real_scenes.py", "--merge", *map(str, halves), "--json", str(tmp_path / "merged.json"))
        assert json.loads((tmp_path / "merged.json").read_text())["tables"] == merged["tables"]
    other = json.loads(halves[1].read_text())
    other["config"]["fields"]["height"] = 64
    halves[1].write_text(json.dumps(other))
    refused = subprocess.run([sys.executable, str(BENCHMARKS / "real_scenes.py"), "--merge", *map(str, halves)],
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        f"real_scenes.py: error: --merge {halves[1]}: another configuration than {halves[0]}"]


def test_real_scenes_map_scores_other_map_fields_from_one_learning_as_a_run_at_them(shared_data, tmp_path):
    """--map: the map at other values of the map's fields, made again from the raw outputs of the same learning,
    scores what a run at those values scores (the map's steps leave the learning alone): the rows of a Middlebury
    pair and of the KITTI frames (the last pass, its objects and the frozen replay), and the last pass's frames."""
    if not (shared_data / "middlebury").is_dir() or not (shared_data / "kitti_raw").is_dir():
        pytest.skip(f"needs {shared_data}/middlebury and kitti_raw")
    common = ["--data", str(shared_data), "--height", "32", "--frames", "10", "--kitti-frames", "2", "--passes",
              "2", "--scenes", "tsukuba,kitti", "--threads", "1"]
    run("real_scenes.py", *common, "--map", "subpixel=0,median=none", "--json", str(tmp_path / "a.json"))
    run("real_scenes.py", *common, "--set", "subpixel=0", "--set", "median=none", "--json", str(tmp_path / "b.json"))
    base, remapped, direct = (json.loads((tmp_path / f"{name}.json").read_text())
                              for name in ("a", "a+subpixel=0,median=none", "b"))
    assert remapped["config"] == direct["config"] and base["config"]["set"] == {}

    def scores(record):                     # all but the seconds: the map's steps take their own time
        return [{k: v for k, v in r.items() if k != "osn s/frame"} for r in record["tables"]["real_scenes"]["rows"]]

    assert scores(remapped) == scores(direct) != scores(base)
    assert [r["kind"] for r in remapped["tables"]["real_scenes"]["rows"]] == ["kitti raw", "middlebury"]
    last_pass = [f for f in direct["kitti_frames"]["rows"] if f["pass"] == 2]
    assert remapped["kitti_frames"]["rows"] == last_pass and len(last_pass) == 2
    for spec, message in (("lr=0.1", "expected field=value with a field of " + ", ".join(MAP_FIELDS)),
                          ("subpixel=abc", "subpixel takes float values")):
        refused = subprocess.run([sys.executable, str(BENCHMARKS / "real_scenes.py"), *common, "--map", spec],
                                 capture_output=True, text=True, timeout=60)
        assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
            f"real_scenes.py: error: --map {spec!r}: {message}"]


def test_off_row_finds_what_stands_off_its_rows_median():
    sys.path.insert(0, str(BENCHMARKS))
    from real_scenes import off_row

    rows = np.arange(6, dtype=np.float32)[:, None] * np.ones((6, 10), np.float32)    # a ramp: one disparity a row
    disp, valid = rows.copy(), np.ones_like(rows, bool)
    disp[1:4, 2:4] += 5                                                              # a post 5 px nearer
    disp[4, 6] += 3                                                                  # 3 px: not over the gap
    valid[0, :7] = False                                                             # unknown: never an object
    disp[0, :7] = np.nan
    expected = np.zeros_like(valid)
    expected[1:4, 2:4] = True
    assert (off_row(disp, valid) == expected).all()
    assert not off_row(disp, valid, gap=6).any()


def test_real_scenes_compare_pairs_two_configurations_by_scene_and_seed(tmp_path):
    def record(guide, scores):              # a record as real_scenes writes it: rows of (scene, seed, osn bad-1)
        rows = [{"scene": scene, "kind": "middlebury", "seed": seed, "osn bad-1 %": v, "sgbm bad-1 %": 10.0}
                for (scene, seed), v in scores.items()]
        return {"title": "t", "command": "c", "machine": {"cpu": "x", "date": "d"}, "kitti_frames": {"rows": []},
                "config": {"preset": "cpu", "set": {}, "fields": {"seed": 0, "upsample_guide": guide}},
                "protocol": {"data": "d", "frames": 300, "height": 256, "scenes": "", "seeds": 2, "seconds": 1},
                "tables": {"real_scenes": {"rows": rows}}}
    base = {("A", 0): 12.0, ("A", 1): 8.0, ("B", 0): 9.0, ("B", 1): 9.5, ("C", 0): 5.0}      # C: only in base
    other = {("A", 0): 11.0, ("A", 1): 7.0, ("B", 0): 9.0, ("B", 1): 10.5, ("D", 0): 1.0}     # D: only in other
    paths = [tmp_path / "base.json", tmp_path / "other.json"]
    records = [record(20.0, base), record(40.0, other)]
    records[1]["config"]["fields"]["coarse_loss"] = 0.5    # a field the base's record predates is named too
    for path, rec in zip(paths, records):
        path.write_text(json.dumps(rec))
    run("real_scenes.py", "--compare", *map(str, paths), "--json", str(tmp_path / "c.json"))
    result = json.loads((tmp_path / "c.json").read_text())
    assert result["config"]["differ"] == {"upsample_guide": [20.0, 40.0], "coarse_loss": [None, 0.5]}
    assert "upsample_guide 20.0 -> 40.0, coarse_loss None -> 0.5" in result["title"]
    *paired, total = result["tables"]["paired"]["rows"]
    assert [(r["scene"], r["seed"], r["change"]) for r in paired] == [("A", 0, -1), ("A", 1, -1), ("B", 0, 0),
                                                                       ("B", 1, 1)]
    # better on 2, worse on 1, a tie left out: P(a split as uneven of 3) = 2 * (1 + 3) / 8 = 1
    assert total["measure"] == "other better on 2 of 4, worse on 1; sign test p = 1"
    assert total["change"] == "mean -0.25, median -0.5"
    *scenes, every = result["tables"]["per_scene"]["rows"]
    assert [(r["scene"], r["base"], r["other"], r["base ahead"], r["other ahead"]) for r in scenes] == [
        ("A", 10.0, 9.0, False, True), ("B", 9.25, 9.75, True, True)]
    assert (every["base ahead"], every["other ahead"], every["other gap"]) == ("1 of 2", "2 of 2", -0.625)
    other = record(40.0, other)
    other["protocol"]["frames"] = 100
    paths[1].write_text(json.dumps(other))
    refused = subprocess.run([sys.executable, str(BENCHMARKS / "real_scenes.py"), "--compare", *map(str, paths)],
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        f"real_scenes.py: error: --compare {paths[1]}: another protocol than {paths[0]}"]


def test_long_run_prints_memory_and_speed_at_the_start_and_the_end(tmp_path):
    out = tmp_path / "long_run.json"
    proc = run("long_run.py", "--frames", "4", "--height", "32", "--width", "64", "--threads", "1",
               "--checkpoint-every", "2", "--json", str(out))
    [rows] = tables(proc.stdout)
    assert [r["frames"] for r in rows] == ["1-1", "2-2", "3-3", "4-4"]
    assert all(number(r["RSS (MiB)"]) > 10 and number(r["s/frame"]) > 0 for r in rows), rows
    assert proc.stdout.strip().splitlines()[-1].startswith("start (frames 1-1): ")
    result = json.loads(out.read_text())
    assert len(result["rss_mib"]) == len(result["seconds"]) == 4 and result["threads"] == 1
    assert result["machine"]["cpu kernels"] == torch.backends.cpu.get_cpu_capability()
    table = result["tables"]["windows"]
    assert result["start"] == table["rows"][0] and result["end"] == table["rows"][-1] and result["title"]
    assert all(math.isfinite(v) and v > 0 for v in result["rss_mib"] + result["seconds"])
