"""The parameter schema: how a study parameter is declared, checked, read, written and offered.

Every parameter of a study is ONE field of :class:`mjx_legs.study.spec.Study` (the whole study)
or :class:`mjx_legs.study.spec.Group` (a group of trials), declared with :func:`param`: its
default, unit, allowed values, kind and help text. Everything else is derived from those
declarations:

- validation: :func:`check` is the one checker of a single value (type, finiteness, range,
  choices, or the field's own ``check``, :mod:`mjx_legs.study.values`); the few rules that
  relate several fields are named functions in :mod:`mjx_legs.study.validation` (``RULES``).
  Every error names the field, the value and what is allowed (:class:`Invalid`, raised as
  :class:`StudyError` by the validation);
- plain data: :func:`dump` and :func:`load` turn values into TOML/JSON data and back
  (``studyfile.to_dict``/``from_dict``; the canonical JSON is hashed into chunk keys);
- the command line: :mod:`mjx_legs.study.options` adds one option per field, ``--b-slow`` for
  ``b_slow`` (:func:`flag`), whose text :func:`parse_text` reads and :func:`check` checks, with
  :func:`cli_help` as its help (help text, unit, allowed values);
- per-trial columns: a field's ``columns`` are the :class:`mjx_legs.study.table.TrialTable`
  arrays that carry it per trial (the first holds its value, the others are derived from it),
  hence the store's coordinates; a column named after a field of
  :class:`mjx_legs.core.loop.TrialParams` or :class:`mjx_legs.core.controller.ControllerParams`
  is that program input (``TrialTable.params``).

Kinds (``kind``):

- ``traced``: the value varies per trial inside the compiled program (an input of it); changing
  it never compiles anything.
- ``static``: a compile-time setting (the rollout's :class:`mjx_legs.core.loop.Settings`, or
  the robot): changing it compiles a new program.
- ``host``: used on the host only: which trials exist (trials, the amputation rule, the
  learner mode that the expansion turns into traced numbers), randomization ranges whose draws
  are traced, and bookkeeping (names, what is saved).

Why the declarations live in the study layer: core must not import the study layer, and the
core's dataclasses (``ControllerParams``, ``TrialParams``, ``Settings``) are the program's
inputs, not the study's parameters: a group's mode becomes ``learn`` and zeroed rates, a friction
range becomes one draw per trial, an amputation rule becomes a disabled-leg mask, a model name
a body index and a sensing map. The schema declares the study's parameters once and takes its
numeric defaults from the core's dataclasses (the model's values, docs/model.md), so each number
is written once too.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

KINDS = ("traced", "static", "host")
NO_UNIT = "-"  # the unit of a value that is no quantity (a name, a choice, a seed)


class StudyError(ValueError):
    """A study specification is invalid; the message names the field, value and what is allowed."""


class Invalid(ValueError):
    """A value is not allowed: ``value`` (the offending value, possibly one element) and
    ``allowed`` (what is). The validation turns it into a StudyError naming the field."""

    def __init__(self, value, allowed: str):
        super().__init__(f"{value!r}: {allowed}")
        self.value, self.allowed = value, allowed


@dataclasses.dataclass(frozen=True)
class Meta:
    """The declaration of one parameter (see :func:`param`)."""

    kind: str
    unit: str
    help: str
    type: type = float
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    optional: bool = False
    allowed: str | None = None
    check: Callable[[Any], None] | None = None
    parse: Callable[[str], Any] | None = None
    load: Callable[[Any, str], Any] | None = None
    columns: tuple[str, ...] = ()
    symbol: str | None = None
    label: str | None = None
    flag: str | None = None
    trial_option: bool = True
    formerly: tuple[str, ...] = ()


def param(default: Any = dataclasses.MISSING, **meta) -> Any:
    """A dataclass field declaring one study parameter.

    default: the value when a study does not give one (omit it for a required field).
    kind: "traced", "static" or "host" (module docstring). unit: e.g. "s", "rad", "1"
      (dimensionless), "-" (no quantity). help: one sentence for the docs and ``--help``.
    type: float, int, str, or object (a value :func:`check` leaves to the field's ``check``);
      lo, hi (lo_open, hi_open: excluded): bounds of a number; choices: the allowed values;
      optional: None is allowed (what None means belongs in the help); allowed: the "what is
      allowed" text where the generated one would not say it well.
    check(value): a field's own test beyond the above, raising :class:`Invalid`.
    parse(text): command-line text -> value (default: ``type(text)``); load(data, where): TOML/
      JSON data -> value (default: lists become tuples).
    columns: the TrialTable columns carrying the field per trial (traced fields: their own name
      unless given). symbol: the model's symbol (docs/model.md), label: a short name for axes.
    flag: the option's name where the field's own would clash (``--group`` for a group's name);
      trial_option: offered by ``mjx-legs walk`` and ``video`` (False: only what a study saves);
      formerly: earlier names of the field (keys) or of its option (``--...``), answered with
      the new name.
    """
    if meta.get("kind") not in KINDS:
        raise ValueError(f"param kind must be one of {', '.join(KINDS)}, got {meta.get('kind')!r}")
    for key in ("unit", "help"):
        if not meta.get(key):
            raise ValueError(f"param needs a {key}")
    if meta.get("choices") is not None and "type" not in meta:
        meta["type"] = type(meta["choices"][0])
    if meta["kind"] == "traced" and not meta.get("columns"):
        meta["columns"] = None  # filled with the field's own name by fields()
    return dataclasses.field(default=default, metadata={"param": Meta(**meta)})


def fields(cls) -> list[tuple[str, Meta]]:
    """(name, Meta) of every declared parameter of the dataclass ``cls``, in order."""
    out = []
    for f in dataclasses.fields(cls):
        m = f.metadata.get("param")
        if m is not None:
            if m.columns is None:
                m = dataclasses.replace(m, columns=(f.name,))
            out.append((f.name, m))
    return out


def meta(cls, name: str) -> Meta:
    """The declaration of field ``name`` of ``cls``."""
    return dict(fields(cls))[name]


def default(cls, name: str):
    """The default value of field ``name`` of ``cls`` (dataclasses.MISSING if required)."""
    return {f.name: f.default for f in dataclasses.fields(cls)}[name]


# --- Checking one value -------------------------------------------------------------------------


def is_int(v) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def is_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _bounds(m: Meta) -> str:
    lo, hi = m.lo, m.hi
    if lo is not None and hi is not None:
        return f" in {'(' if m.lo_open else '['}{lo:g}, {hi:g}{')' if m.hi_open else ']'}"
    if lo is not None:
        return f" {'>' if m.lo_open else '>='} {lo:g}"
    if hi is not None:
        return f" {'<' if m.hi_open else '<='} {hi:g}"
    return ""


def describe(m: Meta) -> str:
    """What the field allows, in words ("a finite number in [0, 1]", "one of lift, fix")."""
    if m.allowed:
        text = m.allowed
    elif m.choices is not None:
        text = f"one of {', '.join(map(str, m.choices))}"
    elif m.type is float:
        text = "a finite number" + _bounds(m)
    elif m.type is int:
        text = "an integer" + _bounds(m)
    else:
        text = "text"
    if m.type in (float, int) and m.unit not in (NO_UNIT, "1") and not m.allowed:
        text += f" [{m.unit}]"
    return text


def _in_bounds(m: Meta, v) -> bool:
    if m.lo is not None and (v <= m.lo if m.lo_open else v < m.lo):
        return False
    return not (m.hi is not None and (v >= m.hi if m.hi_open else v > m.hi))


def check(m: Meta, value) -> None:
    """Raise :class:`Invalid` unless ``value`` is allowed by ``m`` (alone; the rules that relate
    several fields are :mod:`mjx_legs.study.validation`'s)."""
    if value is None:
        if m.optional:
            return
        raise Invalid(value, describe(m))
    if m.choices is not None:
        if not isinstance(value, str | int) or value not in m.choices:
            raise Invalid(value, describe(m))
    elif m.type is float:
        if not (is_number(value) and math.isfinite(value) and _in_bounds(m, value)):
            raise Invalid(value, describe(m))
    elif m.type is int:
        if not (is_int(value) and _in_bounds(m, value)):
            raise Invalid(value, describe(m))
    elif m.type is str and not isinstance(value, str):
        raise Invalid(value, describe(m))
    if m.check is not None:
        m.check(value)


# --- Plain data (TOML/JSON) ---------------------------------------------------------------------


def dump(m: Meta, value):
    """A value as TOML/JSON data: tuples as lists, tables with text keys (sorted), numbers of
    float fields as floats (so ``30`` and ``30.0`` give one canonical JSON text)."""
    if isinstance(value, Mapping):
        return {str(k): dump(m, v) for k, v in sorted(value.items())}
    if isinstance(value, tuple | list):
        return [dump(m, v) for v in value]
    if m.type is float and is_number(value):
        return float(value)
    if is_int(value):
        return int(value)
    return value


def load(m: Meta, data, where: str):
    """TOML/JSON data -> the field's value (the field's ``load``, else lists become tuples)."""
    if m.load is not None:
        return m.load(data, where)
    return tuple(data) if isinstance(data, list) else data


# --- Command line -------------------------------------------------------------------------------


def flag(name: str, m: Meta) -> str:
    """The command-line option of a field: ``b_slow`` -> ``--b-slow``."""
    return "--" + (m.flag or name).replace("_", "-")


def dest(name: str, m: Meta) -> str:
    """The argparse destination of a field's option (its flag's name, unique over the schema)."""
    return m.flag or name


def parse_text(m: Meta, text: str):
    """Command-line text -> a value of the field (not yet checked); raises :class:`Invalid`."""
    if m.parse is not None:
        return m.parse(text)
    if m.choices is not None or m.type in (str, object):
        return text
    try:
        return m.type(text)
    except ValueError:
        raise Invalid(text, describe(m)) from None


def cli_help(m: Meta, default=dataclasses.MISSING) -> str:
    """The option's help: the field's help, what is allowed and, if given, the default."""
    text = f"{m.help}; {describe(m)}"
    if m.type is object and m.unit not in (NO_UNIT, "1"):
        text += f" [{m.unit}]"
    if default is not dataclasses.MISSING and default is not None:
        shown = default if not isinstance(default, tuple) else ",".join(map(str, default))
        text += f" (default: {shown})"
    return text.replace("%", "%%")


def split_numbers(text: str, kind=float) -> tuple:
    """``"4,6,8"`` -> (4, 6, 8) (``kind`` each); Invalid naming the text if one is not."""
    try:
        return tuple(kind(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise Invalid(text, f"comma-separated {'integers' if kind is int else 'numbers'}") from None


def names(cls) -> Sequence[str]:
    return [n for n, _ in fields(cls)]
