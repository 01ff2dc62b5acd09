"""Writing result files so that a reader never sees half of one."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in its directory and a rename.

    The directory (and its missing parents) is made if needed.  Until the rename, an existing
    ``path`` keeps its old content; a failure or a Ctrl-C removes the temporary file.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def output_dir_problem(path: Path) -> str | None:
    """Why ``path`` cannot be an output directory, or ``None`` if it can (the one check of every command line).

    It may exist (as a directory) or not: the command creates it and any missing parents.  Refused: a path
    that is a file, or whose nearest existing ancestor is a file or cannot be written.  The check writes a
    file there and removes it again, so it leaves nothing and catches what permission bits alone do not
    (root, read-only mounts, a full disk).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        return f"{str(path)!r} exists and is not a directory"
    ancestor = Path(os.path.abspath(path))
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{str(ancestor)!r} is not a directory, so {str(path)!r} cannot be created"
    try:
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".write-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        return (f"no file can be created in {str(ancestor)!r} ({err.strerror or err}): it is not writable, so "
                f"{str(path)!r} cannot be used")
    return None

