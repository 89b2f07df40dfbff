"""Writing files so that a reader never sees half of one.  Imports nothing heavy."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_atomic(path: str | os.PathLike, content: str | bytes | Callable[[Path], object]) -> Path:
    """Writes ``path`` through a temporary file beside it, renamed into place when complete.

    ``content`` is the text or bytes to write, or a function that writes a
    file at the path it is given (``lambda p: fig.savefig(p)``).  The
    temporary name keeps the suffix, so writers that choose a format from it
    (matplotlib) still do.  On an error the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        if isinstance(content, str):
            tmp.write_text(content)
        elif isinstance(content, bytes):
            tmp.write_bytes(content)
        else:
            content(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
