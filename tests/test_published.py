"""The README's published figures against a run's (``agents.published``): read from the README, compared at its
precision, the differences printed."""

from __future__ import annotations

from agents.published import README, compare, format_like, main_job_figures, main_job_values, study_figures

FAKE = """# jam_env

`make run` is the main job on `JamDrag-v0`: it trains PPO (one seed, `ppo.yml`'s 1M steps). In the fresh
clone above: PPO 522.7 [521.9, 523.5], best
constant 490.4 [490.3, 490.6], oracle 529.8; PPO's share of the gap 0.84 [0.82, 0.86]. On the busy machine.

### Controllers (`python -m agents.study --out runs/study`: 5 PPO seeds)

| controller | return (95% CI) | share of the gap | slip per spanning (cells) | terminated |
| --- | --- | --- | --- | --- |
| PPO (IQM of 5 seeds, 1M steps each) | **523.2** [522.8, 524.4] | **0.86** [0.83, 0.89] | 0.68 | 1% |
| best single constant (`K = 422`) | 490.1 [489.9, 490.3] | 0 | 0.96 | 0 |

After the table.
"""


def metric(mean, low=None, high=None):
    return {"mean": mean, "ci95": [low, high], "values": [mean]}


def results(ppo=(522.74, 521.9, 523.46)):
    return {"controllers": {"PPO": {"returns": metric(*ppo), "slip_per_spanning": metric(0.681),
                                    "terminated": metric(0.0125)},
                            "best constant": {"returns": metric(490.4, 490.31, 490.6), "terminated": metric(0.0)},
                            "oracle": {"returns": metric(529.81, 529.0, 530.5)}},
            "shares": {"bound": "clairvoyant constant", "PPO": {"point": 0.84, "ci95": [0.82, 0.86]}}}


def test_the_readme_figures_are_read_with_their_lines(tmp_path):
    figures = main_job_figures(FAKE)
    assert [(f.line, f.key, f.text) for f in figures] == [
        (4, ("returns", "PPO"), "522.7 [521.9, 523.5]"), (5, ("returns", "best constant"), "490.4 [490.3, 490.6]"),
        (5, ("returns", "oracle"), "529.8"), (5, ("share", "PPO"), "0.84 [0.82, 0.86]")]
    study = {(f.line, f.key): f.text for f in study_figures(FAKE)}
    assert study == {(11, ("returns", "PPO")): "523.2 [522.8, 524.4]", (11, ("share", "PPO")): "0.86 [0.83, 0.89]",
                     (11, ("slip_per_spanning", "PPO")): "0.68", (11, ("terminated", "PPO")): "1%",
                     (12, ("returns", "best constant")): "490.1 [489.9, 490.3]",
                     (12, ("slip_per_spanning", "best constant")): "0.96",
                     (12, ("terminated", "best constant")): "0"}  # the constant's share is 0 by definition
    # The repository's own README holds both, so that the job's comparison has something to compare.
    text = README.read_text(encoding="utf-8")
    assert {("returns", "PPO"), ("share", "PPO"), ("returns", "best constant")} <= {f.key for f in
                                                                                   main_job_figures(text)}
    assert {("returns", "PPO"), ("returns", "oracle")} <= {f.key for f in study_figures(text)}


def test_a_run_prints_where_it_differs_from_the_readme(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(FAKE)
    assert compare("main", main_job_values(results()), readme=readme) == [
        "README.md, the main job's figures: all 4 match this run"]
    lines = compare("main", main_job_values(results(ppo=(516.2, 508.4, 524.1))), readme=readme,
                    caveat="a smoke run")
    assert lines[0].startswith("README.md, the main job's figures (a smoke run): 1 of 4 differ from this run")
    assert lines[1:] == ["  README.md line 4, PPO return: 522.7 [521.9, 523.5]; this run: 516.2 [508.4, 524.1]"]
    values = main_job_values(results())
    del values[("returns", "oracle")]
    assert compare("main", values, readme=readme)[1] == ("  README.md line 5, oracle return: 529.8; this run "
                                                         "has no such figure")
    assert "nothing compared" in compare("main", values, readme=tmp_path / "missing.md")[0]
    readme.write_text("# nothing quoted\n")
    assert "has no such figures" in compare("study", values, readme=readme)[0]


def test_figures_are_printed_at_the_readme_precision():
    assert format_like("522.7 [521.9, 523.5]", (522.74, 521.9, 523.46)) == "522.7 [521.9, 523.5]"
    assert format_like("1%", 0.0125) == "1%" and format_like("19%", 0.1875) == "19%"
    assert format_like("0.4425", 0.44251) == "0.4425" and format_like("2835", 2834.6) == "2835"
    assert format_like("529.8 [529.8, 529.8]", (529.8, None, None)) == "529.8 [-, -]"


def test_the_main_job_says_when_it_is_not_the_run_the_readme_quotes():
    import argparse

    from agents.main import BUDGETS, readme_caveat

    def args(**changes):
        values = {"smoke": False, "env_kwarg": [], "seed": 0, **{name: full for name, (full, _) in BUDGETS.items()}}
        return argparse.Namespace(**{**values, **changes})

    assert readme_caveat(args()) == ""
    assert readme_caveat(args(timesteps=50_000, seed=1)) == ("not the README's run (--timesteps, --seed): "
                                                             "differences expected")
    assert "a smoke run" in readme_caveat(args(smoke=True, episodes=2))


def test_the_study_compares_its_table_with_ppo_as_the_iqm_over_seeds(tmp_path):
    from agents.published import study_values

    readme = tmp_path / "README.md"
    readme.write_text(FAKE)
    reference = {"controllers": {"best constant": {"returns": metric(490.1, 489.9, 490.3),
                                                   "slip_per_spanning": metric(0.96), "terminated": metric(0.0)}},
                 "shares": {"bound": "clairvoyant constant"}}
    result = {"reference": reference, "ppo_return_iqm": {"point": 523.2, "ci95": [522.8, 524.4]},
              "ppo_share_of_gap": {"bound": "clairvoyant constant", "point": 0.86, "ci95": [0.83, 0.89]},
              "ppo_slip_per_spanning_iqm": {"point": 0.68, "ci95": [0.6, 0.7]},
              "ppo_terminated_iqm": {"point": 0.01, "ci95": [0.0, 0.02]}}
    assert compare("study", study_values(result), readme=readme) == [
        "README.md, the study's table: all 7 match this run"]
    result["ppo_terminated_iqm"]["point"] = 0.031
    assert compare("study", study_values(result), readme=readme)[1] == (
        "  README.md line 11, PPO terminated: 1%; this run: 3%")
