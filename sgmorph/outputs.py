"""Files written for the user (PNG pictures, summaries, the run settings): atomic, with
one-line errors for paths that cannot be written."""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from pathlib import Path
from typing import Any, Callable

from sgmorph.errors import SgmorphError


class OutputError(SgmorphError):
    """An output path cannot be written (a folder, no permission, a missing device)."""


def write_atomic(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Create `path` so that it appears only complete: write(tmp) fills a temporary file beside
    it, which is fsynced and renamed over `path`; on any failure nothing is left behind.
    Missing parent folders are created. Returns the path."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name")
    # a unique name, so that two writers of the same path never share a temporary file
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        _remove(tmp)
        raise
    return path


def _remove(tmp: Path) -> None:
    """Remove a temporary file if it was made (under a path that is not a folder, unlink itself fails)."""
    with contextlib.suppress(OSError):
        tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    """write_atomic of a UTF-8 text file."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def png_path(path: str | Path) -> Path:
    """`path` if it can name a PNG picture (ends in .png, is not a folder, its folder is or can
    be made one we write in); checked before long work so that a typo fails at once."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name")
    if path.suffix.lower() != ".png":
        raise OutputError(f"{path}: a PNG picture's file name must end in .png")
    check_folder(path.parent, "output folder", write=True)
    return path


def check_folder(path: str | Path, what: str, write: bool = False) -> Path:
    """`path` if it is a folder we can read (and with `write`, write) in, or if it is missing and
    could be created; OutputError naming the path otherwise (a file where the folder should be,
    no permission, a read-only or virtual file system). Checked before long work starts, so
    that a bad --store or --out fails at once. Writing is tried, as root passes every
    permission check: a folder of a temporary name is made and removed again."""
    path = Path(path)
    try:
        if path.is_dir():
            if not os.access(path, os.R_OK | os.X_OK):
                raise OutputError(f"{path}: cannot read the {what} (permission denied)")
            if write:
                _try_mkdir(path, f"{path}: cannot write in the {what}")
            return path
        if path.exists():
            raise OutputError(f"no {what} at {path}: it is not a folder")
        parent = next(p for p in path.absolute().parents if p.exists())
    except OSError as exc:  # e.g. a parent folder we may not enter
        raise OutputError(f"{path}: cannot use it as the {what} ({exc.strerror or exc})") from None
    if not parent.is_dir():
        raise OutputError(f"no {what} at {path}: {parent} is a file, not a folder")
    _try_mkdir(parent, f"no {what} at {path}: cannot write in {parent} to create it")
    return path


def new_file(path: str | Path, force: bool = False, is_folder: bool = False) -> Path:
    """`path` if a file (`is_folder`: a folder) may be written there: in a folder that exists and
    that we can write in, and not there already unless `force` (then it is replaced; a file is
    never replaced by a folder, nor a folder by a file). OutputError naming the path and why
    otherwise; checked before any work, and no folder is made."""
    path = Path(path)
    if path.is_dir() != is_folder and path.exists():
        raise OutputError(f"{path}: is a folder; give a file name" if path.is_dir() else
                          f"{path}: is a file; give the name of a folder to make")
    folder = path.parent
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "does not exist (create it first)"
        raise OutputError(f"{path}: the folder {folder} {what}")
    if path.exists() and not force:
        raise OutputError(f"{path}: exists already (--force replaces it)")
    _try_mkdir(folder, f"{path}: cannot write in {folder}")
    return path


def _try_mkdir(folder: Path, failure: str) -> None:
    """Make and remove a folder of a temporary name in `folder`; OutputError(failure (why)) if it cannot be made."""
    probe = folder / f".sgmorph-probe-{secrets.token_hex(4)}"
    try:
        probe.mkdir()
    except OSError as exc:
        raise OutputError(f"{failure} ({_reason(folder, exc)})") from None
    probe.rmdir()


def _reason(folder: Path, exc: OSError) -> str:
    """Why nothing can be made in an existing `folder`: the error's own words, except where they
    mislead (a virtual file system such as /proc answers "No such file or directory")."""
    if exc.errno == errno.ENOENT and folder.is_dir():
        kind = _file_system(folder)
        return f"a virtual {kind} file system, where no files can be made" if kind else \
            "the file system makes no files there"
    return exc.strerror or str(exc)


def _file_system(folder: Path) -> str | None:
    """The type of the file system `folder` is on (Linux's /proc/self/mounts), else None."""
    try:
        mounts = [line.split()[1:3] for line in Path("/proc/self/mounts").read_text().splitlines()]
    except OSError:
        return None
    here = str(folder.resolve())
    found = [(len(point), kind) for point, kind in mounts if here == point or here.startswith(point.rstrip("/") + "/")]
    return max(found)[1] if found else None


def save_figure(fig: Any, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure as a PNG (write_atomic) and close it."""
    import matplotlib.pyplot as plt

    try:
        return write_atomic(png_path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    finally:
        plt.close(fig)


def output_folder(path: str | Path) -> Path:
    """A folder for several outputs, created if missing; an existing file there is an error."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the folder ({exc.strerror or exc})") from None
    return path
