"""Controllers for ``JamDrag-v0``: baselines, PPO training, evaluation and the main job."""

import sys


def _tool_prog() -> str | None:
    """``"python -m agents.<tool>"`` while ``python -m`` imports this package to run one of its tools, else None.

    ``runpy`` imports the package before the tool's module, with ``sys.argv[0]`` still ``"-m"``; the command
    line it was given is ``sys.orig_argv``."""
    if sys.argv[:1] != ["-m"]:
        return None
    argv = getattr(sys, "orig_argv", [])
    name = next((a[2:] or b for a, b in zip(argv, [*argv[1:], ""]) if a.startswith("-m")), "")
    return f"python -m {name}" if name.startswith("agents") else None


def _refuse_an_unusable_jam_env() -> None:
    """Run as a tool, an ``ImportError`` of ``jam_env`` (``NUMBA_DISABLE_JIT`` set, a broken install) is the tools'
    one line ``<prog>: error: ...`` and exit status 2 (``cli.reporting``): every tool's module imports ``jam_env``
    before its ``main`` (and ``cli.tool_main``) runs, so the error printed a traceback, ``--help`` too."""
    prog = _tool_prog()
    if prog is None:
        return
    try:
        import jam_env  # noqa: F401
    except ImportError as err:
        print(f"{prog}: error: {' '.join(str(err).split()) or type(err).__name__}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None


_refuse_an_unusable_jam_env()
