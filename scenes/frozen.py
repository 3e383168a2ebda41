"""Immutable, hashable values of the scenario dataclasses: :class:`FrozenDict`, :func:`freeze`
(plain YAML values -> frozen) and :func:`thaw` (back to plain dicts and lists)."""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["FrozenDict", "freeze", "thaw"]


class FrozenDict(Mapping):
    """Immutable, hashable mapping (YAML mappings inside the frozen dataclasses)."""

    __slots__ = ("_d", "_h")

    def __init__(self, *args, **kwargs):
        self._d = dict(*args, **kwargs)
        self._h = None

    def __getitem__(self, key):
        return self._d[key]

    def __iter__(self):
        return iter(self._d)

    def __len__(self):
        return len(self._d)

    def __hash__(self):
        if self._h is None:
            self._h = hash(tuple(sorted(self._d.items(), key=lambda kv: kv[0])))
        return self._h

    def __eq__(self, other):
        if isinstance(other, Mapping):
            return dict(self._d) == dict(other)
        return NotImplemented

    def __repr__(self):
        return f"FrozenDict({self._d!r})"


def freeze(value, depth=0):
    if depth > 50:
        raise RecursionError
    if isinstance(value, dict):
        return FrozenDict({k: freeze(v, depth + 1) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v, depth + 1) for v in value)
    return value


def thaw(value):
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value
