"""Argument checks shared by the agents' command-line tools: one clear line and exit 2, before any work."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import jam_env
from jam_env._files import write_atomic
from jam_env.cli import output_dir_problem

from .envs import task_config


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings to env kwargs; values parsed as JSON when possible (``decision_time=5``)."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise SystemExit(f"--env-kwarg expects KEY=VALUE; got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


def check_positive(parser: argparse.ArgumentParser, args: argparse.Namespace, flags: Iterable[str]) -> None:
    """Every ``args.<flag>`` must be at least 1."""
    for flag in flags:
        value = getattr(args, flag)
        if value is not None and value < 1:
            parser.error(f"--{flag.replace('_', '-')} must be at least 1; got {value}")


def check_out_dir(parser: argparse.ArgumentParser, value: str) -> Path:
    """``--out`` must be a directory or a path that can be created (missing parents too; the tool creates them)."""
    out = Path(value)
    if not value:
        parser.error("--out must be a directory path; got an empty string")
    problem = output_dir_problem(out)
    if problem:
        parser.error(f"--out: {problem}")
    return out


def task_env_kwargs(parser: argparse.ArgumentParser, task: str, overrides: list[str],
                    controls: Iterable[str]) -> dict[str, Any]:
    """The registered task's keyword arguments with ``--env-kwarg`` overrides, checked for every control."""
    if task not in jam_env.TASK_IDS:
        parser.error(f"--task must be one of {sorted(jam_env.TASK_IDS)}; got {task!r}")
    env_kwargs = {**jam_env.TASK_IDS[task], **parse_env_overrides(overrides)}
    for control in controls:
        try:
            task_config({**env_kwargs, "control": control})
        except ValueError as err:
            parser.error(f"--env-kwarg: {err}")
    return env_kwargs


SETTINGS_FILE = "settings.json"


def write_json_atomic(path: Path, data: Any, indent: int | None = None) -> None:
    """Write ``data`` as JSON to a temporary file in the same directory, then rename it over ``path``."""
    write_atomic(Path(path), json.dumps(data, indent=indent).encode())


def claim_results_dir(out: Path, settings: dict[str, Any], keys: Sequence[str], what: str,
                      error: type[ValueError]) -> None:
    """Make ``out`` the results directory of ``settings``, or raise ``error`` without touching it.

    A directory holding ``settings.json`` is resumed only if the ``keys`` of its settings match;
    an unreadable or foreign one, a file, or a non-empty directory without settings is refused.
    ``what`` names the kind of directory in the messages ("study", "benchmark").
    """
    path = out / SETTINGS_FILE
    if path.exists():
        try:
            saved = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise error(f"{path} is not readable JSON ({err}); use a new --out") from None
        if not isinstance(saved, dict):
            raise error(f"{path} does not hold {what} settings: not a {what} directory")
        differing = [k for k in keys if saved.get(k) != settings.get(k)]
        if differing:
            raise error(f"{out} was made for other settings ({', '.join(differing)} differ); use a new --out")
    elif out.exists() and not out.is_dir():
        raise error(f"--out {out} is a file")
    elif out.exists() and any(out.iterdir()):
        raise error(f"{out} is not empty and holds no {SETTINGS_FILE}: not a {what} directory")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, settings)
