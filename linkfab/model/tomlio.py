"""Reading TOML input files (designs, edit specifications) with errors that name the
file and the culprit. Shared by `design` and `edit`."""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from linkfab.errors import DesignError


def printable(text: str) -> str:
    """`text` with every character that is not printable (a newline, a control character,
    a line separator) escaped as in Python ('\\n', '\\x1e'): names and keys from a file are
    echoed in one-line error messages."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


class ErrorAt:
    """A callable that raises `error` ("<source>: <message>", kept on one line)."""

    def __init__(self, source: str, error: type[DesignError] = DesignError):
        self.source, self.error = source, error

    def __call__(self, msg: str) -> None:
        raise self.error(printable(f"{self.source}: {msg}"))


MAX_FILE_BYTES = 16 * 1024 * 1024
"""The largest input file read (a design or spec is a few kB; a 200k-angle profile ~3 MB)."""


def read_source(path: str | Path, kind: str, error: type[DesignError]) -> tuple[str, str]:
    """(text, sha256 of the bytes) of the `kind` file ("design", "edit") at `path`, read
    once (the hash is of what was read, whatever happens to the file later). UTF-8, with
    or without a byte-order mark; at most MAX_FILE_BYTES (so /dev/zero is refused)."""
    path = Path(path)
    name = printable(str(path))
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise error(f"{name}: no such {kind} file") from None
    except IsADirectoryError:
        raise error(f"{name}: is a folder, not a {kind} file") from None
    except OSError as e:
        raise error(f"{name}: cannot read {kind} file ({e.strerror or e})") from None
    if len(data) > MAX_FILE_BYTES:
        raise error(f"{name}: larger than {MAX_FILE_BYTES // 2**20} MB: not a {kind} file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"{name}: cannot read {kind} file: not UTF-8 text ({e.reason} at byte "
                    f"{e.start})") from None
    return text, hashlib.sha256(data).hexdigest()


def read_text(path: str | Path, kind: str, error: type[DesignError]) -> str:
    """The text of the `kind` file at `path` (see `read_source`)."""
    return read_source(path, kind, error)[0]


def parse(text: str, source: str, error: type[DesignError]) -> dict:
    """Parse TOML text; malformed TOML is reported with its line and column."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(printable(f"{source}: malformed TOML: {e}")) from None
    except RecursionError:
        raise error(printable(f"{source}: malformed TOML: arrays or tables nested too "
                              "deeply")) from None


def no_unknown(err: ErrorAt, table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    """Refuse keys of `table` outside `allowed` (typos must not pass silently)."""
    extra = [k for k in table if k not in allowed]
    if extra:
        err(f"unknown key '{extra[0]}' in {where} (allowed: {', '.join(sorted(allowed))})")


def number(err: ErrorAt, v: Any, what: str) -> float:
    """A finite int or float (not a bool) as float."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        err(f"{what} must be a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        err(f"{what} is too large for a number of linkfab, got an integer of "
            f"{len(str(abs(v)))} digits")
    if not math.isfinite(f):
        err(f"{what} must be finite, got {v!r}")
    return f
