"""Study files: a :class:`mjx_legs.study.spec.Study` read from TOML (primary) or JSON, and written.

:func:`load` reads a file, :func:`loads` text, :func:`from_dict` plain data; each validates the
study (:func:`mjx_legs.study.validation.validate`) before it returns it, and an unknown key is
answered with its new name, a close name or the allowed keys. :func:`to_dict` and
:func:`to_json` write a study back with every field, defaults included; the canonical JSON
(sorted keys) is stored in result files and hashed for chunk keys
(:mod:`mjx_legs.study.provenance`). Each value is read and written by its declaration
(:func:`mjx_legs.study.schema.load`, :func:`mjx_legs.study.schema.dump`).

Example study file (``sweeps/amputation.toml``)::

    name = "amputation"
    robots = [4, 6, 8, 20]
    seconds = 30.0

    [[group]]
    name = "random"
    trials = 500
    amputation = "random"        # or "all", "none", or a list ["L1,R3", "L2"]
    amputation_time = 15.0
    amputation_mode = "lift"     # or "fix"

Top-level keys are the fields of :class:`mjx_legs.study.spec.Study`, ``[[group]]`` tables the
fields of :class:`mjx_legs.study.spec.Group` (each field's help, unit and range:
``mjx-legs study --help``); any other key is an error.
"""

from __future__ import annotations

import difflib
import json
import pathlib
import tomllib
from collections.abc import Mapping

from mjx_legs.study import schema
from mjx_legs.study.schema import StudyError
from mjx_legs.study.spec import Group, Study
from mjx_legs.study.validation import validate


def load(path: str | pathlib.Path) -> Study:
    """Read and validate a study file (``.toml``, or ``.json``)."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise StudyError(f"{path}: cannot read the study file ({e.strerror or e})") from None
    fmt = "json" if path.suffix.lower() == ".json" else "toml"
    return loads(text, fmt=fmt, source=str(path))


def loads(text: str, fmt: str = "toml", source: str = "<study>") -> Study:
    """Parse and validate a study from TOML or JSON text."""
    try:
        data = json.loads(text) if fmt == "json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise StudyError(f"{source}: malformed {fmt.upper()}: {e}") from None
    return from_dict(data, source)


def from_dict(data: Mapping, source: str = "<study>") -> Study:
    """Build and validate a :class:`Study` from plain data (TOML/JSON layout: ``group`` list)."""
    if not isinstance(data, Mapping):
        raise StudyError(f"{source}: a study must be a table of keys, got {type(data).__name__}")
    data = dict(data)
    groups = data.pop("group", None)
    if "groups" in data:
        raise StudyError(f"{source}: unknown key 'groups'; write each group as a [[group]] table")
    top = _values(data, Study, source)
    if not isinstance(groups, list) or not groups:
        raise StudyError(
            f"{source}: group = {groups!r}: a study needs at least one [[group]] table"
        )
    parsed = []
    for i, g in enumerate(groups):
        where = f"{source}: group[{i}]"
        if not isinstance(g, Mapping):
            raise StudyError(f"{where}: must be a table of keys, got {g!r}")
        parsed.append(Group(**_values(g, Group, where)))
    if "name" not in top:
        raise StudyError(f"{source}: name is missing; give the study a name (file-name safe)")
    return validate(Study(groups=tuple(parsed), **top), source)


def _values(data: Mapping, cls, where: str) -> dict:
    """The fields of ``cls`` in ``data``, read by their declarations; unknown keys fail."""
    declared = dict(schema.fields(cls))
    out = {}
    for key, value in data.items():
        if key not in declared:
            raise StudyError(f"{where}: unknown key {key!r}; " + _suggest(key, cls))
        out[key] = schema.load(declared[key], value, where)
    return out


def _suggest(key: str, cls) -> str:
    """What to write instead of an unknown key: its new name, a close name, the allowed keys."""
    declared = schema.fields(cls)
    for name, m in declared:
        if key in m.formerly:
            return f"it is now {name!r}"
    allowed = [n for n, _ in declared]
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"{hint}allowed keys: {', '.join(allowed)}"


def to_dict(study: Study) -> dict:
    """Plain data (TOML/JSON layout) with every field, defaults included."""

    def fields(obj, cls):
        return {n: schema.dump(m, getattr(obj, n)) for n, m in schema.fields(cls)}

    return fields(study, Study) | {"group": [fields(g, Group) for g in study.groups]}


def to_json(study: Study) -> str:
    """Canonical JSON text (sorted keys): stored in result files and hashed for chunk keys."""
    return json.dumps(to_dict(study), sort_keys=True, separators=(",", ":"))
