"""How much memory this machine has, and refusing allocations that cannot fit in it."""

from __future__ import annotations

import os

from ..errors import InvalidArgumentError


def physical_memory() -> int | None:
    """Bytes of physical memory of this machine, or ``None`` if the OS does not say."""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None
    return pages * size if pages > 0 and size > 0 else None


def check_memory(nbytes: float, what: str, hint: str = "use fewer or smaller scenes") -> None:
    """``InvalidArgumentError`` (a ``ValueError``) if allocating ``nbytes`` for ``what`` cannot fit in
    physical memory."""
    total = physical_memory()
    if total is not None and nbytes > total:
        raise InvalidArgumentError(f"{what} needs {nbytes:.3g} bytes ({nbytes / 2**30:.3g} GiB), more than the "
                         f"{total / 2**30:.3g} GiB of physical memory; {hint}")
