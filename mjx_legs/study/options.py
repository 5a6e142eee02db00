"""Command-line options of the sweep scripts, ``mjx-legs study``, ``walk`` and ``video``,
generated from the schema.

:func:`add_parameters` adds one option per parameter of :class:`mjx_legs.study.spec.Study` and
:class:`mjx_legs.study.spec.Group` (:mod:`mjx_legs.study.schema`): ``--b-slow`` for ``b_slow``,
its help the field's help with its unit and allowed values. An option's text is read by the
field's declaration (text that is no number fails while the options are parsed); the values
are checked with the study they set, by :func:`mjx_legs.study.validation.validate` like a
study file's, before anything is compiled, with messages naming the field, the value and what is
allowed. :func:`given` reads back the options that were given, for
:func:`mjx_legs.study.spec.override`.

Sweeps: :func:`add_arguments` = the run options (preset or ``--spec``, output, chunks) and every
parameter; :func:`from_args` = the preset or study file with the given parameters set, validated.
One trial (``mjx-legs walk`` and ``mjx-legs video``): :func:`add_trial_arguments` and
:func:`trial_study`, a one-group study built by the same schema and expansion, so ``walk``'s trial
i is trial i of that study (its parameters and its key).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
from collections.abc import Iterable

from mjx_legs.study import schema
from mjx_legs.study.presets import PRESETS, preset
from mjx_legs.study.spec import Group, Study, override
from mjx_legs.study.studyfile import load
from mjx_legs.study.validation import validate

CLASSES = (Study, Group)

# --- Parameters -------------------------------------------------------------------------------


def _converter(name: str, m: schema.Meta):
    """An argparse type: the text read by the field's declaration (schema.parse_text); the
    value is checked with the whole study (validation.validate), like a study file's."""

    def convert(text: str):
        try:
            value = schema.parse_text(m, text)
        except schema.Invalid as e:
            raise argparse.ArgumentTypeError(f"{e.value!r}: {e.allowed}") from None
        return value

    convert.__name__ = name  # argparse's "invalid <name> value" for errors outside the schema
    return convert


class _Renamed(argparse.Action):
    """An option's earlier name: parsing it fails with the new one."""

    def __init__(self, option_strings, dest, new: str, **kw):
        super().__init__(option_strings, dest, nargs="?", help=argparse.SUPPRESS, **kw)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is now {self.new}")


def parameters(only: Iterable[str] | None = None, trial: bool = False, exclude=()):
    """(cls, name, Meta) of the parameters offered: all, the dests ``only``, those of one trial
    (``trial``: not what only a study saves), minus ``exclude``."""
    out = []
    for cls in CLASSES:
        for name, m in schema.fields(cls):
            dest = schema.dest(name, m)
            if (only is not None and dest not in only) or dest in exclude:
                continue
            if trial and not m.trial_option:
                continue
            out.append((cls, name, m))
    return out


def add_parameters(
    parser: argparse.ArgumentParser,
    *,
    only: Iterable[str] | None = None,
    trial: bool = False,
    exclude: Iterable[str] = (),
    defaults: Study | None = None,
    title: str = "study parameters",
    description: str | None = None,
) -> argparse.ArgumentParser:
    """One option per parameter (see :func:`parameters`); ``defaults``: the study whose values
    the help shows as defaults (None: the help says none). Options default to None: not given."""
    group = parser.add_argument_group(title, description)
    seen = {}
    for cls, name, m in parameters(only, trial, tuple(exclude)):
        dest = schema.dest(name, m)
        if dest in seen:
            raise ValueError(f"{cls.__name__}.{name} and {seen[dest]} share the option {dest}")
        seen[dest] = f"{cls.__name__}.{name}"
        shown = dataclasses.MISSING
        if defaults is not None:
            shown = getattr(defaults if cls is Study else defaults.groups[0], name)
        group.add_argument(
            schema.flag(name, m),
            dest=dest,
            type=_converter(name, m),
            default=None,
            help=schema.cli_help(m, shown),
        )
        for old in m.formerly:
            if old.startswith("--") and old != schema.flag(name, m):
                group.add_argument(old, action=_Renamed, new=schema.flag(name, m), dest=f"_{dest}")
    return parser


def given(args: argparse.Namespace) -> tuple[dict, dict]:
    """({Study field: value}, {Group field: value}) of the parameter options that were given."""
    out = ({}, {})
    for cls, name, m in parameters():
        value = getattr(args, schema.dest(name, m), None)
        if value is not None:
            out[CLASSES.index(cls)][name] = value
    return out


def apply(study: Study, args: argparse.Namespace) -> Study:
    """``study`` with the given parameter options set (:func:`mjx_legs.study.spec.override`)."""
    return override(study, *given(args))


# --- Sweeps -----------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser, kind: str) -> argparse.ArgumentParser:
    """Options of a ``kind`` sweep (see :func:`from_args`); kind "all" adds every option."""
    parser.add_argument("--preset", choices=PRESETS, default="quick")
    parser.add_argument("--spec", type=pathlib.Path, help="a study file (TOML/JSON) instead")
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("results"), help="output directory"
    )
    parser.add_argument("--chunk-size", type=int, help="trials per chunk file")
    parser.add_argument("--tile", type=int, help="trials per device and program call")
    parser.add_argument("--no-progress", action="store_true")
    if kind in ("baselines", "all"):
        parser.add_argument(
            "--intact", type=pathlib.Path, help="intact results (file, or directory of them)"
        )
        parser.add_argument(
            "--reference-trials", type=int, help="trials of the intact run made without --intact"
        )
    return add_parameters(
        parser,
        description="Each sets its field in the preset's or --spec file's study; group "
        "parameters set it in every group. Enumerated patterns (--amputation all or a list) "
        "without --trials run one trial per pattern; --seconds without --amputation-time "
        "moves an amputation that would fall after the end to mid-trial.",
    )


def from_args(kind: str, args: argparse.Namespace, base: Study | None = None) -> Study:
    """The validated study of a sweep's parsed options: ``base`` (default: the --spec file, or
    the preset of ``kind``) with the given parameters set."""
    study = base or (load(args.spec) if args.spec else preset(args.preset, kind))
    return validate(apply(study, args), str(args.spec) if args.spec else "command line")


# --- One trial (mjx-legs walk, mjx-legs video) -------------------------------------------------


def add_trial_arguments(p: argparse.ArgumentParser, base: Study, exclude=()) -> None:
    """The parameters of one trial's study (read back by :func:`trial_study`); ``base``: the
    study they change (:func:`mjx_legs.study.presets.trial_study_base`), shown as defaults."""
    add_parameters(
        p,
        trial=True,
        exclude=exclude,
        defaults=base,
        title="trial parameters",
        description="The trials are those of a one-group study with these values "
        "(mjx_legs/study/spec.py): trial i has the parameters and the JAX key of that study's "
        "trial i (key fold_in(key(seed), i)). --seconds without --amputation-time moves an "
        "amputation that would fall after the end to mid-trial.",
    )
    p.set_defaults(trial_base=base)


def trial_study(args: argparse.Namespace) -> Study:
    """The validated one-group study of ``walk``/``video``'s options (host only, no JAX)."""
    return validate(apply(args.trial_base, args), "command line")


def positive_int(name):
    """An argparse type for options that are no study parameter: an integer >= 1."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {v}")
        return v

    return parse


def nonneg(name):
    """An argparse type for options that are no study parameter: a finite number >= 0."""

    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v >= 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {text!r}")
        return v

    return parse
