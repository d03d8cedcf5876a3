"""Files that appear whole or not at all: an interrupted write never leaves a truncated one."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A hidden sibling of ``path`` (same suffix, so writers that read the format from it
    still do) to write inside the block; it replaces ``path`` once the block ends without
    error. Ctrl-C or an error meanwhile leaves the old file, or none, and removes the sibling.
    """
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.partial-{os.getpid()}{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :func:`replacing`."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
