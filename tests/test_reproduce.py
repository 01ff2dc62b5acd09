"""``reproduce --quick``: every claim where the model agrees with the paper, within its tolerance.

Quick tolerances are the paper's precision widened by two standard errors of
the quick estimate (``reproduce._claim_row``), the only loosening its smaller
samples need.  The soft-grain likelihood ratio at the power law's KS xmin is
not asserted: that xmin lands either at s = 1 or deep in a sparse tail (see
docs/reproduce.md), so the row is reported but not a pass criterion here.
"""

import json
import math

import pytest

from jam_env.paper.analysis.executors import ProcessExecutor
from jam_env.paper.reproduce import CLAIMS, reproduce

REQUIRED_KEYS = ("mean_force_slope", "period_slope", "psd_tail_exponent", "psd_peak_times_period", "tau",
                 "soft_loglik_ratio_powerlaw_vs_exponential", "critical_nucleation_depth_histogram",
                 "loading_slope_over_K")
NOT_ASSERTED = {c["key"] for c in CLAIMS if c["known"]}  # reported, explained in the docs, not a pass criterion


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    doc = reproduce(out, quick=True, executor=ProcessExecutor(2, progress=False))
    return out, doc


def test_results_json_has_every_key_with_value_error_and_count(quick):
    out, doc = quick
    saved = json.loads((out / "results.json").read_text())
    for key in REQUIRED_KEYS:
        assert key in saved, key
    for key in REQUIRED_KEYS:
        if key == "tau":
            continue
        entry = saved[key]
        assert math.isfinite(entry["value"]) and entry["stderr"] is not None and entry["n"] > 0, key
    assert len(saved["tau"]) == 5
    for entry in saved["tau"].values():
        assert entry["stderr"] > 0 and entry["n"] > 1000
    assert {c["key"] for c in saved["claims"]} == {c["key"] for c in CLAIMS}


def test_figures_are_pngs(quick):
    out, doc = quick
    assert len(doc["figures"]) >= 5
    for name in doc["figures"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("claim", [c for c in CLAIMS if c["key"] not in NOT_ASSERTED], ids=lambda c: c["key"])
def test_quick_claim_within_tolerance(quick, claim):
    _, doc = quick
    row = next(r for r in doc["claims"] if r["key"] == claim["key"])
    if claim["kind"] == "abs":  # the loosening is at most two standard errors
        assert row["tol"] <= claim["tol"] + 2 * row["stderr"] + 1e-12
    assert row["pass"], row


def test_soft_grains_tail_is_exponential_and_stiff_is_power_law(quick):
    _, doc = quick
    profile = doc["soft_loglik_ratio_powerlaw_vs_exponential"]["profile"]
    # Beyond s = 1 (where the branching prefactor lives) the exponential wins.
    assert all(p["R"] < 0 for p in profile if 2 <= p["xmin"] <= 5)
    for entry in doc["tau"].values():
        assert entry["R_vs_exponential"] > 0 and entry["p_vs_exponential"] < 1e-3


def test_finite_load_steps_raise_tau(quick):
    _, doc = quick
    steps = doc["tau_vs_load_step"]
    fine, coarse = steps["1"], steps["100"]
    assert coarse["value"] - fine["value"] > 3 * math.hypot(coarse["stderr"], fine["stderr"])
