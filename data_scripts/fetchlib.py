"""What the data scripts share: the command line, downloads that resume, unpacks that are never left half-done,
streaming a subset out of a tar, the sizes the sites publish, and the layout printed at the end.

Standard library (urllib, zipfile, tarfile) plus tqdm; nothing is downloaded twice. Not pooch (the fetcher that
scikit-image can use): pooch fetches whole files into its cache and unpacks them afterwards, while these datasets are
archives of many GB of which the scripts take a part (KITTI's raw drives, one Monkaa scene streamed out of a tar),
and a download cut off after hours has to resume from its last byte (HTTP Range), which pooch does not do.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tarfile
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

from tqdm import tqdm

CHUNK = 1 << 20
TIMEOUT = 30          # seconds without a byte before a download counts as failed
KITTI_S3 = "https://s3.eu-central-1.amazonaws.com/avg-kitti"      # the KITTI pages' download server
UNITS = {"KB": 1e3, "MB": 1e6, "GB": 1e9}                           # as the sites write them (decimal)


class _Parser(argparse.ArgumentParser):
    def error(self, message):           # bad input: one line and exit code 2, like an unreachable server
        self.exit(2, f"{self.prog}: error: {message}\n")


def parser(doc: str) -> argparse.ArgumentParser:
    """The options every script has; --help shows the script's docstring (what it fetches, from where, examples)."""
    p = _Parser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="Sizes are the ones the sites publish ('not known' where none was found). Downloads resume; "
                       "an interrupted unpack is redone by the next run.")
    p.add_argument("--root", type=Path, default=Path(os.environ.get("OSN_DATA", "data")),
                   help="folder to download and unpack into (default: $OSN_DATA, else ./data)")
    p.add_argument("--dry-run", action="store_true",
                   help="print each URL, its target and its published size, and a total; download nothing")
    p.add_argument("--keep-archives", action="store_true", help="keep archives after unpacking them")
    return p


def run(main) -> int:
    """A script's main, with a failure to reach a server (or a refused, broken or timed-out download) reported as
    one line and exit code 2; what was already fetched stays (downloads resume from their .part file)."""
    try:
        return main()
    except (urllib.error.URLError, OSError) as e:
        where = getattr(e, "url", None) or getattr(e, "filename", None)
        reason = getattr(e, "reason", None) or getattr(e, "strerror", None) or e
        print(f"{Path(sys.argv[0]).name}: error: {f'{where}: ' if where else ''}{reason}", file=sys.stderr)
        return 2


class Fetcher:
    """One run of a script: every file it would fetch is printed as `URL -> target  (size: ...)` with the size the
    site publishes for it (`sizes`: file name -> "65 GB", matched against the end of the URL), and a dry run ends
    with the total of the known sizes; a real run ends with the layout the readers will find."""

    def __init__(self, args: argparse.Namespace, sizes: dict[str, str] | None = None):
        self.root, self.dry, self.keep = args.root, args.dry_run, args.keep_archives
        self.sizes, self.planned = sizes or {}, []

    def size(self, url: str) -> str | None:
        """The published size of url's file and count it towards the total."""
        size = next((s for name, s in self.sizes.items() if url == name or url.endswith("/" + name)), None)
        self.planned.append(size)
        return size

    def fetch(self, url: str, into: Path, *, archive: str | None = None) -> None:
        """Download url into root/archives (as `archive`, default: the URL's file name) and unpack it into `into`,
        unless a finished unpack of it is already there (its marker, see unpack)."""
        name = archive or url.rstrip("/").rsplit("/", 1)[-1]
        if marker(into, name).exists():
            print(f"already there: {name} unpacked in {into}")
            return
        unpack(self.download(url, self.root / "archives" / name), into, dry_run=self.dry, keep=self.keep)

    def download(self, url: str, target: Path) -> Path:
        return download(url, target, dry_run=self.dry, size=None if target.exists() else self.size(url))

    def stream(self, url: str, into: Path, folders: list[str]) -> None:
        """The members of `folders` out of the tar at url (see stream_tar), skipping those already out."""
        todo = [f for f in folders if not streamed(into, url, f).exists()]
        for f in set(folders) - set(todo):
            print(f"already there: {f} from {url.rsplit('/', 1)[-1]} in {into}")
        if todo:
            stream_tar(url, into, todo, dry_run=self.dry, size=self.size(url))

    def finish(self) -> int:
        """A dry run ends with the total of the published sizes, a real run with the layout it leaves."""
        print(total(self.planned)) if self.dry else print_layout(self.root)
        return 0


def total(sizes: list[str | None]) -> str:
    """'total: 65.0 GB for 2 of 3 files; 1 of unknown size': the sum of the published sizes of a run's files."""
    known = [float(number) * UNITS[unit] for number, unit in (s.split() for s in sizes if s)]
    if not known:
        return f"total: not known (none of the {len(sizes)} files has a published size)" if sizes else \
            "total: nothing to fetch"
    rest = len(sizes) - len(known)
    return f"total: {human(sum(known))} for {len(known)} of {len(sizes)} files" + (
        f"; {rest} of unknown size" if rest else "")


def human(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e8 else f"{n / 1e6:.1f} MB"


def print_layout(root: Path, depth: int = 3) -> None:
    """What the readers will find under root: its folders to `depth` levels, each with its number of files."""
    if not root.is_dir():
        return
    print(f"layout of {root}:")
    below = ("*/" * level + "*" for level in range(depth))         # down to `depth` levels, not the whole tree
    for folder in sorted(p for pattern in below for p in root.glob(pattern) if p.is_dir()
                         and not p.name.startswith(".") and p.name != "archives"):
        files = sum(1 for f in folder.iterdir() if f.is_file() and not f.name.startswith("."))
        print(f"  {folder.relative_to(root)}/" + (f"  ({files} files)" if files else ""))


def download(url: str, target: Path, *, dry_run: bool, size: str | None = None) -> Path:
    """url to target (skipped where target exists), through target.part so that a broken run leaves no file; a
    .part left by a broken run is resumed (HTTP Range) where the server allows it. The size the server announces
    (Content-Length) is checked, so a cut connection never passes for a file."""
    if target.exists():
        print(f"already there: {target}")
        return target
    print(f"{url} -> {target}  (size: {size or 'not known'})")
    if dry_run:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part")
    have = part.stat().st_size if part.exists() else 0
    with _open(url, {"Range": f"bytes={have}-"} if have else {}) as response:
        resumed = have and response.status == 206
        length = int(response.headers.get("Content-Length") or 0)
        total = (length + have if resumed else length) or None
        with open(part, "ab" if resumed else "wb") as out, tqdm(
                total=total, initial=have if resumed else 0, unit="B", unit_scale=True, desc=target.name) as bar:
            while chunk := response.read(CHUNK):
                out.write(chunk)
                bar.update(len(chunk))
    if total and part.stat().st_size != total:
        raise OSError(f"{url}: got {part.stat().st_size} of {total} bytes; run again to resume")
    part.rename(target)
    return target


def marker(into: Path, name: str) -> Path:
    """Written once the whole of archive `name` is out in `into`: its absence means unpack (again)."""
    return into / f".unpacked-{name}"


def unpack(archive: Path, into: Path, *, dry_run: bool, keep: bool = True) -> None:
    """zip, tar(.gz|.bz2|.xz) with the standard library; rar with unrar, 7z or bsdtar if one is installed. Every
    member is (over)written and the marker comes last, so an interrupted unpack is redone whole by the next run."""
    done = marker(into, archive.name)
    print(f"  unpack {archive} -> {into}")
    if dry_run or done.exists():
        return
    into.mkdir(parents=True, exist_ok=True)
    with _unpacking(archive):
        _unpack(archive, into)
    done.touch()
    if not keep:
        archive.unlink()


def _unpack(archive: Path, into: Path) -> None:
    name = archive.name.lower()
    if name.endswith(".zip"):
        with zipfile.ZipFile(archive) as z:
            z.extractall(into)
    elif ".tar" in name:
        with tarfile.open(archive) as t:
            _extract_all(t, into)
    elif name.endswith(".rar"):
        tool = next((t for t in ("unrar", "7z", "bsdtar") if shutil.which(t)), None)
        if tool is None:
            raise OSError(f"{archive}: a RAR archive; install unrar, 7z or bsdtar, or unpack it into {into} by hand")
        command = {"unrar": ["unrar", "x", "-o+", str(archive), f"{into}/"],           # overwrite: no half files
                   "7z": ["7z", "x", "-aoa", f"-o{into}", str(archive)],
                   "bsdtar": ["bsdtar", "-xf", str(archive), "-C", str(into)]}[tool]
        subprocess.run(command, check=True)
    else:
        raise OSError(f"{archive}: unknown archive type")


def streamed(into: Path, url: str, folder: str) -> Path:
    """The marker of `folder` streamed out of the tar at url (see marker)."""
    return marker(into, f"{url.rsplit('/', 1)[-1]}-{folder.strip('/').replace('/', '-')}")


def stream_tar(url: str, into: Path, todo: list[str], *, dry_run: bool, size: str | None = None) -> None:
    """Extract the members under any of the folders `todo` (path fragments, e.g. "TEST/A/0000") while the tar
    streams in, without storing the archive, and stop once every folder's run of members has passed (archives keep
    a folder's files together). A folder gets its marker only once all its files are out, so an interrupted stream
    is redone; a folder that is not in the archive makes the whole archive stream through."""
    archive = url.rsplit("/", 1)[-1]
    print(f"{url} -> {into}  (streamed, only {', '.join(todo)} kept; archive size: {size or 'not known'})")
    if dry_run:
        return
    into.mkdir(parents=True, exist_ok=True)
    seen, finished, current = set(), set(), None
    with _open(url) as response, tqdm(total=int(response.headers.get("Content-Length") or 0) or None, unit="B",
                                      unit_scale=True, desc=archive) as bar, _unpacking(url):
        with tarfile.open(fileobj=_Counting(response, bar), mode="r|*") as t:
            for member in t:
                if not member.isfile():
                    continue
                folder = next((f for f in todo if f"/{f.strip('/')}/" in f"/{member.name}"), None)
                if current is not None and folder != current:
                    finished.add(current)
                if len(finished) == len(todo):
                    break
                current = folder
                if folder is not None:
                    seen.add(folder)
                    _extract_all(t, into, [member])
    for f in seen:
        streamed(into, url, f).touch()
    for f in set(todo) - seen:
        print(f"  {f}: not in {archive}")


def _open(url: str, headers=None):
    """urlopen, with a failure naming the URL (run prints it as the one line)."""
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=TIMEOUT)
    except urllib.error.URLError as e:
        raise OSError(f"{url}: {getattr(e, 'reason', e)}") from None


@contextlib.contextmanager
def _unpacking(source):
    """A broken archive (a cut stream, a page instead of a zip) as the one line run prints, not a traceback."""
    try:
        yield
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, subprocess.CalledProcessError) as e:
        again = "delete it and run again" if isinstance(source, Path) else "run again"
        raise OSError(f"{source}: cannot unpack ({e}); {again}") from None


class _Counting:
    def __init__(self, stream, bar):
        self.stream, self.bar = stream, bar

    def read(self, n=-1):
        data = self.stream.read(n)
        self.bar.update(len(data))
        return data


def _extract_all(t: tarfile.TarFile, into: Path, members=None) -> None:
    if hasattr(tarfile, "data_filter"):                             # 3.11.4+: refuse paths outside `into`
        t.extractall(into, members=members, filter="data")
    else:
        t.extractall(into, members=members)
