"""Where numba keeps jam_env's compiled kernels, and why they cannot go stale.

numba's own on-disk cache keys a kernel by its own source file.  Our kernels
inline helpers and read constants from other modules (``engine/rng.py``,
``task.py``, ...), so editing or upgrading one of those left old machine code
in use: a silent wrong answer.  Here every jam_env kernel is keyed instead by a
*fingerprint*: the package version and a hash of every ``.py`` file of the
package.  Any change to any of them recompiles every kernel.

How: a cache locator (numba's hook for "where does this function's cache
live") that answers only for functions defined in this copy of jam_env, put
first in numba's list.  Functions of other packages, and numba's global
configuration (``NUMBA_CACHE_DIR`` and friends), are left alone, so a user's
own caching behaves as before.  (Setting ``numba.config.CACHE_DIR`` from here
would have moved everyone's caches; the locator is scoped to our files.)  The
hook is numba's internal ``CacheImpl._locator_classes`` list, present from
numba 0.59 (our minimum) to today; a user who replaces that list with
``NUMBA_CACHE_LOCATOR_CLASSES`` bypasses it.

Where: ``$JAM_ENV_CACHE_DIR`` if set, else ``$NUMBA_CACHE_DIR/jam_env`` if the
user pointed numba somewhere, else ``$XDG_CACHE_HOME/jam_env`` (default
``~/.cache/jam_env``), one sub-directory per package version.  Nothing is
written inside site-packages, so ``pip uninstall`` leaves nothing there; the
per-user directory is removed with ``python -m jam_env cache --clear``.

If that directory cannot be written (read-only home, sandbox), a private
directory under the system temp dir is used; if that fails too, kernels are
compiled without a cache.  Either way with one warning.
"""

from __future__ import annotations

import functools
import hashlib
import os
import stat
import tempfile
import warnings
from pathlib import Path

from ._version import __version__

ENV_VAR = "JAM_ENV_CACHE_DIR"
PACKAGE_DIR = Path(__file__).resolve().parent


class CacheWarning(UserWarning):
    """The kernel cache could not be put where it belongs."""


@functools.cache
def fingerprint() -> str:
    """Hash of the package version and every ``.py`` file of this copy of jam_env."""
    digest = hashlib.sha256(f"jam_env {__version__}\n".encode())
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        digest.update(path.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def default_root() -> Path:
    """The per-user cache root (all versions), before any fallback."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]).expanduser() / "jam_env"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jam_env"


def _writable(path: Path) -> None:
    """Create ``path`` and check a file can be written there; raises ``OSError`` if not."""
    path.mkdir(parents=True, exist_ok=True)
    tempfile.TemporaryFile(dir=path).close()


def _uid() -> int:
    return os.getuid() if hasattr(os, "getuid") else 0


def _temp_root_path() -> Path:
    """Where the temp-dir fallback cache of this user lives."""
    return Path(tempfile.gettempdir()) / f"jam_env-cache-{_uid()}"


def _private_temp_root() -> Path:
    """A directory under the temp dir owned by this user only (raises ``OSError`` if none)."""
    uid = _uid()
    path = _temp_root_path()
    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != uid) or st.st_mode & 0o077:
        raise OSError(f"{path} is not a private directory of this user")
    return path


def resolve() -> Path | None:
    """The directory for this version's kernels, or ``None`` for no cache (warns once if not the default)."""
    root = default_root()
    try:
        path = root / __version__
        _writable(path)
        return path
    except OSError as err:
        first = f"{root} ({err.strerror or err})"
    try:
        path = _private_temp_root() / __version__
        _writable(path)
    except OSError as err:
        warnings.warn(f"jam_env: no writable directory for the compiled-kernel cache (tried {first} and the "
                      f"temp dir ({err.strerror or err})); kernels are compiled again in every process. "
                      f"Set {ENV_VAR} to a writable directory to keep them.", CacheWarning, stacklevel=2)
        return None
    warnings.warn(f"jam_env: cannot write the compiled-kernel cache at {first}; using {path} for now. "
                  f"Set {ENV_VAR} to a writable directory to keep compiled kernels.", CacheWarning, stacklevel=2)
    return path


def install_locator(cache_dir: Path) -> None:
    """Make numba cache every function of this copy of jam_env under ``cache_dir``, keyed by :func:`fingerprint`."""
    from numba.core.caching import CacheImpl, _CacheLocator

    checked: set[str] = set()  # cache paths already made and checked (one per source directory)

    class JamEnvCacheLocator(_CacheLocator):
        """Cache location and freshness stamp for functions defined in this copy of jam_env."""

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno
            # One sub-directory per source directory (a hash of its path), like numba's own locators:
            # two checkouts never share files.
            self._cache_path = str(cache_dir / self.get_suitable_cache_subpath(py_file))

        def get_cache_path(self):
            return self._cache_path

        def get_source_stamp(self):
            # numba discards (and then overwrites) an index whose stamp differs: any edit anywhere in the
            # package, or another version, recompiles every kernel.
            return fingerprint()

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(PACKAGE_DIR)
            except (OSError, ValueError):
                return None  # not ours: numba's own locators decide
            self = cls(py_func, py_file)
            if self._cache_path not in checked:  # every kernel of a module shares its source directory's path
                self.ensure_cache_path()  # checked writable by resolve(); an error here is real
                checked.add(self._cache_path)
            return self

    JamEnvCacheLocator.package_dir = PACKAGE_DIR
    classes = CacheImpl._locator_classes
    classes[:] = [c for c in classes if getattr(c, "package_dir", None) != PACKAGE_DIR]
    classes.insert(0, JamEnvCacheLocator)


#: This process's kernel cache directory (``None``: kernels are not cached).
CACHE_DIR = resolve()
if CACHE_DIR is not None:
    install_locator(CACHE_DIR)


def cache_files(root: Path) -> list[Path]:
    """numba's index and data files under ``root`` (``<root>/<version>/<source dir>/*.nb[ic]``)."""
    if not root.is_dir():
        return []
    return sorted(p for p in root.glob("*/*/*") if p.suffix in (".nbi", ".nbc") and p.is_file())


def roots() -> list[Path]:
    """Every root this user's kernels may be cached under: the default and the temp fallback."""
    out = [default_root(), _temp_root_path()]
    return list(dict.fromkeys(out))


def clear(root: Path) -> int:
    """Delete the cache files under ``root`` (and the directories left empty); returns how many files.

    Only numba's ``.nbi``/``.nbc`` files in the ``<version>/<source dir>`` layout are touched, so a
    mistaken ``JAM_ENV_CACHE_DIR`` cannot lose anything else.
    """
    files = cache_files(root)
    for path in files:
        path.unlink()
    for sub in sorted({p.parent for p in files} | {p.parent.parent for p in files}, key=lambda p: -len(p.parts)):
        try:
            sub.rmdir()
        except OSError:
            pass  # not empty: something else lives there
    return len(files)
