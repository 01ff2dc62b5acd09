"""The 0.2 import paths still work for one release, warn, and are the new modules themselves."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from jam_env._compat import MOVED

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import importlib, json, pickle, sys, warnings
import jam_env
from jam_env._compat import MOVED
out = {}
for old, new in MOVED.items():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exec(f"import {old}")  # an import statement, as users write it
        module = sys.modules[old]
    deprecations = [w for w in caught if issubclass(w.category, DeprecationWarning) and old in str(w.message)]
    out[old] = {"same": module is importlib.import_module(new), "warned": len(deprecations),
                "blamed": [w.filename for w in deprecations]}
# from-imports of names through an old path, and a pickle made with an old entry point
with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    from jam_env.env import JamDragEnv as OldEnv
    from jam_env.physics.simulator import Simulator as OldSimulator
out["names"] = OldEnv is jam_env.JamDragEnv and OldSimulator is jam_env.Simulator
sim = jam_env.Simulator(jam_env.DragParams(d=1, H=10), seed=3)
out["pickle"] = pickle.loads(pickle.dumps(sim)).force == sim.force
print(json.dumps(out))
"""


def test_every_old_path_warns_and_is_the_new_module():
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.splitlines()[-1])
    assert out.pop("names") and out.pop("pickle")
    assert set(out) == set(MOVED)
    for old, row in out.items():
        assert row["same"], f"{old} is not {MOVED[old]}"
        assert row["warned"] == 1, f"{old}: {row['warned']} deprecation warnings"
        # The warning names the importing code, not importlib or jam_env itself.
        assert row["blamed"] == ["<string>"], f"{old}: warning attributed to {row['blamed']}"


def test_new_paths_import_without_warnings():
    code = ("import warnings; warnings.simplefilter('error')\n"
            "import jam_env, jam_env.engine.batch, jam_env.task.vector, jam_env.task.render, jam_env.task.sb3, "
            "jam_env.paper.reproduce, jam_env.paper.experiment, jam_env.paper.figures, "
            "jam_env.paper.analysis.executors\nprint('ok')")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr


def test_moved_table_names_real_modules():
    for new in MOVED.values():
        assert (ROOT / Path(*new.split("."))).with_suffix(".py").exists() or (ROOT / Path(*new.split("."))).is_dir()
    assert all(isinstance(old, str) and isinstance(new, str) for old, new in MOVED.items())  # plain strings only
