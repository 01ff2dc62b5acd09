"""Reproduce Kahng et al. (2001), Figs. 2a-e and 3a-b, and check every claim in docs/model.md.

``python -m jam_env reproduce [--out DIR] [--quick] [--workers N]`` runs the
simulations in parallel (``jam_env.paper.analysis.executors``), fits them
(``jam_env.paper.analysis``), saves one PNG per figure, writes ``DIR/results.json``
and prints one row per claim: the paper's value, ours with its standard
error, the tolerance and pass/fail.

This module is the driver and the report.  Each figure, with the claims it checks, is a module
of ``jam_env.paper.figures``; run budgets, the simulation tasks and the ``Figure`` base are in
``jam_env.paper.experiment``.  The names of both are importable from here as well.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import needs_extra
from .._files import write_atomic
from ..engine import DragParams

with needs_extra("paper", "jam_env.paper.reproduce"):
    from .analysis import executors as ex
    from .experiment import FULL, QUICK, Budget, Figure, Findings, run_task
    from .figures import (
        FIG3A_SETS,
        FIGURES,
        AvalancheSizes,
        LoadStep,
        MeanForce,
        Period,
        PowerSpectrum,
        Sawtooth,
        SoftGrains,
    )

__all__ = [
    "CLAIMS", "FIG3A_SETS", "FIGURES", "FULL", "QUICK", "RESULTS", "AvalancheSizes", "Budget", "Figure", "Findings",
    "LoadStep", "MeanForce", "OutputError", "Period", "PowerSpectrum", "Sawtooth", "SoftGrains", "analyse",
    "build_tasks", "check_outputs", "format_table", "output_names", "print_report", "reproduce", "run_task",
    "save_figures",
]

#: The claims of docs/model.md, "What the paper reports": paper value and tolerance, in figure order
#: (each figure's ``claims``; ``Figure`` says what ``kind`` means).
CLAIMS: list[dict[str, Any]] = [claim for figure in FIGURES for claim in figure.claims]


# --------------------------------------------------------------- experiment
def _cost(task: dict[str, Any]) -> float:
    """Rough springs-reset count of a simulation task, to start long tasks first."""
    if "steps" in task:
        return task["steps"] * 1e-5
    p = DragParams(**task["params"])
    return p.n_springs * task.get("length", 1.0) * (3.0 if task["kind"] == "psd" else 1.0)


def build_tasks(budget: Budget) -> list[dict[str, Any]]:
    """All simulation tasks of one reproduction, longest first (``tag`` says which figure each is for)."""
    return sorted((t for figure in FIGURES for t in figure.tasks(budget)), key=_cost, reverse=True)


def _claim_row(claim: dict[str, Any], entry: dict[str, Any], quick: bool) -> dict[str, Any]:
    """Pass/fail of one claim.

    In quick mode ``abs``/``min`` tolerances widen by 2 standard errors of the
    quick estimate and likelihood-ratio tests use p < 0.05 instead of 0.01.
    """
    value, err = entry.get("value", math.nan), entry.get("stderr", math.nan)
    tol = claim["tol"]
    kind = claim["kind"]
    if quick and kind in ("abs", "min") and math.isfinite(err):
        tol = tol + 2.0 * err
    if quick and kind == "negative":  # ~10x fewer soft-grain avalanches: test at the 5% level
        tol = max(tol, 0.05)
    if kind == "abs":
        ok = abs(value - claim["paper"]) <= tol
    elif kind == "min":
        ok = value >= claim["paper"] - tol
    elif kind == "above":
        ok = (value - claim["paper"]) / err >= tol if err > 0 else False
    else:  # "negative": a likelihood ratio that must favour the exponential
        ok = value < 0 and entry.get("p", 1.0) < tol
    if kind == "negative":  # a likelihood ratio has a p-value, not a standard error
        err = math.nan
    return {"key": claim["key"], "figure": claim["figure"], "what": claim["what"],
            "paper": claim["paper"], "ours": value, "stderr": err, "p": entry.get("p"), "n": entry.get("n"),
            "tol": tol, "kind": kind, "pass": bool(ok), "known": claim.get("known")}


def analyse(budget: Budget, tasks: list[dict[str, Any]], results: list[dict[str, Any]],
            executor: ex.Executor) -> Findings:
    """Turn task results into ``results.json`` entries (``.entries``) and the data behind the figures.

    The power-law fits of every figure run together on ``executor``, largest sample first.
    """
    found = Findings(budget, {})
    for t, r in zip(tasks, results):
        found.runs.setdefault(tuple(t["tag"]), []).append(r)
    fits = [pair for figure in FIGURES for pair in figure.fit_tasks(found)]
    fits.sort(key=lambda pair: -int(pair[1]["hist"].sum()))
    done = executor.map(run_task, [task for _, task in fits], desc="power-law fits")
    found.fits = {key: r for (key, _), r in zip(fits, done)}
    for figure in FIGURES:
        figure.analyse(found)
    return found


# ------------------------------------------------------------------- output
RESULTS = "results.json"


class OutputError(OSError):
    """An output of a reproduction could not be written (found before any work starts)."""


def output_names(figures: bool = True) -> list[str]:
    """The files a reproduction writes into its directory."""
    return [RESULTS, *(f.png for f in FIGURES if figures and f.png)]


def check_outputs(outdir: str | os.PathLike, figures: bool = True) -> None:
    """Raise ``OutputError`` if a reproduction could not write its outputs into ``outdir``.

    Writes nothing that stays: a missing ``outdir`` is not created (its nearest existing parent
    must let a directory be made in it); an existing one must let a file be made in it, and none
    of ``output_names`` may be there as anything but a file.
    """
    outdir = Path(outdir)
    existing = next(p for p in (outdir, *outdir.parents) if p.exists())
    if not existing.is_dir():
        raise OutputError(f"{existing} exists and is not a directory")
    if existing == outdir:
        for name in output_names(figures):
            if (outdir / name).exists() and not (outdir / name).is_file():
                raise OutputError(f"{outdir / name} exists and is not a file")
    try:  # the operation a run will do there, undone at once
        if existing == outdir:
            fd, probe = tempfile.mkstemp(dir=outdir, prefix=".write-check-")
            os.close(fd)
            os.unlink(probe)
        else:
            os.rmdir(tempfile.mkdtemp(dir=existing, prefix=".write-check-"))
    except OSError as err:
        raise OutputError(f"cannot write in {existing} ({err.strerror or err})") from None


@contextlib.contextmanager
def _made_dirs_removed_on_failure(outdir: Path) -> Iterator[None]:
    """If the block fails, remove ``outdir`` and the parents it made, deepest first, while they are empty."""
    made = [p for p in (outdir, *outdir.parents) if not p.exists()]
    try:
        yield
    except BaseException:
        for path in made:
            try:
                path.rmdir()
            except OSError:
                break
        raise


def save_figures(found: Findings, outdir: Path) -> list[Path]:
    """One PNG per figure of the paper, in its axes (Agg backend), each written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for figure in FIGURES:
        if figure.png:
            fig = figure.plot(found, plt)
            fig.tight_layout()
            png = io.BytesIO()
            fig.savefig(png, format="png", dpi=110)
            plt.close(fig)
            write_atomic(outdir / figure.png, png.getvalue())
            paths.append(outdir / figure.png)
    return paths


# ------------------------------------------------------------------- report
def _fmt(x: Any, digits: int = 3) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}" if abs(x) < 1e4 else f"{x:.3g}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The claims table as Markdown (a likelihood ratio's row gives R and its p-value, no standard error)."""
    lines = ["| claim | fig. | paper | ours ± s.e. | n | tolerance | result |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["kind"] == "negative":
            ours = f"R = {_fmt(r['ours'])}, p = {_fmt(r.get('p'))}"
        else:
            ours = f"{_fmt(r['ours'])} ± {_fmt(r['stderr'])}"
        kind = r["kind"]
        if kind == "abs":
            tol = f"± {_fmt(r['tol'])}"
        elif kind == "min":
            tol = f">= {_fmt(r['paper'] - r['tol'])}"
        elif kind == "above":
            tol = f"> paper + {r['tol']:g} s.e."
        else:
            tol = f"R < 0, p < {r['tol']:g}"
        result = "pass" if r["pass"] else f"FAIL (known: {r['known']})" if r.get("known") else "FAIL"
        lines.append(f"| {r['what']} | {r['figure']} | {_fmt(r['paper'])} | {ours} | {r['n']} | {tol} | {result} |")
    return "\n".join(lines)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def reproduce(outdir: str | os.PathLike = "runs/reproduce", quick: bool = False,
              executor: ex.Executor | None = None, workers: int | None = None,
              progress: bool = True, figures: bool = True) -> dict[str, Any]:
    """Run every experiment, write ``results.json`` (and PNGs), return the results dict.

    ``check_outputs`` runs first, so an output that cannot be written fails before any work.
    ``outdir`` (and missing parents) is made only when the first file is written, every file
    atomically; a run that fails or is interrupted before it wrote one leaves no directory.
    """
    budget = QUICK if quick else FULL
    outdir = Path(outdir)
    check_outputs(outdir, figures)
    with _made_dirs_removed_on_failure(outdir):
        executor = executor or ex.ProcessExecutor(workers, progress=progress)
        t0 = time.perf_counter()
        tasks = build_tasks(budget)
        results = executor.map(run_task, tasks, desc=f"simulations ({budget.name})")
        t_sim = time.perf_counter() - t0
        found = analyse(budget, tasks, results, executor)
        entries = found.entries
        rows = [_claim_row(c, entries[c["key"]], quick) for c in CLAIMS if c["key"] in entries]
        paths = save_figures(found, outdir) if figures else []
        elapsed = time.perf_counter() - t0
        doc = {"mode": budget.name, "budget": dataclasses.asdict(budget), "claims": rows,
               "elapsed_seconds": elapsed, "simulation_seconds": t_sim,
               "figures": [p.name for p in paths], **entries}
        write_atomic(outdir / RESULTS, json.dumps(_jsonable(doc), indent=1).encode())
    return doc


def print_report(doc: dict[str, Any], file=sys.stdout) -> None:
    """The claims table plus the informational rows, for the terminal."""
    print(format_table(doc["claims"]), file=file)
    r = doc["period_over_eq4"]
    print(f"\nmeasured period / eq. 4 estimate: {r['value']:.4f} ± {r['stderr']:.4f} (n={r['n']})", file=file)
    print("tau vs loading per step (d=1, H=1000):", file=file)
    for vdt, e in doc["tau_vs_load_step"].items():
        print(f"  v*dt={vdt:>6}  dU/span={e['dU_over_span']:.1e}  tau={e['value']:.3f} ± {e['stderr']:.3f}"
              f"  xmin={e['xmin']}", file=file)
    prof = doc["soft_loglik_ratio_powerlaw_vs_exponential"]["profile"]
    print("soft grains, R (power law vs exponential) by xmin: "
          + ", ".join(f"{p['xmin']}: {p['R']:+.1f}" for p in prof), file=file)
    n_pass = sum(r["pass"] for r in doc["claims"])
    print(f"\n{n_pass}/{len(doc['claims'])} claims pass; {doc['mode']} run took {doc['elapsed_seconds']:.1f} s",
          file=file)
