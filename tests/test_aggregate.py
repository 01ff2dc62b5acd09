"""Aggregate statistics on inputs whose answers are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from agents.aggregate import iqm, mean_ci, stratified_bootstrap_ci


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm([0, 0, 10, 10, 10, 10, 1000, -1000]) == pytest.approx(7.5)  # 0, 10, 10, 10 survive the trim
    assert iqm([5.0]) == 5.0
    with pytest.raises(ValueError):
        iqm([])


def test_mean_ci_matches_the_t_interval_and_drops_nan():
    m, lo, hi = mean_ci([1.0, 2.0, 3.0, float("nan")])
    # mean 2, s = 1, t_{0.975, 2} = 4.302652729911275, half width t*s/sqrt(3)
    assert m == 2.0 and hi - m == pytest.approx(4.302652729911275 / np.sqrt(3))
    assert lo == pytest.approx(2 * m - hi)
    assert mean_ci([4.0]) == (4.0, 4.0, 4.0)
    assert all(np.isnan(mean_ci([float("nan")])))


def test_stratified_bootstrap_of_constant_scores_is_exact():
    assert stratified_bootstrap_ci({"a": [3.0] * 5, "b": [3.0] * 7}) == (3.0, 3.0, 3.0)


def test_stratified_bootstrap_resamples_within_tasks():
    # Task a always scores 0 and task b always 10: any within-task resample pools to the same
    # set of values, so the mean never moves, while a pooled resample would.
    scores = {"a": [0.0] * 4, "b": [10.0] * 4}
    point, lo, hi = stratified_bootstrap_ci(scores, np.mean, reps=500)
    assert point == lo == hi == 5.0
    point, lo, hi = stratified_bootstrap_ci({"a": np.arange(20.0)}, np.mean, reps=4000, seed=1)
    assert lo < point == 9.5 < hi
    # The percentile interval of the mean of 0..19: standard error sqrt(33.25/20) = 1.29.
    assert hi - lo == pytest.approx(2 * 1.96 * 1.2894, rel=0.1)
    assert stratified_bootstrap_ci({"a": np.arange(20.0)}, np.mean, seed=3) == \
        stratified_bootstrap_ci({"a": np.arange(20.0)}, np.mean, seed=3)
    with pytest.raises(ValueError):
        stratified_bootstrap_ci({})
    with pytest.raises(ValueError):
        stratified_bootstrap_ci({"a": []})


def test_seed_share_on_known_cases():
    from agents.aggregate import seed_share

    strata = [0, 0, 1, 1]
    const = np.array([10.0, 12.0, 20.0, 22.0])
    bound = const + 4.0
    # Every seed half way on every episode: exactly 0.5 whatever is resampled.
    assert seed_share([const + 2.0, const + 2.0], const, bound, strata) == (0.5, 0.5, 0.5)
    # Seeds at shares 0, 0.5 and 1 (the mean over seeds is 0.5); the bootstrap spreads over seeds.
    learned = [const, const + 2.0, const + 4.0]
    point, lo, hi = seed_share(learned, const, bound, strata, statistic=np.mean, reps=4000)
    assert point == 0.5 and 0.0 <= lo < 0.5 < hi <= 1.0
    # Pairing: episodes that differ a lot between media, but a learner a fixed 2 above the constant on
    # each, give an interval of width 0 (an unpaired bootstrap would mix the media's levels).
    assert seed_share([const + 2.0], const, bound, strata, reps=500)[1:] == (0.5, 0.5)
    assert all(np.isnan(x) for x in seed_share([const], const, const, strata))
    with pytest.raises(ValueError, match="seeds x episodes"):
        seed_share(const, const, bound, strata)


def test_stratified_mean_ci_resamples_within_media():
    from agents.aggregate import stratified_mean_ci

    # Each stratum holds one value repeated: resampling within strata cannot move the mean at all.
    values, strata = [1.0, 1.0, 5.0, 5.0, np.nan], ["a", "a", "b", "b", "b"]
    assert stratified_mean_ci(values, strata) == (3.0, 3.0, 3.0)
    # A pooled bootstrap would mix them; a noisy stratum widens the interval around the exact mean.
    m, lo, hi = stratified_mean_ci([0.0, 2.0, 10.0, 10.0], [0, 0, 1, 1], reps=4000)
    assert m == 5.5 and 5.0 <= lo < 5.5 < hi <= 6.0
    assert np.isnan(stratified_mean_ci([np.nan], [0])[0])


def test_paired_share_on_known_cases():
    from agents.aggregate import paired_share

    strata = [0, 0, 1, 1]
    const = np.array([10.0, 12.0, 20.0, 22.0])
    bound = const + 4.0
    # A learner that is always half way: exactly 0.5, whatever the resampling (paired differences are constant).
    assert paired_share(const + 2.0, const, bound, strata) == (0.5, 0.5, 0.5)
    point, lo, hi = paired_share(const + np.array([1.0, 3.0, 2.0, 2.0]), const, bound, strata, reps=4000)
    assert point == 0.5 and lo < 0.5 < hi and 0.25 <= lo and hi <= 0.75
    assert all(np.isnan(x) for x in paired_share(const, const, const, strata))
    with pytest.raises(ValueError, match="paired"):
        paired_share(const, const, bound, [0, 1])


def test_one_episode_per_medium_gets_an_interval_across_media_not_a_zero_width_one():
    """The planner plays one episode in each of 16 media: the bootstrap within each medium had zero width
    (``529.8 [529.8, 529.8]``, a share of ``1.03 [1.03, 1.03]``) whatever the episodes' spread."""
    from agents.aggregate import ci_text, interval_kind, paired_share, stratified_mean_ci

    values, strata = [1.0, 2.0, 4.0, 8.0], [0, 1, 2, 3]
    assert interval_kind(strata) == "across media" and interval_kind([0, 0, 1, 1]) == "within media"
    assert interval_kind([0, 0, 1]) == "across media" and interval_kind([3]) is None
    m, lo, hi = stratified_mean_ci(values, strata)
    assert m == 3.75 and 1.0 <= lo < m < hi <= 8.0
    m, lo, hi = stratified_mean_ci([5.0], [0])  # one episode: no interval at all
    assert m == 5.0 and np.isnan(lo) and np.isnan(hi)
    const = np.array([10.0, 20.0, 30.0, 40.0])
    point, lo, hi = paired_share(const + [1.0, 3.0, 2.0, 2.0], const, const + 4.0, strata)
    assert point == 0.5 and lo < 0.5 < hi
    assert paired_share(const[:1] + 2.0, const[:1], const[:1] + 4.0, [0])[0] == 0.5
    assert all(np.isnan(paired_share(const[:1] + 2.0, const[:1], const[:1] + 4.0, [0])[1:]))
    # Printed: a missing interval says so, a zero width only when exact, never one that rounding made.
    assert ci_text(529.81, float("nan"), float("nan")) == "529.8 (no interval)"
    assert ci_text(3.0, 3.0, 3.0) == "3.0 [exact]"
    assert ci_text(529.812, 529.801, 529.83) == "529.81 [529.80, 529.83]"
    assert ci_text(522.7, 521.9, 523.5) == "522.7 [521.9, 523.5]" and ci_text(None, 1.0, 2.0) == "-"
