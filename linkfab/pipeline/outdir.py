"""The output folder of a build: written whole or not at all, never two builds at once,
and never a user's file deleted.

Rules:
- A build writes into a staging folder `.<name>.tmp-XXXXXXXX` beside the output folder
  and renames it into place at the very end.
- An existing output folder is replaced only when it is empty or an earlier build of
  linkfab that holds nothing but the files its report.json records, each unchanged (the
  same sha256). linkfab deletes only such files.
- A build holds a lock (`.<name>.lock`, flock) on its output folder: a second build into
  the same folder is refused while the first runs. Under the lock, staging folders left
  by a killed build (SIGKILL, power loss) are stale and removed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from linkfab.errors import OutputError, signals_blocked, stage

REPORT = "report.json"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def earlier_build(out: Path) -> dict[str, str] | None:
    """The files of the linkfab build in folder `out`, relative path -> sha256 (from its
    report.json), or None when `out` holds no linkfab build."""
    try:
        rep = json.loads((out / REPORT).read_text(encoding="utf-8"))
        if "linkfab" not in rep:
            return None
        return {str(k): str(v["sha256"]) for k, v in rep["files"].items()}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def _foreign(out: Path, files: dict[str, str]) -> tuple[list[str], list[str]]:
    """(files in `out` that the earlier build did not write, recorded files changed since)."""
    extra, changed = [], []
    for p in sorted(out.rglob("*")):
        if p.is_dir() and not p.is_symlink():
            continue
        rel = str(p.relative_to(out))
        if rel == REPORT:
            continue
        if rel not in files or p.is_symlink() or not p.is_file():
            extra.append(rel)
        elif sha256(p) != files[rel]:
            changed.append(rel)
    return extra, changed


def check_replaceable(out: Path) -> None:
    """Refuse (OutputError) an output folder that a build may not replace."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"output {out} exists and is not a folder")
    for p in out.parents:
        if p.exists() and not p.is_dir():
            raise OutputError(f"output {out}: {p} is a file, not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    files = earlier_build(out)
    if files is None:
        raise OutputError(
            f"output folder {out} exists and is not a linkfab build (no report.json); "
            "remove it or choose another folder"
        )
    extra, changed = _foreign(out, files)
    if extra:
        more = f" and {len(extra) - 1} more file(s)" if len(extra) > 1 else ""
        raise OutputError(
            f"output folder {out} is an earlier build but also holds {extra[0]!r}{more} that "
            "the build did not write; move them away or choose another folder"
        )
    if changed:
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        raise OutputError(
            f"output folder {out} is an earlier build, but its file {changed[0]!r}{more} was "
            "changed since it was written; move it away or choose another folder"
        )


def remove_earlier_build(out: Path) -> str:
    """Delete the files of the earlier build in `out` that are unchanged, then its
    report.json and the folders left empty; anything else stays. Returns a note for the
    user ("" when there was no earlier build)."""
    files = earlier_build(out)
    if files is None:
        return ""
    extra, changed = _foreign(out, files)
    kept = set(extra) | set(changed)
    try:
        for rel in files:
            p = out / rel
            if rel not in kept and p.is_file() and not p.is_symlink():
                p.unlink()
        (out / REPORT).unlink(missing_ok=True)
        for d in sorted((p for p in out.rglob("*") if p.is_dir() and not p.is_symlink()),
                        key=lambda p: -len(p.parts)):
            with contextlib.suppress(OSError):
                d.rmdir()
        with contextlib.suppress(OSError):
            out.rmdir()
    except OSError:
        return "its earlier build in this folder could not be removed"
    if kept:
        return (f"its earlier build in this folder was removed; {len(kept)} file(s) it did "
                "not write or that were changed were kept")
    return "its earlier build in this folder was removed"


def check_stem(stem: str, design: Path) -> None:
    """A batch builds design `design` into OUT/<stem>: refuse stems that are no folder
    name of their own ('', '.', '..' would write into the batch root or above it)."""
    if stem in ("", ".", "..") or "/" in stem or "\0" in stem:
        raise OutputError(
            f"design {design}: its file name gives no folder name of its own ({stem!r}); "
            "rename the file"
        )


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _stale(parent: Path, name: str) -> list[Path]:
    """Staging and retired folders of output `name` left behind by a killed build."""
    pat = re.compile(rf"^\.{re.escape(name)}\.(tmp|old)-[a-z0-9_]{{8}}$")
    try:
        return [p for p in parent.iterdir() if pat.match(p.name) and p.is_dir()]
    except OSError:
        return []


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """Hold the lock of output folder `out` (OutputError if another build holds it);
    remove stale staging folders of `out` while holding it. The lock file is removed on
    release."""
    out = out.resolve()
    parent = out.parent
    base = parent
    while not base.exists():
        base = base.parent
    if base != parent:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"cannot write the output folder {out}: {e.strerror}") from None
    lock = parent / f".{out.name}.lock"
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        except OSError as e:
            raise OutputError(f"cannot write the output folder {out}: {e.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise OutputError(
                    f"output folder {out} is being written by another linkfab build; wait "
                    "for it to finish or choose another folder"
                ) from None
            raise OutputError(f"cannot lock the output folder {out}: {e.strerror}") from None
        try:  # the lock file may have been removed by its last holder: take a fresh one
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        for p in _stale(parent, out.name):
            shutil.rmtree(p, ignore_errors=True)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


class Staging:
    """A temporary folder beside `out`, renamed to `out` on success, removed on failure
    (also on Ctrl-C or SIGTERM); `check_replaceable` is applied again before the rename."""

    def __init__(self, out: Path):
        self.out = out.resolve()

    def __enter__(self) -> Path:
        base = self.out.parent
        while not base.exists():
            base = base.parent
        try:
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=base))
            os.chmod(self.tmp, 0o777 & ~_umask())  # mkdtemp makes it private
        except OSError as e:
            raise OutputError(f"cannot write the output folder {self.out}: {e.strerror}") from None
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            check_replaceable(self.out)
            self.out.parent.mkdir(parents=True, exist_ok=True)
            if self.out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
                with signals_blocked():  # the two renames happen both or not at all
                    os.rename(self.out, old / "x")
                    os.rename(self.tmp, self.out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rename(self.tmp, self.out)
        except OSError as e:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise OutputError(f"cannot write the output folder {self.out}: {e.strerror}") from None
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise


# -- single output files ---------------------------------------------------------------


def check_outputs(*paths: str | Path | None, png: tuple[str | Path | None, ...] = ()) -> None:
    """Refuse unwritable output paths before any work is done (so that a bad `--plot`
    never leaves the other files half-written). `png` paths must end in .png."""
    for path in [*paths, *png]:
        if path is None:
            continue
        p = Path(path)
        parent = p.parent if str(p.parent) else Path(".")
        if p.is_dir():
            raise OutputError(f"cannot write {p}: it is a folder")
        if not parent.is_dir():
            raise OutputError(f"cannot write {p}: folder {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise OutputError(f"cannot write {p}: folder {parent} is not writable")
    for path in png:
        if path is not None and Path(path).suffix.lower() != ".png":
            raise OutputError(f"--plot {path}: plots are PNG files; give a name ending in .png")


def write_atomic(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call `write(tmp)` on a temporary file beside `path`, then rename it into place, so a
    failure never leaves a half-written file. The file gets the usual permissions."""
    path = Path(path)
    check_outputs(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", dir=parent)
        os.close(fd)
    except OSError as e:
        raise OutputError(f"cannot write {path}: {e.strerror}") from None
    try:
        with stage("write", str(path)):
            write(Path(tmp))
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes it private
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {e.strerror or e}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    write_atomic(path, lambda p: p.write_text(text, encoding="utf-8"))
