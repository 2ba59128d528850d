"""`osn report`: a notebook run with tiny parameters and another that stops (missing data), the report built from
what they recorded. Its tables must be their metrics.json "tables" cell by cell, its figures copied and linked, its
header must name the commit and the parameters, the failed notebook marked with its error while the others are
reported; `--from` must rebuild the same bytes; speed files of the generic shape get a section each.
"""
import json
import math
import re
import shutil
import subprocess
import sys

import pytest

from osn import report

pytest.importorskip("papermill")

RAN = ["random_dot"]
FAILED = "sceneflow"
TINY = ["--frames", "2", "--height", "32", "--width", "64", "-p", "methods", "sgbm"]   # the report renders what
# the notebooks record, whichever methods ran: StereoSGBM alone is the quickest run


def build(*argv: str) -> int:
    return report.main(report.parser().parse_args([*argv, "--quiet"]))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One run of the three notebooks (two at once): its exit status, output folder and report."""
    base = tmp_path_factory.mktemp("report")
    code = build("--notebooks", ",".join([*RAN, FAILED]), *TINY, "-p", f"{FAILED}.data", str(base / "nowhere"),
                 "--jobs", "2", "--out", str(base / "out"), "--to", str(base / "docs" / "results.md"))
    return code, base / "out", base / "docs" / "results.md"


def section(text: str, name: str) -> str:
    """The part of the report under notebook `name`'s heading."""
    [part] = [p for p in text.split("\n## ") if f"Notebook `{name}`;" in p]
    return part


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip()[1:-1].split(" | ")]


def header_rows(text: str) -> dict[str, list[str]]:
    """The report header's table rows (its facts and its table of notebooks), each under its first cell."""
    return {row[0]: row for row in map(cells, text.split("\n## ")[0].splitlines())}


def tables(text: str) -> dict[str, list[list[str]]]:
    """Each Markdown table of text under its label (**name** or <summary>name (N rows)</summary>), as rows of cells,
    the header first."""
    found, label = {}, None
    for line in text.splitlines():
        if m := re.fullmatch(r"\*\*(.+)\*\*|<details><summary>(.+) \(\d+ rows\)</summary>", line):
            label = m.group(1) or m.group(2)
        elif line.startswith("|") and label is not None and not line.startswith("|---"):
            found.setdefault(label, []).append(cells(line))
    return found


def check_cell(cell: str, value):
    """cell is value as the report writes it: a number to 4 significant digits, None empty, the rest as text."""
    if isinstance(value, float) and math.isfinite(value):
        digits = re.sub(r"e.*|\D", "", cell).lstrip("0")
        assert float(cell) == pytest.approx(value, rel=5e-4, abs=1e-12) and len(digits) <= 4, (cell, value)
    else:
        assert cell == ("" if value is None or isinstance(value, float) else str(value)), (cell, value)


def check_tables(rendered: dict, recorded: dict):
    assert recorded and set(rendered) == set(recorded)
    for name, t in recorded.items():
        header, *rows = rendered[name]
        assert header == t["columns"] and len(rows) == len(t["rows"]), name
        for line, row in zip(rows, t["rows"]):
            for cell, column in zip(line, t["columns"], strict=True):
                check_cell(cell, row.get(column))


def test_the_failed_notebook_is_marked_and_the_others_reported(run):
    code, out, to = run
    text = to.read_text()
    assert code == 1
    failed = section(text, FAILED)
    assert re.search(r"\*\*Failed\*\*: `\w+: .*nowhere: not found; get it with: python data_scripts/", failed)
    assert re.search(rf"^\| {FAILED} \| \*\*failed\*\* \|", text, flags=re.M)
    for name in RAN:
        assert "Failed" not in section(text, name) and re.search(rf"^\| {name} \| ok \|", text, flags=re.M)


def test_every_table_is_its_metrics_json_cell_by_cell(run):
    _, out, to = run
    for name in RAN:
        metrics = json.loads((out / name / "metrics.json").read_text())
        part = section(to.read_text(), name)
        check_tables(tables(part), metrics["tables"])
        if metrics.get("protocol"):
            assert metrics["protocol"] in part


def test_figures_are_copied_beside_the_report_and_linked(run):
    _, out, to = run
    for name in RAN:
        figures = json.loads((out / name / "metrics.json").read_text())["figures"]
        assert figures
        for figure in figures:
            assert (to.parent / "figures" / name / figure).read_bytes() == (out / name / figure).read_bytes()
            assert f"![{figure}](figures/{name}/{figure})" in section(to.read_text(), name)
    assert not (to.parent / "figures" / FAILED).exists()


def test_the_figures_of_a_run_on_outside_data_are_not_copied(run, tmp_path):
    """A run given `data` draws its figures from a dataset the project does not publish: the report names them and
    leaves them in the output folder, and the figures of another report beside it stay."""
    _, out, _ = run
    [name] = RAN
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    nb = json.loads((folder / f"{name}.ipynb").read_text())
    nb["metadata"]["papermill"]["parameters"]["data"] = "/elsewhere/kitti"
    (folder / f"{name}.ipynb").write_text(json.dumps(nb))
    kept = tmp_path / "docs" / "figures" / name / "kept.png"
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"another report's figure")
    assert build("--from", str(folder), "--to", str(tmp_path / "docs" / "real.md")) == 1   # sceneflow failed
    text = section((tmp_path / "docs" / "real.md").read_text(), name)
    figures = json.loads((folder / name / "metrics.json").read_text())["figures"]
    assert figures and all(f"*{f}: in `{folder / name}`, not copied here" in text for f in figures)
    assert "![" not in text and sorted(p.name for p in kept.parent.iterdir()) == ["kept.png"]


def test_the_header_names_the_commit_the_command_and_the_parameters(run):
    _, out, to = run
    text = to.read_text()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=report.ROOT, capture_output=True,
                            text=True, check=True).stdout.strip()
    head = text.split("\n## ")[0]
    assert text.startswith("<!-- Generated by osn report") and "do not edit it by hand" in head
    assert f"| commit | `{commit}`" in head and "| preset | cpu |" in head and "| device | cpu |" in head
    assert f"`osn report --preset cpu --notebooks {','.join([*RAN, FAILED])} --frames 2" in head
    rows = header_rows(text)
    for name in RAN:
        assert all(f"`{p}`" in rows[name][-1] for p in ("frames=2", "height=32", "width=64", "preset='cpu'", "methods='sgbm'"))
        assert float(rows[name][2]) > 0                                          # papermill's wall time
    assert f"`data='{out.parent / 'nowhere'}'`" in rows[FAILED][-1]


def test_a_report_of_runs_at_two_commits_names_both_in_its_header(run, tmp_path):
    """A folder whose notebooks ran at different commits (a partial rerun into it) is not headed by the last run's
    commit alone."""
    _, out, _ = run
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    record = json.loads((folder / "report.json").read_text())
    record["notebooks"][FAILED] |= {"commit": "0000000", "dirty": False}
    (folder / "report.json").write_text(json.dumps(record))
    build("--from", str(folder), "--to", str(tmp_path / "results.md"))
    rows = header_rows((tmp_path / "results.md").read_text())
    assert rows["commit"][1] == f"{report.commit_of(record['notebooks'][RAN[0]])}, `0000000`"


def test_from_rebuilds_the_same_bytes(run, tmp_path):
    _, out, to = run
    again = tmp_path / "a" / "results.md"
    texts = []
    for _ in range(2):
        assert build("--from", str(out), "--to", str(again)) == 1                # the failed notebook is still there
        texts.append(again.read_text())
    assert texts[0] == texts[1]
    assert texts[0].replace(f" --to {again}", "") == to.read_text().replace(f" --to {to}", "")   # but the target
    assert f"`osn report --from {out} --notebooks " in texts[0] and f" --to {again}`" in texts[0]    # named to rebuild
    for name in RAN:
        assert sorted(p.name for p in (again.parent / "figures" / name).iterdir()) == sorted(
            p.name for p in (to.parent / "figures" / name).iterdir())


def test_from_runs_nothing_and_says_so(run, capsys):
    _, out, _ = run
    assert build("--from", str(out), "-p", "frames", "2") == 2
    assert capsys.readouterr().err.strip() == "osn report: error: --from runs nothing: drop -p"


def test_speed_files_of_the_generic_shape_get_a_section_each(run, tmp_path):
    _, out, _ = run
    step = tmp_path / "step.json"
    report.write_speed(step, title="one step", command="python benchmarks/online_step.py --smallest",
                       machine={"torch": "2.x", "float32 matmul GFLOP/s": 63.51234},
                       tables={"modes": (["mode", "s/frame"], [{"mode": "full", "s/frame": 0.123456}])})
    long_run = tmp_path / "long.json"   # by hand: another benchmark's file, a key the report skips, a long table
    rows = [{"frame": i, "epe": 1 / (i + 1)} for i in range(report.FOLD)] + [{"frame": report.FOLD}]
    long_run.write_text(json.dumps({"title": "long run", "machine": {"device": "cpu"}, "config": {"frames": 3},
                                    "tables": {"drift": {"columns": ["frame", "epe"], "rows": rows}}}))
    to = tmp_path / "results.md"
    assert build("--from", str(out), "--to", str(to), "--speed", str(step), "--speed", str(long_run)) == 1
    speed = to.read_text().split("\n## Speed\n")[1]
    assert speed.index("### one step") < speed.index("### long run")
    assert "`python benchmarks/online_step.py --smallest`" in speed and "| float32 matmul GFLOP/s | 63.51 |" in speed
    check_tables(tables(speed.split("### long run")[0]), json.loads(step.read_text())["tables"])
    check_tables(tables(speed.split("### long run")[1]), json.loads(long_run.read_text())["tables"])
    assert f"<details><summary>drift ({report.FOLD + 1} rows)</summary>" in speed
    (tmp_path / "bad.json").write_text("{}")
    assert build("--from", str(out), "--to", str(to), "--speed", str(tmp_path / "bad.json")) == 2


def test_the_paper_tiers_junit_xml_in_the_folder_gets_a_row_per_test(run, tmp_path):
    _, out, to = run
    assert "pytest -m paper" not in to.read_text()
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    (folder / report.TESTS).write_text(
        '<testsuites><testsuite name="pytest" tests="3" timestamp="2026-12-18T05:10:11.123456+00:00">'
        '<testcase classname="tests.test_notebooks" name="test_paper_prime_converges" time="0.1"/>'
        '<testcase classname="tests.test_notebooks" name="test_paper_random_dot_osn_beats_sgbm" time="0.1">'
        '<failure message="AssertionError: 46.25 &gt; 14.8&#10;assert False">traceback</failure></testcase>'
        '<testcase classname="tests.test_notebooks" name="test_paper_sceneflow" time="0">'
        '<skipped message="../shared/data is absent" type="pytest.skip"/></testcase>'
        '</testsuite></testsuites>')
    again = tmp_path / "results.md"
    assert build("--from", str(folder), "--to", str(again)) == 1
    section = again.read_text().split("\n## `pytest -m paper` on these runs\n")[1]
    assert "`, run at 2026-12-18T05:10:11.123456+00:00 (" in section.splitlines()[1]     # pytest's own time stamp
    assert tables("**t**\n" + section)["t"] == [
        ["test", "outcome", "message"], ["`test_paper_prime_converges`", "passed", ""],
        ["`test_paper_random_dot_osn_beats_sgbm`", "**failed**", "`AssertionError: 46.25 > 14.8`"],
        ["`test_paper_sceneflow`", "skipped", "`../shared/data is absent`"]]
    (folder / report.TESTS).write_text("<testsuites>")
    assert build("--from", str(folder), "--to", str(again)) == 2


def test_without_papermill_it_names_the_extra_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "papermill", None)                         # import papermill: ImportError
    assert build("--notebooks", "prime", "--out", str(tmp_path / "out"), "--to", str(tmp_path / "r.md")) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert "papermill is not installed" in line and ".[notebooks]" in line
    assert not (tmp_path / "out").exists()


def test_run_speed_writes_into_the_folder_and_from_reports_it(run, tmp_path, monkeypatch):
    """--run-speed's benchmark (a stand-in that writes one row) lands in DIR/speed/, which --from then reports."""
    _, out, _ = run
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    stand_in = tmp_path / "bench.py"
    stand_in.write_text("import json, sys\nopen(sys.argv[sys.argv.index('--json') + 1], 'w').write(json.dumps("
                        "{'title': 'stand-in', 'tables': {'t': {'columns': ['device'], "
                        "'rows': [{'device': sys.argv[sys.argv.index('--device') + 1]}]}}}))\n")
    monkeypatch.setattr(report, "BENCHMARK", stand_in)
    assert report.run_speed(folder, device="cpu")
    assert build("--from", str(folder), "--to", str(tmp_path / "results.md")) == 1
    assert "## Speed\n\n### stand-in\n\n**t**\n\n| device |\n|---|\n| cpu |\n" in (tmp_path / "results.md").read_text()


def test_osn_report_is_a_subcommand_of_osn(tmp_path, capsys):
    from osn import cli

    assert cli.main(["report", "--from", str(tmp_path / "none"), "--to", str(tmp_path / "r.md")]) == 2
    assert capsys.readouterr().err == f"osn report: error: {tmp_path / 'none'}: no such folder\n"


def test_a_folder_filled_by_two_runs_reports_both(run, tmp_path):
    """A second `osn report` into the same folder (here: the failed notebook again, now with its built-in data)
    adds its notebook to the report and keeps the first run's record of the others."""
    _, out, _ = run
    folder, to = tmp_path / "out", tmp_path / "results.md"
    shutil.copytree(out, folder)
    assert build("--notebooks", FAILED, *TINY, "--out", str(folder), "--to", str(to)) == 0
    record = json.loads((folder / "report.json").read_text())["notebooks"]
    assert set(record) == {*RAN, FAILED} and record[FAILED]["error"] is None
    assert all(",".join([*RAN, FAILED]) in record[name]["command"] for name in RAN)          # the first run's
    assert "--notebooks sceneflow " in record[FAILED]["command"]
    text = to.read_text()
    assert "**Failed**" not in text and all(f"Notebook `{name}`;" in text for name in [*RAN, FAILED])


def test_each_notebooks_kernel_runs_torch_at_the_threads_it_is_given(tmp_path, monkeypatch):
    """--jobs N on C cores gives each notebook's kernel C // N of torch's threads (else N kernels each take all C
    and contend): execute passes them on to the kernel."""
    import nbformat
    notebook = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_code_cell('out_dir = ""', metadata={"tags": ["parameters"]}),
        nbformat.v4.new_code_cell("import pathlib, torch\n"
                                  "pathlib.Path(out_dir).mkdir()\n"
                                  "(pathlib.Path(out_dir) / 'threads').write_text(str(torch.get_num_threads()))")],
        metadata={"kernelspec": {"name": "python3", "language": "python", "display_name": "Python 3"}})
    nbformat.write(notebook, tmp_path / "threads.ipynb")
    monkeypatch.setattr(report, "NOTEBOOKS", tmp_path)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)            # restored after the test: execute sets it
    for threads in (1, 2):
        (tmp_path / f"run{threads}").mkdir()
        assert report.execute("threads", tmp_path / f"run{threads}", {}, threads=threads, bar=None) is None
        assert (tmp_path / f"run{threads}" / "threads" / "threads").read_text() == str(threads)
