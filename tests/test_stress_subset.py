"""The fast part of the stress suite (``benchmarks/stress.py --quick``) in the normal tests.

Long runs of 2*10^4 and 2*10^3 sawtooth cycles, the reduced grid of extreme
cells and every degenerate case.  Timing-based checks (bounded work per step)
stay in the benchmark script; here every cell must still have a measured time.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from jam_env import DragParams, Simulator

ROOT = Path(__file__).resolve().parents[1]


def load_stress():
    spec = importlib.util.spec_from_file_location("jam_stress", ROOT / "benchmarks" / "stress.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses need the module registered
    spec.loader.exec_module(module)
    return module


stress = load_stress()
_LONG_RUN = stress.long_run


@pytest.fixture(scope="module")
def report():
    return stress.run(quick=True, seed=0, progress=False, check_work=False, log=lambda _: None)


def test_quick_suite_has_no_failures_and_no_non_finite_values(report):
    assert report.failures == []
    assert report.non_finite == 0
    assert report.worst_drift <= stress.DRIFT_TOL


def test_long_runs_are_long_stationary_and_checked(report):
    assert [r.label for r in report.long_runs] == ["d=1 H=100", "d=1 H=1000 (paper)"]
    for r in report.long_runs:
        assert r.cycles >= r.target_cycles
        assert r.checkpoints >= 10 * r.batches
        assert r.stationary, (r.period_p, r.force_p)
        # decile means agree with the overall mean to well under a percent
        assert np.max(np.abs(np.array(r.period_deciles) / r.period_mean - 1)) < 0.02
        assert np.max(np.abs(np.array(r.force_deciles) / r.force_mean - 1)) < 0.002
        # the period is of the order of eq. 4's estimate, T ~ k_t (g1-g0)/(k0 K v)
        assert 0.2 < r.period_mean / r.params.period_estimate() < 1.0


def test_every_extreme_cell_finishes_finite_and_timed(report):
    labels = [c.label for c in report.cells]
    assert len(labels) == len(set(labels)) >= 20
    for cell in report.cells:
        assert cell.ok, (cell.label, cell.failures)
        assert math.isfinite(cell.seconds) and cell.seconds > 0, cell.label
        assert cell.steps > 0 and cell.calls > 0
        assert cell.resets <= cell.avalanches * cell.params.n_springs
        assert cell.spanning <= cell.avalanches <= cell.steps
    # the grid does reach the regime where every spring fails every step, on the largest scene
    all_fail = [c for c in report.cells if c.params.n_springs == 10**5 and c.resets == c.steps * 10**5]
    assert all_fail and all(c.spanning == c.steps for c in all_fail)


def test_cells_at_the_float_limits_are_refused_with_the_reason(report):
    assert len(report.refused) == len(stress.REFUSED_CELLS) >= 4
    for cell in report.refused:
        assert not cell.reason.startswith("**"), cell.label
        assert "must" in cell.reason and "from" in cell.reason, cell.reason


def test_the_rl_task_verdict_is_recorded_for_every_cell(report):
    verdicts = {c.label: c.env for c in report.cells}
    assert verdicts["base d=1 H=100"] == "accepted"
    assert verdicts["g1-g0=1e-12"].startswith("refused: needs") and "max_substeps" in verdicts["g1-g0=1e-12"]
    assert all(v == "accepted" or v.startswith("refused: ") for v in verdicts.values())


def test_every_degenerate_case_behaves_as_documented(report):
    names = {c.name for c in report.cases}
    assert names == {"g1 == g0 > f0", "v = 0", "H = 1, d = 1", "d = 1", "g0 < f0", "K, v jumps"}
    for case in report.cases:
        assert case.ok, (case.name, case.failures)


def test_every_long_env_call_is_split_and_every_absurd_setting_refused(report):
    assert [c.label for c in report.long_calls] == ["reset with a long burn-in", "vector reset", "vector step",
                                                    "single decision"]
    for call in report.long_calls:
        assert call.ok and call.calls >= 2 and call.estimate > 1e7, call  # more than one call's worth
        assert 0 < call.longest <= call.seconds
    assert len(report.absurd) == len(stress.ABSURD_SETTINGS)
    for setting in report.absurd:
        assert not setting.reason.startswith("**") and "estimated" in setting.reason, setting
        assert setting.seconds < 5.0  # up front, before the work


def test_checker_catches_a_broken_invariant():
    """The stress checks can fail: a simulator whose kept force is off is reported."""
    sim = Simulator(DragParams(H=20), seed=1)
    sim.advance(500)
    checker = stress.Checker(sim, roundtrip=False)
    checker.checkpoint()
    assert checker.failures == []
    sim._state.fstate[1] *= 1 + 1e-6  # corrupt the kept force anchor
    checker.checkpoint()
    assert checker.worst_drift > stress.DRIFT_TOL and any("drift" in f for f in checker.failures)


def test_decile_anova_flags_a_trend():
    rng = np.random.default_rng(0)
    flat = rng.normal(size=(10, 20))
    trend = flat + np.linspace(0, 3, 10)[:, None]
    assert stress.decile_anova(flat)[1] > 1e-3
    assert stress.decile_anova(trend)[1] < 1e-6


def test_script_writes_markdown(tmp_path, monkeypatch):
    out = tmp_path / "report.md"
    monkeypatch.setattr(stress, "extreme_cells", lambda quick: [("base d=1 H=100", {})])
    monkeypatch.setattr(stress, "long_run", _tiny_long_run)
    code = stress.main(["--quick", "--no-progress", "--out", str(out)])
    text = out.read_text()
    assert code == 0
    assert text.startswith("# Stress report") and "Worst force drift" in text and "| base d=1 H=100 |" in text


def _tiny_long_run(label, params, cycles, seed, batches=20, progress=True):
    return _LONG_RUN(label, params.replace(H=20), 400, seed, batches=4, progress=False)
