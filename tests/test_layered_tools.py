"""``agents.layered``: the change-over at a layer boundary (docs/model.md, "A layered bed")."""

from __future__ import annotations

import json

import pytest

from agents import layered
from jam_env import DragParams


def test_a_soft_holder_crosses_at_once_and_a_stiff_one_spring_by_spring():
    params = DragParams.paper(H=30)
    soft = layered.changeover(params, K=0.02 * params.k_t, k0_new=3.0, seeds=3)
    # Below K ~ 0.35 k_t every cycle ends in a spanning avalanche: the whole bed joins the new layer at once.
    assert soft.half == soft.most
    assert soft.most_spread[1] > soft.most_spread[0]  # where in its cycle the boundary falls differs by seed
    stiff = layered.changeover(params, K=2.0 * params.k_t, k0_new=3.0, seeds=3)
    # No avalanche spans: springs join as they fail, within about one failure window (g1 - f0)/k0 = 0.2 cells.
    assert stiff.half < stiff.most <= 0.25
    assert soft.most > stiff.most


def test_the_command_writes_its_table(tmp_path, capsys):
    assert layered.main(["--out", str(tmp_path / "out"), "--H", "12", "--K", "300", "--k0-new", "0.5",
                         "--seeds", "2"]) == 0
    rows = json.loads((tmp_path / "out" / "changeover.json").read_text())
    assert [(r["K"], r["k0_new"], r["seeds"]) for r in rows] == [(300.0, 0.5, 2)]
    table = (tmp_path / "out" / "changeover.md").read_text()
    assert f"| 300 | {300 / DragParams.paper(H=12).k_t:.3g} | 0.5 | {rows[0]['half']:.3f}" in table


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--k0-new", "1"], ["--K", "-3"]])
def test_bad_arguments_exit_2(argv, tmp_path):
    with pytest.raises(SystemExit) as err:
        layered.main(["--out", str(tmp_path)] + argv)
    assert err.value.code == 2
