"""Scenes the tests share."""

#: A small, quick task scene (40 springs, 8-decision history) for API and vector-env tests.
SHORT = dict(history_length=8, params={"H": 40})

#: Every registered task id with the controls the API tests play it under (``JamDrag-v0`` holds the
#: cylinder in a workspace that the scene's own K = 1 of velocity control cannot keep it in).
TASK_CONTROLS = [("JamDrag-v0", "stiffness"), ("JamDrag-v0", "both"), ("JamDragStroke-v0", "stiffness"),
                 ("JamDragStroke-v0", "velocity"), ("JamDragStroke-v0", "both"), ("JamDragFreeStop-v0", "stiffness")]
