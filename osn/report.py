"""`osn report`: one command reproduces the results. It runs the notebooks (one per experiment of §5) through
papermill at a preset, each into its own folder, and writes a Markdown report (docs/results.md) made only from what
they recorded: each notebook's metrics.json ("tables", "figures", "protocol", "device") and PNGs, and the executed
copies' papermill metadata (parameters, wall time, the error of one that failed); plus, when given, speed
benchmarks' JSON files (write_speed's shape). `--from DIR` rebuilds the report from an earlier run's folder without
running anything; the same folder gives the same bytes.

The output folder (--out, default out/report): <notebook>/ (each notebook's out_dir), <notebook>.ipynb (its executed
copy), report.json (the run's command, commit, date and machine), speed/*.json (--run-speed's benchmark) and,
where it is added, paper_tests.xml (`OSN_RUNS=DIR python -m pytest -m paper --junitxml DIR/paper_tests.xml`: the
slow tier's bars checked on the folder's runs), which gets a section.

    osn report --preset cpu --jobs 2                  # every notebook into out/report, then docs/results.md
    osn report --notebooks prime,random_dot --frames 4 -p height 32 -p width 64 -p random_dot.methods osn
    osn report --from out/report --speed speed.json   # the report again, with a speed section
"""
from __future__ import annotations

import argparse
import ast
import concurrent.futures
import dataclasses
import datetime
import json
import math
import multiprocessing
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import torch

from .config import PRESETS
from .errors import UsageError
from .record import markdown, plain, table_record

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
BENCHMARK = ROOT / "benchmarks" / "online_step.py"
RECORD = "report.json"   # in the output folder: the run's command, commit, date and machine, and its notebooks
SPEED = "speed"          # in the output folder: the speed files --run-speed wrote, part of the folder's report
TESTS = "paper_tests.xml"  # in the output folder: the JUnit XML of `pytest -m paper` on its runs (OSN_RUNS=DIR)
OUTCOMES = {"failure": "**failed**", "error": "**error**", "skipped": "skipped"}   # a JUnit test case's child tag
SHORTCUTS = {"frames": int, "height": int, "width": int, "seed": int, "device": str}   # --NAME V: -p NAME V
FOLD = 20                # a table with more rows than this is folded (<details>)
REPORT = "docs/results.md"  # the report that --to writes by default


def one_line(text) -> str:
    return " ".join(str(text).split())


# --- the command line ----------------------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    run = p.add_argument_group("run the notebooks (papermill, cwd notebooks/)")
    run.add_argument("--preset", choices=sorted(PRESETS), help="every notebook's preset parameter (cpu)")
    run.add_argument("--notebooks", metavar="NAMES", help="comma-separated names in notebooks/ (default: all)")
    run.add_argument("-p", "--parameter", nargs=2, action="append", default=[], dest="parameters",
                     metavar=("NAME", "VALUE"), help="a parameter of every notebook, or NOTEBOOK.NAME of one; VALUE "
                     "a Python literal (4, None, 0.5), else a string; relative paths are relative to notebooks/")
    for name, kind in SHORTCUTS.items():
        run.add_argument(f"--{name}", type=kind, metavar=kind.__name__.upper(), help=f"-p {name} VALUE")
    run.add_argument("--jobs", type=int, default=1, metavar="N",
                     help="notebooks at once, each in a process (1) with the CPU's cores shared among them (torch's "
                     "threads; OMP_NUM_THREADS, where set, instead); with N > 1 none may read another's outputs "
                     "(such as a checkpoint that the prime notebook writes)")
    run.add_argument("--out", default="out/report", metavar="DIR",
                     help="output folder: DIR/<notebook>/ (its out_dir), DIR/<notebook>.ipynb (out/report)")
    run.add_argument("--run-speed", action="store_true",
                     help="also run benchmarks/online_step.py --smallest on the preset's device into DIR/speed/")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    build = p.add_argument_group("build the report")
    build.add_argument("--from", dest="source", metavar="DIR", help="build from this earlier --out; run nothing")
    build.add_argument("--to", default=REPORT, metavar="FILE",
                       help="the report (docs/results.md); its figures go to figures/<notebook>/ beside it")
    build.add_argument("--speed", action="append", default=[], metavar="FILE",
                       help="a speed benchmark's --json file, for the speed section (repeatable)")


def register(subparsers) -> argparse.ArgumentParser:
    """The `report` subcommand of `osn`."""
    p = subparsers.add_parser("report", help="run the notebooks and write the results report", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return p


def parser() -> argparse.ArgumentParser:
    """`python -m osn.report`: the same arguments as `osn report`."""
    p = argparse.ArgumentParser(prog="osn report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return p


def main(args: argparse.Namespace) -> int:
    """0: the report is written and every notebook in it ran; 1: written, with failed notebooks (or a failed speed
    run); 2: nothing written (bad command line or input, papermill missing)."""
    try:
        if args.source and (given := run_flags(args)):
            raise UsageError(f"--from runs nothing: drop {', '.join(given)}")
        folder = Path(args.source or args.out)
        ran = True if args.source else run(args, folder)          # False: a notebook or the speed run failed
        names = args.notebooks.split(",") if args.notebooks and args.source else None
        _, failed = build(folder, to=Path(args.to), speed=[Path(s) for s in args.speed], names=names)
    except UsageError as e:
        print(f"osn report: error: {one_line(e)}", file=sys.stderr)
        return 2
    print(f"osn report: wrote {args.to}" + (f" ({len(failed)} failed: {', '.join(failed)})" if failed else ""))
    return 0 if ran and not failed else 1


def run_flags(args) -> list[str]:
    """The flags given that only a run uses."""
    given = [k for k in ("preset", "run_speed", *SHORTCUTS) if getattr(args, k) not in (None, False)]
    return ["-p"] * bool(args.parameters) + [f"--{k.replace('_', '-')}" for k in given]


# --- running ---------------------------------------------------------------------------------------------------------

def notebooks() -> dict[str, Path]:
    """notebooks/*.ipynb by name, in the paper's order."""
    found = {p.stem: p for p in paper_order(NOTEBOOKS.glob("*.ipynb"))}
    if not found:
        raise UsageError(f"{NOTEBOOKS}: no notebooks (osn report runs from a source checkout)")
    return found


def paper_order(paths) -> list[Path]:
    """Notebooks by the § in their titles (those without one last), then by name."""
    def section(path):
        found = re.search(r"§(\d+(?:\.\d+)*)", title(read_json(path) or {}, ""))
        return tuple(int(n) for n in found.group(1).split(".")) if found else (math.inf,)

    return sorted(paths, key=lambda p: (section(p), p.stem))


def literal(text: str):
    """A -p value: a Python literal (4, 0.5, None, True, 'x'), else the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def notebook_parameters(args, names: list[str]) -> dict[str, dict]:
    """Each notebook's parameters: the preset < the shortcuts < -p NAME < -p NOTEBOOK.NAME."""
    common = {"preset": args.preset or "cpu",
              **{k: getattr(args, k) for k in SHORTCUTS if getattr(args, k) is not None}}
    own = {name: {} for name in names}
    for key, text in args.parameters:
        notebook, _, name = key.rpartition(".")
        if not name.isidentifier():
            raise UsageError(f"-p {key}: not a parameter name (NAME or NOTEBOOK.NAME)")
        if name == "out_dir":
            raise UsageError("-p out_dir: each notebook writes to --out/<notebook>; pass --out")
        if notebook and notebook not in own:
            raise UsageError(f"-p {key}: {notebook} is not among the notebooks run ({', '.join(names)})")
        (own[notebook] if notebook else common)[name] = literal(text)
    return {name: {**common, **own[name]} for name in names}


def command_line(args) -> str:
    """The `osn report` command of this run, as the report names it (what it ran, not how fast)."""
    words = ["osn", "report", "--preset", args.preset or "cpu"]
    if args.notebooks:
        words += ["--notebooks", args.notebooks]
    words += [w for k in SHORTCUTS if getattr(args, k) is not None for w in (f"--{k}", str(getattr(args, k)))]
    words += [w for name, value in args.parameters for w in ("-p", name, value)]
    return shlex.join([*words, "--out", args.out, *(["--run-speed"] if args.run_speed else [])])


def run(args, folder: Path) -> bool:
    """Run the notebooks (and the speed benchmark) into folder with its record; whether every one succeeded."""
    try:
        import papermill  # noqa: F401
    except ImportError:
        raise UsageError("papermill is not installed: pip install -e '.[notebooks]' (or '.[dev]')") from None
    available = notebooks()
    names = list(dict.fromkeys(args.notebooks.split(","))) if args.notebooks else list(available)
    if unknown := [n for n in names if n not in available]:
        raise UsageError(f"--notebooks: no {', '.join(unknown)} in notebooks/ ({', '.join(available)})")
    if args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: at least 1")
    parameters = notebook_parameters(args, names)
    folder = folder.resolve()                                  # the notebooks run in notebooks/
    folder.mkdir(parents=True, exist_ok=True)
    threads = int(os.environ.get("OMP_NUM_THREADS") or max(1, (os.cpu_count() or 1) // args.jobs))
    record = {"command": command_line(args), **provenance(), "preset": args.preset or "cpu",
              "threads per notebook": threads}
    errors = execute_all(names, folder, parameters, jobs=args.jobs, threads=threads, quiet=args.quiet)
    runs = {name: {"error": errors[name], **{k: record[k] for k in ("command", "commit", "dirty", "date")}}
            for name in names}
    earlier = (read_json(folder / RECORD) or {}).get("notebooks", {}) if (folder / RECORD).is_file() else {}
    record["notebooks"] = {**earlier, **runs}        # a folder filled by several runs keeps each one's record
    (folder / RECORD).write_text(json.dumps(record, indent=2) + "\n")
    speed_ok = not args.run_speed or run_speed(folder, device=args.device or PRESETS[record["preset"]].device)
    return speed_ok and not any(errors.values())


def execute_all(names: list[str], folder: Path, parameters: dict, *, jobs: int, threads: int, quiet: bool) -> dict:
    """Each notebook in a process of its own, `jobs` at once, its kernel's torch at `threads` threads (so many jobs
    on so few cores would otherwise each take them all, and contend); name -> None, or its error as one line."""
    errors = {}
    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=spawn) as pool:
        bars = {name: None if quiet else {"desc": name, "leave": True, **({"position": i} if jobs > 1 else {})}
                for i, name in enumerate(names)}
        futures = {pool.submit(execute, name, folder, parameters[name], threads=threads, bar=bars[name]): name
                   for name in names}
        for future in concurrent.futures.as_completed(futures):
            name = futures[future]
            try:
                errors[name] = future.result()
            except Exception as e:  # its process died (out of memory, a signal): reported, the others go on
                errors[name] = one_line(f"{type(e).__name__}: {e}")
            if errors[name]:
                print(f"osn report: {name} failed: {errors[name]}", file=sys.stderr)
    return {name: errors[name] for name in names}


def execute(name: str, folder: Path, parameters: dict, *, threads: int, bar: dict | None) -> str | None:
    """Run notebooks/<name>.ipynb into folder/<name>.ipynb with out_dir folder/<name>, as tests/test_notebooks.py
    does, its kernel's torch at `threads` threads; None, or its error as one line."""
    import papermill

    os.environ["MPLBACKEND"] = "agg"                           # the kernel inherits these: figures are only saved
    os.environ["OMP_NUM_THREADS"] = str(threads)
    for stale in (folder / name / "metrics.json", folder / f"{name}.ipynb"):   # write_metrics adds to what is there
        stale.unlink(missing_ok=True)
    try:
        papermill.execute_notebook(str(NOTEBOOKS / f"{name}.ipynb"), str(folder / f"{name}.ipynb"),
                                   parameters={**parameters, "out_dir": str(folder / name)}, kernel_name="python3",
                                   cwd=str(NOTEBOOKS), progress_bar=bar or False)
    except papermill.PapermillExecutionError as e:
        return one_line(f"{e.ename}: {e.evalue}")
    except Exception as e:  # the kernel did not start, the notebook did not parse, ...: reported, the others go on
        return one_line(f"{type(e).__name__}: {e}")
    return None


def run_speed(folder: Path, *, device: str) -> bool:
    """benchmarks/online_step.py at its smallest size into folder/speed/online_step.json; whether it ran."""
    path = folder / SPEED / "online_step.json"
    path.parent.mkdir(exist_ok=True)
    path.unlink(missing_ok=True)
    proc = subprocess.run([sys.executable, str(BENCHMARK), "--smallest", "--device", device, "--json", str(path)],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode:
        last = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
        print(f"osn report: the speed benchmark failed: {one_line(last)}", file=sys.stderr)
    return proc.returncode == 0


def provenance() -> dict:
    """The commit, whether the tree differed from it, the date and this machine: the report's header."""
    def git(*argv):
        try:
            return subprocess.run(["git", "--no-optional-locks", *argv], cwd=ROOT, capture_output=True, text=True,
                                  check=True, timeout=60).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    commit, status = git("rev-parse", "--short", "HEAD"), git("status", "--porcelain")
    return {"commit": commit, "dirty": bool(status) if commit and status is not None else None,
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"), "machine": machine()}


def machine() -> dict:
    """Where a run ran: the versions, the CPU and the instruction set torch's CPU kernels use (AVX2, AVX512, ...),
    and the GPU if any. Another machine's kernels may add floats in another order, and an online run, repeated, then
    takes another path: on one machine a seed gives the same run every time, on another it need not."""
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"torch": torch.__version__, "python": platform.python_version(), "platform": platform.platform(),
            "cpu": cpu_name(), "cpu kernels": torch.backends.cpu.get_cpu_capability(), **({"gpu": gpu} if gpu else {})}


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


# --- speed files -----------------------------------------------------------------------------------------------------

def write_speed(path, *, title: str, tables: dict, machine: dict | None = None, command: str | None = None,
                date: str | None = None) -> None:
    """A benchmark's results as the JSON that --speed reads: {"title", "command", "date", "machine": {name: value},
    "tables": {name: {"columns": [...], "rows": [{column: value}]}}} (the shape of metrics.json's "tables");
    `tables` maps a name to (columns, rows)."""
    record = {"title": title, "command": command, "date": date, "machine": machine or {},
              "tables": {name: table_record(rows, columns) for name, (columns, rows) in tables.items()}}
    Path(path).write_text(json.dumps(plain(record), indent=2) + "\n")


def read_speed(path: Path) -> dict:
    if not path.is_file():
        raise UsageError(f"{path}: no such speed file")
    speed = read_json(path)
    if not (isinstance(speed, dict) and isinstance(speed.get("title"), str) and isinstance(speed.get("tables"), dict)
            and all({"columns", "rows"} <= set(t) for t in speed["tables"].values())):
        raise UsageError(f"{path}: not a speed file ({{'title': str, 'tables': {{name: {{'columns', 'rows'}}}}, "
                          f"'machine': {{...}}}}; osn.report.write_speed)")
    return speed


# --- the report ------------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Result:
    """What one notebook's run left in the output folder."""
    name: str
    title: str
    parameters: dict        # the ones given (papermill's metadata), out_dir aside; the rest are the notebook's own
    seconds: float | None   # papermill's wall time
    metrics: dict
    error: str | None       # one line, or None where it ran and recorded its metrics

    @property
    def failed(self) -> bool:
        return self.error is not None


def read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        raise UsageError(f"{path}: unreadable ({one_line(e)})") from None


def title(nb: dict, default: str) -> str:
    """The notebook's first heading (its first Markdown line)."""
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "markdown":
            source = "".join(cell.get("source", "")).strip()
            if source.startswith("#"):
                return source.splitlines()[0].lstrip("#").strip()
    return default


def error_of(nb: dict) -> str | None:
    """The error that stopped an executed notebook (papermill marks it), as one line."""
    if not nb.get("metadata", {}).get("papermill", {}).get("exception"):
        return None
    outputs = (o for c in nb.get("cells", []) for o in c.get("outputs", []) if o.get("output_type") == "error")
    error = next(outputs, None)
    return one_line(f"{error['ename']}: {error['evalue']}") if error else "failed (see the executed notebook)"


def result(folder: Path, name: str, record: dict) -> Result:
    """name's outputs in folder; record: the run's word on it (an error papermill could not write into the
    executed notebook, such as a kernel that did not start)."""
    nb = read_json(folder / f"{name}.ipynb")
    metrics = read_json(folder / name / "metrics.json")
    error = (error_of(nb) if nb else None) or record.get("error")
    if error is None and (nb is None or metrics is None):
        error = "finished without writing metrics.json" if nb else "not run: no executed notebook"
    papermill = (nb or {}).get("metadata", {}).get("papermill", {})
    return Result(name=name, title=title(nb or read_json(NOTEBOOKS / f"{name}.ipynb") or {}, name),
                  parameters={k: v for k, v in papermill.get("parameters", {}).items() if k != "out_dir"},
                  seconds=papermill.get("duration"), metrics=metrics or {}, error=error)


def build(folder: Path, *, to: Path, speed=(), names=None) -> tuple[str, list[str]]:
    """The report of folder (an --out) with the speed files, written to `to` with its figures beside it; returns
    its text and the names of the notebooks that failed."""
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder")
    record = read_json(folder / RECORD) or {}
    order = [p.stem for p in paper_order({*folder.glob("*.ipynb"),
                                          *(folder / f"{n}.ipynb" for n in record.get("notebooks", {}))})]
    if names:
        order = [n for n in order if n in names]
    if not order:
        raise UsageError(f"{folder}: no executed notebooks (<notebook>.ipynb) to report")
    results = [result(folder, name, record.get("notebooks", {}).get(name, {})) for name in order]
    speeds = [read_speed(p) for p in [*sorted((folder / SPEED).glob("*.json")), *speed]]
    to.parent.mkdir(parents=True, exist_ok=True)
    parts = [header(folder, record, results, to)]
    parts += [notebook_section(r, folder, to.parent) for r in results]
    if speeds:
        parts.append("## Speed\n\n" + "\n".join(speed_section(s) for s in speeds))
    if (folder / TESTS).is_file():
        parts.append(tests_section(folder / TESTS))
    text = "\n".join(parts)
    to.write_text(text)
    return text, [r.name for r in results if r.failed]


def facts(values: dict) -> str:
    """Name-value pairs as a two-column table (numbers as osn.experiments.markdown writes them)."""
    return markdown([{"": k, "value": v} for k, v in values.items() if v is not None])


def code(text) -> str:
    return "`" + str(text).replace("`", "'") + "`"


def header(folder: Path, record: dict, results: list[Result], to: Path) -> str:
    command = record.get("command")
    by = {record.get("notebooks", {}).get(r.name, {}).get("command") for r in results}
    ran = (f"It ran the notebooks with {code(command)}" if command and by == {command} else
           f"It read the notebooks' outputs in {code(folder)}, made by the runs the table below names")
    presets = record.get("preset") or ", ".join(sorted({str(r.parameters.get("preset", "the notebook's default"))
                                                        for r in results}))
    devices = ", ".join(dict.fromkeys(str(r.metrics["device"]) for r in results if "device" in r.metrics)) or None
    rebuild = (f"osn report --from {folder} --notebooks {','.join(r.name for r in results)}"
               + ("" if Path(to) == Path(REPORT) else f" --to {to}"))
    ran_by = {r.name: record.get("notebooks", {}).get(r.name, {}) for r in results}
    runs = [{"notebook": r.name, "status": "**failed**" if r.failed else "ok", "wall time (s)": r.seconds,
             "device": r.metrics.get("device"), "commit": commit_of(ran_by[r.name]),
             "run": ran_by[r.name].get("date", "outside osn report"),
             "parameters given (the others: the notebook's defaults)":
                 ", ".join(code(f"{k}={v!r}") for k, v in r.parameters.items())} for r in results]
    return (f"<!-- Generated by osn report (osn/report.py); do not edit by hand: rerun it. -->\n"
            f"# Results\n\n"
            f"This file is generated by `osn report` (osn/report.py): do not edit it by hand. {ran}; "
            f"{code(rebuild)} builds it again from their outputs. Every number below is a "
            f"notebook's output (its metrics.json) or a speed benchmark's (its JSON).\n\n"
            + facts({"commit": ", ".join(dict.fromkeys(filter(None, (run["commit"] for run in runs))))
                               or commit_of(record) or code("unknown"),
                     "date": record.get("date"), "preset": presets, "device": devices,
                     "threads per notebook": record.get("threads per notebook"),
                     **(record.get("machine") or machine())})
            + "\n" + markdown(runs))


def commit_of(run: dict) -> str | None:
    """A notebook run's commit as the header shows it, marked where the tree differed from it."""
    return run.get("commit") and code(run["commit"]) + (" (with uncommitted changes)" if run.get("dirty") else "")


def tables(values: dict) -> str:
    """Each {"columns", "rows"} table under its name; a long one folded."""
    parts = []
    for name, t in values.items():
        text = markdown(t["rows"], t["columns"])
        if len(t["rows"]) > FOLD:
            parts.append(f"<details><summary>{name} ({len(t['rows'])} rows)</summary>\n\n{text}\n</details>\n")
        else:
            parts.append(f"**{name}**\n\n{text}")
    return "\n".join(parts)


def notebook_section(r: Result, folder: Path, docs: Path) -> str:
    """The notebook's heading, protocol, tables and figures (copied to docs/figures/<notebook>/), or its error. The
    figures of a run given `data` stay where it wrote them: they are drawn from datasets that the project does not
    publish (docs/ is committed)."""
    figures, own = docs / "figures" / r.name, not r.parameters.get("data")
    for stale in figures.glob("*.png") if own else ():
        stale.unlink()
    head = f"## {r.title}\n\nNotebook {code(r.name)}; executed copy {code(folder / f'{r.name}.ipynb')}.\n\n"
    if r.failed:
        return head + f"**Failed**: {code(r.error)}\n"
    parts = [head + (f"{r.metrics['protocol']}\n" if r.metrics.get("protocol") else "")]
    if r.metrics.get("tables"):
        parts.append(tables(r.metrics["tables"]))
    for name in r.metrics.get("figures", []):
        source = folder / r.name / name
        if not own:
            parts.append(f"*{name}: in {code(folder / r.name)}, not copied here: drawn from "
                         f"{code(r.parameters['data'])}*\n")
        elif source.is_file():
            figures.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, figures / name)
            parts.append(f"![{name}](figures/{r.name}/{name})\n")
        else:
            parts.append(f"*{name}: listed in metrics.json, not in {code(folder / r.name)}*\n")
    return "\n".join(parts)


def speed_section(speed: dict) -> str:
    made = ", ".join(v for v in (code(speed["command"]) if speed.get("command") else None, speed.get("date")) if v)
    return (f"### {speed['title']}\n\n" + (f"{made}\n\n" if made else "")
            + (facts(speed["machine"]) + "\n" if speed.get("machine") else "") + tables(speed["tables"]))


def tests_section(path: Path) -> str:
    """The slow tier's bars checked on this folder's runs: a row per test case of the JUnit XML, its outcome and
    the first line of its message."""
    try:
        tree = ElementTree.parse(path)
    except (OSError, ElementTree.ParseError) as e:
        raise UsageError(f"{path}: unreadable ({one_line(e)})") from None
    when = next((suite.get("timestamp") for suite in tree.iter("testsuite")), None)
    rows = []
    for case in tree.iter("testcase"):
        problem = next((c for c in case if c.tag in OUTCOMES), None)
        lines = [] if problem is None else (problem.get("message") or problem.text or "").strip().splitlines()
        rows.append({"test": code(case.get("name")),
                     "outcome": "passed" if problem is None else OUTCOMES[problem.tag],
                     "message": code(lines[0][:200]) if lines else ""})
    return (f"## `pytest -m paper` on these runs\n\n`OSN_RUNS={path.parent} python -m pytest -m paper "
            f"--junitxml {path}`{f', run at {when}' if when else ''} (tests/test_notebooks.py: the bars osn's "
            f"defaults are held to, checked on the runs above; a failure is a result, not hidden).\n\n"
            + markdown(rows, ["test", "outcome", "message"]))


if __name__ == "__main__":
    sys.exit(main(parser().parse_args()))
