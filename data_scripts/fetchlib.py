"""What the fetch_*.py scripts share: download with a progress bar, unpack, stream a subset out of a tar, dry runs.

Standard library (urllib, zipfile, tarfile) plus tqdm; nothing is downloaded twice.
"""
from __future__ import annotations

import argparse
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


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--root", type=Path, default=Path(os.environ.get("OSN_DATA", "data")),
                   help="folder to download and unpack into (default: $OSN_DATA, else ./data)")
    p.add_argument("--dry-run", action="store_true", help="print the URLs and target paths, download nothing")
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


def print_layout(root: Path, *, dry_run: bool, depth: int = 3) -> None:
    """What the readers will find under root: its folders to `depth` levels, each with its number of files."""
    if dry_run or not root.is_dir():
        return
    print(f"layout of {root}:")
    below = ("*/" * level + "*" for level in range(depth))         # down to `depth` levels, not the whole tree
    for folder in sorted(p for pattern in below for p in root.glob(pattern) if p.is_dir()
                         and not p.name.startswith(".") and p.name != "archives"):
        files = sum(1 for f in folder.iterdir() if f.is_file() and not f.name.startswith("."))
        print(f"  {folder.relative_to(root)}/" + (f"  ({files} files)" if files else ""))


def download(url: str, target: Path, *, dry_run: bool) -> Path:
    """url to target (skipped where target exists), through target.part so that a broken run leaves no file; a
    .part left by a broken run is resumed (HTTP Range) where the server allows it."""
    print(f"{url} -> {target}")
    if dry_run or target.exists():
        if target.exists() and not dry_run:
            print(f"  already there: {target}")
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part")
    have = part.stat().st_size if part.exists() else 0
    request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    with urllib.request.urlopen(request, timeout=TIMEOUT) as response:
        resumed = have and response.status == 206
        length = int(response.headers.get("Content-Length") or 0)
        total = (length + have if resumed else length) or None
        with open(part, "ab" if resumed else "wb") as out, tqdm(
                total=total, initial=have if resumed else 0, unit="B", unit_scale=True, desc=target.name) as bar:
            while chunk := response.read(CHUNK):
                out.write(chunk)
                bar.update(len(chunk))
    if total and part.stat().st_size != total:   # the size the server announced: a cut connection, not a file
        raise OSError(f"{url}: got {part.stat().st_size} of {total} bytes; run again to resume")
    part.rename(target)
    return target


def unpack(archive: Path, into: Path, *, dry_run: bool, keep: bool = True) -> None:
    """zip, tar(.gz|.bz2|.xz) with the standard library; rar with unrar, 7z or bsdtar if one is installed.
    A marker file is written once the whole archive is out, so an interrupted unpack is redone by the next run."""
    done = into / f".unpacked-{archive.name}"
    print(f"  unpack {archive} -> {into}")
    if dry_run or done.exists():
        return
    into.mkdir(parents=True, exist_ok=True)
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
            sys.exit(f"{archive}: a RAR archive; install unrar, 7z or bsdtar, or unpack it into {into} by hand")
        command = {"unrar": ["unrar", "x", "-o-", str(archive), f"{into}/"],
                   "7z": ["7z", "x", "-aos", f"-o{into}", str(archive)],
                   "bsdtar": ["bsdtar", "-xf", str(archive), "-C", str(into)]}[tool]
        subprocess.run(command, check=True)
    else:
        sys.exit(f"{archive}: unknown archive type")
    done.touch()
    if not keep:
        archive.unlink()


def stream_tar(url: str, into: Path, wanted, *, dry_run: bool) -> int:
    """Extract the members for which wanted(name) is true while the tar streams in, without storing the archive;
    stop once the run of wanted members has ended (archives keep a folder's files together)."""
    print(f"{url} -> {into} (streamed, only the chosen members)")
    if dry_run:
        return 0
    into.mkdir(parents=True, exist_ok=True)
    taken, seen_wanted = 0, False
    with urllib.request.urlopen(url, timeout=TIMEOUT) as response:
        total = int(response.headers.get("Content-Length") or 0) or None
        with tqdm(total=total, unit="B", unit_scale=True, desc=url.rsplit("/", 1)[-1]) as bar:
            reader = _Counting(response, bar)
            with tarfile.open(fileobj=reader, mode="r|*") as t:
                for member in t:
                    if not member.isfile():
                        continue
                    if wanted(member.name):
                        seen_wanted = True
                        if not (into / member.name).exists():
                            _extract_all(t, into, [member])
                        taken += 1
                    elif seen_wanted:
                        break
    print(f"  {taken} files")
    return taken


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
