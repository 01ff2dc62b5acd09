"""Scenes the tests share."""

from jam_env import CONTROLS, TASK_IDS

#: A small, quick task scene (40 springs, 8-decision history) for API and vector-env tests.
SHORT = dict(history_length=8, params={"H": 40})

#: Every registered task id with every control the API tests play it under.
TASK_CONTROLS = [(task, control) for task in TASK_IDS for control in CONTROLS]
