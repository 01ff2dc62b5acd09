"""Scenes the tests share."""

#: A small, quick task scene (40 springs, 8-decision history) for API and vector-env tests.
SHORT = dict(history_length=8, params={"H": 40})
