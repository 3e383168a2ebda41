"""The scenario schema's machinery, public for every package that declares YAML sections.

A section is a frozen dataclass whose fields are declared with :func:`spec_field` (documentation,
kind, unit, range and ``choices`` in the field's metadata). :func:`parse_spec` validates a plain
mapping (parsed YAML) into such a dataclass, raising :class:`scenes.errors.ScenarioError` whose
message starts with the dotted YAML path of the offending key; unknown keys are refused naming
the key. :func:`spec_to_dict` writes it back (YAML-ready), :func:`replace_spec` changes keys of a
parsed section through the same validation, and :func:`iter_schema` lists every key (docs, tests).

A section may define ``_check(self, path, raw)`` for rules across its keys; it runs after the
keys are parsed. A key's rule is declared once, in its :func:`spec_field`; Python callers that
build options without YAML are held to the same rule by :func:`check_value` (one value) and
:func:`check_fields` (every key of a section instance, e.g. in its ``__post_init__``). ``scenes`` declares the world's sections (:mod:`scenes.scenario`); ``planner``
declares its own beside the options they fill.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import MISSING

from field.limits import MAX_COORDINATE

from .errors import ScenarioError
from .frozen import freeze as _freeze
from .frozen import thaw as _thaw
from .tolerances import MAX_BOXES

__all__ = ["spec_field", "parse_spec", "spec_to_dict", "replace_spec", "iter_schema", "schema_table", "number",
           "type_name", "check_value", "check_fields", "KINDS"]

#: Value kinds of :func:`spec_field`: ``spec`` is a nested section (``spec=`` its dataclass).
KINDS = ("str", "int", "float", "bool", "path", "dir", "vec3", "vec4", "mat4", "mat34", "mapping", "boxes", "spec")

_MAX_INT = 2**63 - 1

#: Range metadata of one coordinate (m): within +-MAX_COORDINATE.
_COORD = dict(gt=None, ge=-MAX_COORDINATE, lt=None, le=MAX_COORDINATE)


def spec_field(default=MISSING, *, doc, kind, unit=None, nullable=False, choices=None, gt=None, ge=None, lt=None,
       le=None, spec=None, required=False):
    """A dataclass field with its schema: ``kind`` is one of :data:`KINDS` (``spec``: the nested
    dataclass ``spec``); ``choices`` (str) the allowed names, taken from the registry that
    implements them; ``gt``/``ge``/``lt``/``le`` the bounds of a number (each coordinate of a
    vector); ``required`` (spec) no default section."""
    meta = dict(doc=doc, kind=kind, unit=unit, nullable=nullable, choices=choices, gt=gt, ge=ge, lt=lt, le=le,
                spec=spec)
    if kind == "spec":
        if required:
            return dataclasses.field(metadata=meta)
        return dataclasses.field(default_factory=spec, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def type_name(value):
    """YAML-ish name of a value's type (``null`` for None), for messages."""
    return "null" if value is None else type(value).__name__


def number(path, value):
    """``value`` as a finite float, or ``ScenarioError`` naming ``path`` (strings such as ``1e-6``
    are numbers: PyYAML reads them as strings)."""
    if isinstance(value, bool) or value is None:
        raise ScenarioError(path, f"expected a number, got {type_name(value)} {value!r}")
    if isinstance(value, str):  # PyYAML reads 1e-6 (no dot) as a string
        try:
            value = float(value)
        except ValueError:
            raise ScenarioError(path, f"expected a number, got str {value!r}") from None
    if not isinstance(value, (int, float)):
        raise ScenarioError(path, f"expected a number, got {type_name(value)} {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise ScenarioError(path, f"number too large: {value!r}") from None
    if not math.isfinite(v):
        raise ScenarioError(path, f"must be finite, got {value!r}")
    return v


def _check_range(path, v, m):
    if m["gt"] is not None and not v > m["gt"]:
        raise ScenarioError(path, f"must be > {m['gt']}, got {v!r}")
    if m["ge"] is not None and not v >= m["ge"]:
        raise ScenarioError(path, f"must be >= {m['ge']}, got {v!r}")
    if m["lt"] is not None and not v < m["lt"]:
        raise ScenarioError(path, f"must be < {m['lt']}, got {v!r}")
    if m["le"] is not None and not v <= m["le"]:
        raise ScenarioError(path, f"must be <= {m['le']}, got {v!r}")



def _vector(path, value, n):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ScenarioError(path, f"expected a list of {n} numbers, got {type_name(value)} {value!r}")
    return tuple(number(f"{path}[{i}]", v) for i, v in enumerate(value))


def _resolved_path(path, value, base_dir, folder):
    """The absolute path of an existing file (``folder``: folder) named by ``value``, relative to
    ``base_dir``; ``ScenarioError`` naming ``path`` otherwise."""
    what = "folder" if folder else "file"
    if not isinstance(value, str) or not value:
        raise ScenarioError(path, f"expected a {what} path string, got {type_name(value)} {value!r}")
    p = os.path.expanduser(value)
    if not os.path.isabs(p):
        p = os.path.join(base_dir, p)
    p = os.path.normpath(os.path.abspath(p))
    if not (os.path.isdir(p) if folder else os.path.isfile(p)):
        raise ScenarioError(path, f"{what} not found: {value!r} (resolved to {p})")
    return p


def _parse_value(path, value, m, base_dir):
    kind = m["kind"]
    if value is None:
        if m["nullable"]:
            return None
        raise ScenarioError(path, "must not be null")
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ScenarioError(path, f"expected a non-empty string, got {type_name(value)} {value!r}")
        if m["choices"] is not None and value not in m["choices"]:
            raise ScenarioError(path, f"expected one of {list(m['choices'])}, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(path, f"expected true or false, got {type_name(value)} {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(path, f"expected an integer, got {type_name(value)} {value!r}")
        if abs(value) > _MAX_INT:
            raise ScenarioError(path, f"integer too large: {value!r}")
        _check_range(path, value, m)
        return value
    if kind == "float":
        v = number(path, value)
        _check_range(path, v, m)
        return v
    if kind in ("vec3", "vec4"):
        vec = _vector(path, value, 3 if kind == "vec3" else 4)
        for i, v in enumerate(vec):
            _check_range(f"{path}[{i}]", v, m)
        return vec
    if kind == "mat4":
        if not isinstance(value, (list, tuple)) or len(value) != 4:
            raise ScenarioError(path, f"expected a 4x4 list of lists, got {type_name(value)} {value!r}")
        return tuple(_vector(f"{path}[{i}]", row, 4) for i, row in enumerate(value))
    if kind == "mat34":  # 3 rows [A | t] (the last row 0 0 0 1 implied) or 4 rows; kept as 4x4
        if not isinstance(value, (list, tuple)) or len(value) not in (3, 4):
            raise ScenarioError(path, f"expected a 3x4 or 4x4 list of lists, got {type_name(value)} {value!r}")
        rows = tuple(_vector(f"{path}[{i}]", row, 4) for i, row in enumerate(value))
        return rows if len(rows) == 4 else rows + ((0.0, 0.0, 0.0, 1.0),)
    if kind in ("path", "dir"):
        return _resolved_path(path, value, base_dir, kind == "dir")
    if kind == "mapping":
        if not isinstance(value, dict):
            raise ScenarioError(path, f"expected a mapping, got {type_name(value)} {value!r}")
        for k in value:
            if not isinstance(k, str):
                raise ScenarioError(f"{path}.{k}", f"keys must be strings, got {type_name(k)}")
        try:
            return _freeze(value)
        except (RecursionError, TypeError):
            raise ScenarioError(path, "nested too deeply or not hashable (recursive YAML alias?)") from None
    if kind == "boxes":
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(path, f"expected a list of [lower, upper] pairs, got {type_name(value)}")
        if len(value) > MAX_BOXES:
            raise ScenarioError(path, f"at most {MAX_BOXES} boxes, got {len(value)}")
        out = []
        for i, pair in enumerate(value):
            if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                raise ScenarioError(f"{path}[{i}]", f"expected [lower, upper] (two lists of 3 numbers), got {pair!r}")
            lo = _vector(f"{path}[{i}][0]", pair[0], 3)
            hi = _vector(f"{path}[{i}][1]", pair[1], 3)
            for j, corner in enumerate((lo, hi)):
                for a, v in enumerate(corner):
                    _check_range(f"{path}[{i}][{j}][{a}]", v, _COORD)
            if not all(h > lo_ for lo_, h in zip(lo, hi)):
                raise ScenarioError(f"{path}[{i}]", f"upper must exceed lower on every axis, got {lo} {hi}")
            out.append((lo, hi))
        return tuple(out)
    raise AssertionError(kind)  # pragma: no cover - schema bug


#: Kinds :func:`check_value` accepts from Python callers (no file paths: those are resolved by
#: the YAML loader against the scenario's folder).
_PYTHON_KINDS = ("str", "int", "float", "bool", "vec3", "vec4", "mat4", "mat34", "mapping", "boxes")


def check_value(path, value, m):
    """Check a Python ``value`` against the rule ``m`` (a :func:`spec_field`'s metadata) of the
    key ``path``, as the YAML's value would be checked; :class:`ScenarioError` (a ``ValueError``)
    naming ``path`` otherwise. numpy scalars count as the Python numbers they hold; a number
    given as a string is refused (only YAML reads ``1e-6`` as one)."""
    if m["kind"] not in _PYTHON_KINDS:
        raise AssertionError(f"check_value: kind {m['kind']!r} is the YAML loader's")  # pragma: no cover
    if hasattr(value, "dtype") and getattr(value, "shape", None) == ():  # numpy scalar
        value = value.item()
    if m["kind"] in ("int", "float") and isinstance(value, str):
        raise ScenarioError(path, f"expected a number, got str {value!r}")
    _parse_value(path, value, m, ".")


def check_fields(obj, path):
    """:func:`check_value` of every key of the section instance ``obj`` (nested sections are
    checked by their own construction); ``path`` is the section's dotted YAML path."""
    for f in dataclasses.fields(obj):
        if f.metadata and f.metadata["kind"] != "spec":
            check_value(f"{path}.{f.name}" if path else f.name, getattr(obj, f.name), f.metadata)


def parse_spec(cls, data, path, base_dir):
    """Validate ``data`` (a mapping or None: every default) into the section dataclass ``cls``.

    ``path`` is the section's dotted YAML path ("" at the top level), ``base_dir`` the folder
    relative file paths resolve against. Raises :class:`ScenarioError` naming the key.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(path, f"expected a mapping, got {type_name(data)} {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and f.metadata}
    for key in data:
        if key not in fields:
            raise ScenarioError(f"{path}.{key}" if path else str(key),
                                f"unknown key; expected one of {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        m = f.metadata
        if name not in data:
            if f.default is MISSING and f.default_factory is MISSING:  # required
                raise ScenarioError(sub, "required key is missing")
            if m["kind"] == "spec":
                kwargs[name] = parse_spec(m["spec"], None, sub, base_dir)
            continue
        if m["kind"] == "spec":
            kwargs[name] = parse_spec(m["spec"], data[name], sub, base_dir)
        else:
            kwargs[name] = _parse_value(sub, data[name], m, base_dir)
    obj = cls(**kwargs)
    check = getattr(obj, "_check", None)
    if check is not None:
        check(path, data)
    return obj


def dump_value(value, m, relative_to):
    if value is None:
        return None
    kind = m["kind"]
    if kind in ("path", "dir"):
        if relative_to is not None:
            rel = os.path.relpath(value, relative_to)
            return rel if not rel.startswith("..") else value
        return value
    if kind in ("vec3", "vec4", "mat4", "mat34", "boxes", "mapping"):
        return _thaw(value)
    return value


def spec_to_dict(obj, relative_to=None):
    """Plain dict (YAML-ready) of a parsed section, every key present; file paths relative to
    the folder ``relative_to`` when they lie inside it (else absolute)."""
    out = {}
    for f in dataclasses.fields(obj):
        if not f.metadata:
            continue
        v = getattr(obj, f.name)
        out[f.name] = spec_to_dict(v, relative_to) if f.metadata["kind"] == "spec" else dump_value(v, f.metadata, relative_to)
    return out


def replace_spec(obj, changes, path, base_dir="."):
    """A copy of the parsed section ``obj`` with the keys ``changes`` (a mapping), validated as
    the YAML would be (:class:`ScenarioError` naming ``path.key``)."""
    data = spec_to_dict(obj)
    data.update(changes)
    return parse_spec(type(obj), data, path, base_dir)


def iter_schema(cls, prefix=""):
    """Yield ``(dotted_key, metadata, default)`` for every YAML key of the section dataclass
    ``cls`` and its nested sections (docs, tests)."""
    for f in dataclasses.fields(cls):
        if not f.metadata:
            continue
        key = f"{prefix}{f.name}"
        m = f.metadata
        if m["kind"] == "spec":
            yield key, m, None
            yield from iter_schema(m["spec"], key + ".")
        else:
            yield key, m, f.default


# --------------------------------------------------------------------------- documentation
_KIND_TEXT = {"str": "string", "int": "integer", "float": "number", "bool": "bool", "path": "file path",
              "dir": "folder path", "vec3": "[x, y, z]", "vec4": "[w, x, y, z]", "mat4": "4x4 list", "mat34": "3x4 or 4x4 list",
              "mapping": "mapping", "boxes": "list of boxes"}


def _type_text(m):
    if m["choices"] is not None:
        text = " \\| ".join(f"`{c}`" for c in m["choices"])
    else:
        text = _KIND_TEXT[m["kind"]]
    if m["nullable"]:
        text += " or null"
    bounds = [f"{op} {m[k]}" for k, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")) if m[k] is not None]
    return text + (f" ({', '.join(bounds)})" if bounds else "")


def _default_text(f):
    if f.default is MISSING and f.default_factory is MISSING:
        return "required"
    return f"`{json.dumps(_thaw(f.default))}`"


def schema_table(cls):
    """The markdown table of every YAML key of the section dataclass ``cls`` (key, type and
    range, unit, default, meaning), a bold row per nested section: the "Keys" table of
    ``scenes/README.md`` is this table of the planner's scenario (``docs/gen_schema_table.py``)."""
    rows = ["| key | type (range) | unit | default | meaning |", "|---|---|---|---|---|"]

    def walk(c, prefix):
        for f in dataclasses.fields(c):
            m = f.metadata
            if not m:
                continue
            key = f"{prefix}{f.name}"
            doc = m["doc"].replace("|", "\\|")
            if m["kind"] == "spec":
                rows.append(f"| **{key}** | section | | | {doc} |")
                walk(m["spec"], key + ".")
            else:
                rows.append(f"| `{key}` | {_type_text(m)} | {m['unit'] or ''} | {_default_text(f)} | {doc} |")

    walk(cls, "")
    return "\n".join(rows) + "\n"
