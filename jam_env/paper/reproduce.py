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

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import require
from ..engine import DragParams

try:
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
except ImportError:
    require("paper", "jam_env.paper.reproduce")  # names the extra if one of its modules is missing
    raise

__all__ = [
    "CLAIMS", "FIG3A_SETS", "FIGURES", "FULL", "QUICK", "AvalancheSizes", "Budget", "Figure", "Findings", "LoadStep",
    "MeanForce", "Period", "PowerSpectrum", "Sawtooth", "SoftGrains", "analyse", "build_tasks", "format_table",
    "print_report", "reproduce", "run_task", "save_figures",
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
    return {"key": claim["key"], "figure": claim["figure"], "what": claim["what"],
            "paper": claim["paper"], "ours": value, "stderr": err, "n": entry.get("n"),
            "tol": tol, "kind": kind, "pass": bool(ok)}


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


def save_figures(found: Findings, outdir: Path) -> list[Path]:
    """One PNG per figure of the paper, in its axes (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for figure in FIGURES:
        if figure.png:
            fig = figure.plot(found, plt)
            path = outdir / figure.png
            fig.tight_layout()
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths


# ------------------------------------------------------------------- report
def _fmt(x: Any, digits: int = 3) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}" if abs(x) < 1e4 else f"{x:.3g}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The claims table as Markdown."""
    lines = ["| claim | fig. | paper | ours ± s.e. | n | tolerance | result |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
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
        lines.append(f"| {r['what']} | {r['figure']} | {_fmt(r['paper'])} | {ours} | {r['n']} | {tol} | "
                     f"{'pass' if r['pass'] else 'FAIL'} |")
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
    """Run every experiment, write ``results.json`` (and PNGs), return the results dict."""
    budget = QUICK if quick else FULL
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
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
    with open(outdir / "results.json", "w") as fh:
        json.dump(_jsonable(doc), fh, indent=1)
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
