"""``agents.variants``: the task variants side by side, on a budget of seconds, and its bad input."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

import jam_env  # noqa: E402
from agents.variants import VARIANTS, main  # noqa: E402


def test_every_registered_id_is_a_variant():
    for task in jam_env.TASK_IDS:
        assert VARIANTS[task][0] == jam_env.TASK_IDS[task]


def test_variants_write_one_table_per_variant(tmp_path):
    out = tmp_path / "v"
    assert main(["--out", str(out), "--variants", "JamDragStroke-v0", "free stop, per distance", "--episodes", "2",
                 "--tune-episodes", "1", "--oracle-horizon", "1"]) == 0
    report = json.loads((out / "variants.json").read_text())
    assert list(report["variants"]) == ["JamDragStroke-v0", "free stop, per distance"]
    text = (out / "variants.md").read_text()
    for name in ("JamDragStroke-v0", "free stop, per distance"):
        controllers = report["variants"][name]["controllers"]
        assert set(controllers) == {"best constant", "threshold rule", "random", "oracle"}
        assert all(len(c["returns"]["values"]) == 2 for c in controllers.values())
        assert f"### {name}" in text
    # the free stop lets the stop travel; the stroke holds it within 50 cells
    stroke = report["variants"]["JamDragStroke-v0"]["controllers"]["random"]["stop_travel"]["values"]
    free = report["variants"]["free stop, per distance"]["controllers"]["random"]["stop_travel"]["values"]
    assert max(free) > max(stroke)


@pytest.mark.parametrize("argv, needle", [(["--variants", "nope"], "unknown variants"),
                                          (["--episodes", "0"], "--episodes"),
                                          (["--oracle-horizon", "-1"], "--oracle-horizon")])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "v"), *argv])
    assert exc.value.code == 2 and needle in capsys.readouterr().err
