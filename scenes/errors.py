"""The one error type of scenario files: :class:`ScenarioError` (a ``ValueError`` naming the YAML path)."""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """Invalid scenario file. ``path`` is the dotted YAML path of the offending key."""

    def __init__(self, path, message):
        self.path = path
        self.reason = message
        super().__init__(f"{path}: {message}" if path else message)
