"""Studies as plain data: the declaration of every study parameter, validation, reading, writing.

A :class:`Study` is a frozen dataclass that round-trips through a TOML (primary) or JSON file.
It names the robots, the static settings (horizon, substeps, ...), the documented per-trial
randomization and one or more trial **groups** (:class:`Group`: learner mode, rates, noise,
amputation). Each field of the two is one parameter, declared once with
:func:`mjx_legs.study.schema.param` (default, unit, allowed values, kind, help); validation, the
file format, the command-line options (:mod:`mjx_legs.study.options`), the per-trial columns
(:mod:`mjx_legs.study.table`) and the store's coordinates are derived from these declarations.

A study is validated on the host, before anything is traced or compiled (:func:`validate`):
each value by the one generic checker (:func:`mjx_legs.study.schema.check`), then the named
rules that relate several fields (:data:`RULES`). Every error names the field, the value and
what is allowed (:class:`StudyError`).

:func:`mjx_legs.study.table.expand` turns a study into a flat table of trials for one robot
(amputation patterns: :mod:`mjx_legs.study.patterns`); each trial's JAX key is
:func:`mjx_legs.study.provenance.trial_key` of the study seed and its global trial index.
:func:`override` sets fields of a study and of all its groups (the sweeps' options, ``walk``).
Ready studies: :mod:`mjx_legs.study.presets`.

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

Top-level keys are the fields of :class:`Study`, ``[[group]]`` tables the fields of
:class:`Group`; any other key is an error.

No amputation has one encoding per trial: no disabled leg (``disabled`` all False, hence
``pattern`` "" and ``n_amputated`` 0). A group without amputation has the rule "none"
(:attr:`Group.amputates`); its trials still carry the group's ``amputation_time`` and
``amputation_mode``, which then have no effect.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import pathlib
import re
import tomllib
from collections.abc import Mapping

from mjx_legs.core import controller as ctl
from mjx_legs.core import models, robots
from mjx_legs.core import rollout as ro
from mjx_legs.study import patterns, schema
from mjx_legs.study.schema import Invalid, is_number, param

# --- Defaults not fixed by the study (documented here) -------------------------------------------

# Std [rad] of the offset added to each leg joint's initial angle: about 1 degree, small
# enough that every trial starts standing, large enough that the physics of trials differs
# beyond the sensor noise (docs/model.md §5 "small randomization of initial pose").
DEFAULT_JOINT_JITTER = 0.02
# Std [rad] of the initial heading (about 3 degrees): it only varies the world-frame direction
# of travel (the walking speed is measured along the body's own heading).
DEFAULT_YAW_JITTER = 0.05
# Ground friction factor per trial, uniform in this range (+-10 % around the model's value).
DEFAULT_FRICTION = (0.9, 1.1)
# Time series are saved for the first N trials of every group (0: none, -1: all) ...
DEFAULT_SAVE_SERIES = 16
# ... every ``series_every``-th record (1: the full 27 Hz record, needed for gait diagrams).
DEFAULT_SERIES_EVERY = 1
# docs/model.md §5: the amputation happens at 15 s of a 30 s trial.
DEFAULT_AMPUTATION_TIME = 15.0

MODES = tuple(m.name.lower() for m in ctl.LearnerMode)  # adaptive, fixed, slow_only, ...
# What a study is, for the report (mjx_legs.presentation.report) and the fidelity tables.
STUDY_KINDS = ("intact", "amputation", "baselines", "sensitivity", "fidelity")
AMPUTATION_KINDS = patterns.KINDS  # ("none", "random", "all"), or an explicit list of patterns
AMPUTATION_MODES = ro.AmputationMode.NAMES  # ("lift", "fix")
RATE_FIELDS = ("a_slow", "a_fast", "b_slow", "b_fast")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # study and group names: file-name safe
INTACT_ALPHA = "intact"  # alpha_fixed placeholder: measured from intact runs before running
ROBOTS_ALLOWED = "even leg counts >= 4, e.g. 4,6,8,20"
NAME_ALLOWED = "letters, digits, '_', '.', '-' (a file-name part)"
AMPUTATION_ALLOWED = "none, random, all, or patterns 'L1,R3;L2' (a list in a study file)"
_CP = ctl.ControllerParams  # the model's learner values (docs/model.md §1) are the defaults
_SETTINGS = ro.Settings  # ... and the rollout's settings
# The engines a study can run on (mjx_legs.study.compile runs both).
ENGINES = ("mjx", "c")


class StudyError(ValueError):
    """A study specification is invalid; the message names the field, value and what is allowed."""


# --- Checks of one value (schema.check calls them after the type and range) ---------------------


def _name(v) -> None:
    if not NAME_RE.match(v):
        raise Invalid(v, NAME_ALLOWED)


def _robots(v) -> None:
    if not isinstance(v, tuple | list) or not v:
        raise Invalid(v, "a non-empty list of leg counts, e.g. [4, 6, 8, 20]")
    for n in v:
        try:
            robots.validate_leg_count(n)
        except ValueError:
            raise Invalid(n, "an even integer leg count >= 4 (the study: 4, 6, 8, 20)") from None
    if len(set(v)) != len(v):
        raise Invalid(list(v), "each leg count at most once")


def _friction(v) -> None:
    if not (isinstance(v, tuple | list) and len(v) == 2 and all(is_number(x) for x in v)):
        raise Invalid(v, "a range [lo, hi] of friction factors, numbers 0 < lo <= hi")
    lo, hi = v
    if not 0 < lo <= hi < float("inf"):
        raise Invalid(list(v), "a range [lo, hi] with 0 < lo <= hi (finite)")


def _alpha(v) -> None:
    allowed = f'a number >= 0, a table per robot {{"6" = 0.05, ...}}, or {INTACT_ALPHA!r}'
    if v == INTACT_ALPHA:
        return
    for x in v.values() if isinstance(v, Mapping) else [v]:
        if not (is_number(x) and 0 <= x < float("inf")):
            raise Invalid(x, allowed)


def _amputation(v) -> None:
    rule = patterns.parse(v) if isinstance(v, str | tuple | list) else v
    if isinstance(rule, str):
        return
    if not isinstance(rule, tuple) or not rule:
        raise Invalid(v, AMPUTATION_ALLOWED)
    for p in rule:
        if not isinstance(p, str) or not p.replace(",", "").strip():
            raise Invalid(p, "a pattern naming at least one leg, like 'L1,R3'")


def _model(v) -> None:
    try:
        models.resolve(v)
    except ValueError as e:
        raise Invalid(v, str(e)) from None


# --- Reading values from text (command line) and data (files) ---------------------------------


def _parse_robots(text: str) -> tuple[int, ...]:
    try:
        return schema.split_numbers(text, int)
    except Invalid:
        raise Invalid(text, ROBOTS_ALLOWED) from None


def _parse_pair(text: str) -> tuple[float, ...]:
    return schema.split_numbers(text, float)


def _parse_alpha(text: str):
    """``0.05``, ``intact`` or a table per robot ``4=0.05,6=0.04``."""
    if text == INTACT_ALPHA:
        return text
    try:
        if "=" in text:
            return {int(k): float(v) for k, v in (x.split("=") for x in text.split(","))}
        return float(text)
    except ValueError:
        raise Invalid(
            text, f"a number, {INTACT_ALPHA!r}, or a table per robot 4=0.05,6=0.04"
        ) from None


def _load_alpha(data, where: str):
    if not isinstance(data, Mapping):
        return data
    out = {}
    for k, v in data.items():
        try:
            out[int(k)] = v
        except (TypeError, ValueError):
            raise StudyError(
                f'{where}.alpha_fixed: key {k!r} is not a leg count (e.g. "6")'
            ) from None
    return out


# --- Specification ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Group:
    """A group of trials that share a learner mode, rates, noise and amputation rule.

    Every field is one parameter declared with :func:`mjx_legs.study.schema.param`: its
    ``help`` says what it is (``mjx-legs study --help`` lists them all with unit and range).
    """

    name: str = param(
        "adaptive", kind="host", unit="-", type=str, check=_name, columns=("group",),
        flag="group", trial_option=False, allowed=NAME_ALLOWED,
        help="the group's label, stored per trial as 'group' (file-name characters)",
    )  # fmt: skip
    trials: int | None = param(
        None, kind="host", unit="trials", type=int, lo=1, optional=True,
        help="number of trials; required unless the amputation enumerates patterns ('all' or a "
        "list), where it defaults to one per pattern and trials cycle through them in order",
    )  # fmt: skip
    mode: str = param(
        "adaptive", kind="host", unit="-", choices=MODES, columns=("mode", "learn"),
        formerly=("--learner",),
        help="learner mode: adaptive (alpha = Df + Ds), fixed (alpha_fixed), slow_only "
        "(b_fast = 0), fast_only (b_slow = 0), none (alpha = 0); the expansion turns it into "
        "the traced 'learn' and rates (core.controller.mode_params)",
    )  # fmt: skip
    a_slow: float = param(
        _CP.a_slow, kind="traced", unit="1/tick", lo=0.0, hi=1.0, symbol="As",
        label="slow retention", formerly=("--As",),
        help="As, the slow integrator's retention factor per controller tick (docs/model.md §1)",
    )  # fmt: skip
    a_fast: float = param(
        _CP.a_fast, kind="traced", unit="1/tick", lo=0.0, hi=1.0, symbol="Af",
        label="fast retention", formerly=("--Af",),
        help="Af, the fast integrator's retention factor per controller tick",
    )  # fmt: skip
    b_slow: float = param(
        _CP.b_slow, kind="traced", unit="1/tick", lo=0.0, hi=1.0, symbol="Bs",
        label="slow learning rate", formerly=("--Bs",),
        help="Bs, the slow integrator's learning rate per controller tick (mode fast_only: 0)",
    )  # fmt: skip
    b_fast: float = param(
        _CP.b_fast, kind="traced", unit="1/tick", lo=0.0, hi=1.0, symbol="Bf",
        label="fast learning rate", formerly=("--Bf",),
        help="Bf, the fast integrator's learning rate per controller tick (mode slow_only: 0)",
    )  # fmt: skip
    alpha_fixed: float | Mapping[int, float] | str | None = param(
        None, kind="traced", unit="1", type=object, optional=True, check=_alpha,
        parse=_parse_alpha, load=_load_alpha, symbol="alpha", label="fixed feedback strength",
        formerly=("--alpha",),
        allowed=f"a number >= 0, a table per robot (4=0.05,6=0.04), or {INTACT_ALPHA!r}",
        help="feedback strength alpha of mode 'fixed' (required there; other modes ignore it): "
        "a number, a table per robot, or 'intact', the mean converged alpha of intact adaptive "
        "runs of the same robot, measured by the baselines sweep before it runs",
    )  # fmt: skip
    noise_std: float = param(
        ro.TrialParams.noise_std, kind="traced", unit="1", lo=0.0,
        label="foot-load noise std (normalized load)",
        formerly=("noise", "--noise"),
        help="std of the Gaussian noise on every normalized foot-load reading (the study: 0.1)",
    )  # fmt: skip
    amputation: str | tuple[str, ...] = param(
        "none", kind="host", unit="-", type=object, check=_amputation, parse=patterns.parse,
        columns=("disabled", "pattern", "n_amputated"), formerly=("--amputate",),
        allowed=AMPUTATION_ALLOWED,
        help="which legs are disabled: none; random, a count uniform in 1..max_amputated, "
        "then that many legs (docs/model.md §5); all, every pattern of 1..max_amputated legs; "
        "or the patterns given",
    )  # fmt: skip
    max_amputated: int | None = param(
        None, kind="host", unit="legs", type=int, lo=1, optional=True, formerly=("--max-legs",),
        help="at most this many legs per pattern of 'random' and 'all' (default: half the legs)",
    )  # fmt: skip
    amputation_time: float = param(
        DEFAULT_AMPUTATION_TIME, kind="traced", unit="s", lo=0.0, formerly=("--at",),
        help="when the legs are disabled, before the end of the trial (the study: 15 s)",
    )  # fmt: skip
    amputation_mode: str = param(
        "lift", kind="traced", unit="-", choices=AMPUTATION_MODES, formerly=("--hold",),
        help="how a disabled leg is held: lift (lifted clear of the ground) or fix (frozen)",
    )  # fmt: skip
    model: str = param(
        models.DEFAULT_MODEL, kind="traced", unit="-", type=str, check=_model,
        columns=("model", "body", "sensing", "pairs_per_segment"),
        allowed="a model name, e.g. lab, as_written, lab-servo, lab_pairs2",
        help="the robot's body, sensing and segment layout (docs/model.md §7): lab, as_written, "
        "an entry of mjx_legs.core.models, or lab / as_written with +ingredient / -ingredient "
        "terms; traced as a body index and a sensing map",
    )  # fmt: skip

    @property
    def amputates(self) -> bool:
        """Whether this group's trials lose legs (its rule is not "none")."""
        return patterns.amputates(self.amputation)


@dataclasses.dataclass(frozen=True)
class Study:
    """A whole study: robots, static settings, randomization and trial groups.

    ``groups`` are the trial groups, run one after the other in one flat batch per robot; every
    other field is one parameter declared with :func:`mjx_legs.study.schema.param`.
    """

    name: str = param(
        kind="host", unit="-", type=str, check=_name, trial_option=False, allowed=NAME_ALLOWED,
        help="the study's name; its results are <name>-legs<n>.nc",
    )  # fmt: skip
    groups: tuple[Group, ...]
    kind: str = param(
        "", kind="host", unit="-", choices=("",) + STUDY_KINDS, flag="study-kind",
        trial_option=False,
        help="what the study is, recorded in its results for `mjx-legs report`: "
        + ", ".join(STUDY_KINDS) + "; '' for none (the report then goes by the study's name)",
    )  # fmt: skip
    robots: tuple[int, ...] = param(
        (6,), kind="static", unit="legs", type=object, check=_robots, parse=_parse_robots,
        formerly=("--legs",), allowed=ROBOTS_ALLOWED,
        help="the leg counts, one compiled program each (the study: 4,6,8,20)",
    )  # fmt: skip
    seed: int = param(
        0, kind="traced", unit="-", type=int, lo=0, hi=2**32, hi_open=True,
        allowed="an integer in [0, 2**32)",
        help="the study seed: trial i's JAX key is fold_in(key(seed), i), and the host's draws "
        "(patterns, friction) derive from it",
    )  # fmt: skip
    seconds: float = param(
        _SETTINGS.seconds, kind="static", unit="s", lo=0.0, lo_open=True,
        help="simulated time per trial",
    )  # fmt: skip
    substeps: int = param(
        _SETTINGS.substeps, kind="static", unit="steps", type=int, lo=1,
        help="physics steps per controller tick of 1/27 s",
    )  # fmt: skip
    engine: str = param(
        "mjx", kind="static", unit="-", choices=ENGINES,
        help="the physics engine: mjx (MuJoCo MJX in the compiled program, CPU or GPU) or c "
        "(MuJoCo's C engine on the host's cores, the controllers jitted on the host)",
    )  # fmt: skip
    physics: str = param(
        _SETTINGS.physics, kind="static", unit="-", choices=ro.PHYSICS,
        help="the mjx engine's physics step: jax (MJX's JAX physics) or warp (MuJoCo Warp's "
        "kernels through MJX, GPU; needs warp-lang, the 'warp' extra)",
    )  # fmt: skip
    servo_scheme: str = param(
        _SETTINGS.servo_scheme, kind="static", unit="-", choices=ro.SERVO_SCHEMES,
        help="how a velocity servo's gain is integrated (docs/model.md §4): implicit (as joint "
        "damping) or explicit (in the torque; needs a small step)",
    )  # fmt: skip
    record_every: int = param(
        _SETTINGS.record_every, kind="static", unit="ticks", type=int, lo=1,
        help="controller ticks per recorded frame",
    )  # fmt: skip
    solver_iterations: int = param(
        _SETTINGS.solver_iterations, kind="static", unit="iterations", type=int, lo=1,
        help="MJX Newton solver iterations per physics step",
    )  # fmt: skip
    ls_iterations: int = param(
        _SETTINGS.ls_iterations, kind="static", unit="iterations", type=int, lo=1,
        help="MJX line-search iterations per solver iteration",
    )  # fmt: skip
    joint_jitter: float = param(
        DEFAULT_JOINT_JITTER, kind="traced", unit="rad", lo=0.0,
        help="std of the random offset of each leg joint's initial angle",
    )  # fmt: skip
    yaw_jitter: float = param(
        DEFAULT_YAW_JITTER, kind="traced", unit="rad", lo=0.0,
        help="std of the random initial heading",
    )  # fmt: skip
    friction: tuple[float, float] = param(
        DEFAULT_FRICTION, kind="host", unit="1", type=object, check=_friction,
        parse=_parse_pair, columns=("friction",), allowed="lo,hi with 0 < lo <= hi",
        help="range lo,hi of the ground-friction factor, drawn uniformly per trial on the host "
        "(the draw is traced; lo = hi fixes it)",
    )  # fmt: skip
    save_series: int = param(
        DEFAULT_SAVE_SERIES, kind="host", unit="trials", type=int, lo=-1, trial_option=False,
        allowed="an integer >= 0, or -1 for all",
        help="time series are saved for the first N trials of each group",
    )  # fmt: skip
    series_every: int = param(
        DEFAULT_SERIES_EVERY, kind="host", unit="records", type=int, lo=1, trial_option=False,
        help="keep every n-th record of the saved time series",
    )  # fmt: skip

    def settings(self) -> ro.Settings:
        """The static rollout settings of this study (its static fields that are Settings')."""
        names = {f.name for f in dataclasses.fields(ro.Settings)}
        values = {n: getattr(self, n) for n, m in schema.fields(Study) if n in names}
        values["seconds"] = float(values["seconds"])
        return ro.Settings(**values)

    def for_robot(self, n_legs: int) -> Study:
        """This study restricted to one robot, with per-robot alpha_fixed resolved to a number."""
        groups = tuple(
            dataclasses.replace(g, alpha_fixed=alpha_for(g, n_legs)) for g in self.groups
        )
        return dataclasses.replace(self, robots=(n_legs,), groups=groups)


def alpha_for(group: Group, n_legs: int) -> float | str | None:
    """The group's alpha_fixed on the ``n_legs`` robot (a per-robot table resolved)."""
    a = group.alpha_fixed
    return float(a[n_legs]) if isinstance(a, Mapping) else a


def unresolved(study: Study) -> list[str]:
    """Names of the groups whose alpha_fixed is still the "intact" placeholder."""
    return [g.name for g in study.groups if g.alpha_fixed == INTACT_ALPHA]


def check_resolved(study: Study) -> None:
    """Raise :class:`StudyError` if a group's alpha_fixed is still "intact"."""
    if names := unresolved(study):
        raise StudyError(
            f"group {names[0]!r}.alpha_fixed = 'intact': must be measured before the study runs; "
            "use sweeps/baselines.py (or study.run.fixed_alpha_reference) or give a number"
        )


# --- Setting fields -----------------------------------------------------------------------------


def override(
    study: Study, top: Mapping[str, object] | None = None, group: Mapping[str, object] | None = None
) -> Study:
    """``study`` with the Study fields ``top`` and, in every group, the Group fields ``group``.

    Two rules keep a study consistent (the sweeps' options and ``walk`` rely on them):
    - amputation enumerating patterns ("all" or a list) without ``trials``: one trial per
      pattern (trials = None);
    - ``seconds`` without ``amputation_time``: an amputating group whose amputation would no
      longer fall before the end is moved to mid-trial (seconds / 2).
    Not validated here (:func:`validate`).
    """
    top, group = dict(top or {}), dict(group or {})
    for cls, names in ((Study, top), (Group, group)):
        if unknown := set(names) - set(schema.names(cls)):
            raise ValueError(f"not parameters of {cls.__name__}: {', '.join(sorted(unknown))}")
    if "amputation" in group and "trials" not in group:
        if patterns.parse(group["amputation"]) not in ("none", "random"):
            group["trials"] = None
    groups = []
    for g in study.groups:
        g = dataclasses.replace(g, **group)
        if "seconds" in top and "amputation_time" not in group:
            if g.amputates and g.amputation_time >= top["seconds"]:
                g = dataclasses.replace(g, amputation_time=top["seconds"] / 2)
        groups.append(g)
    return dataclasses.replace(study, **top, groups=tuple(groups))


# --- Reading and writing ----------------------------------------------------------------------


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


# --- Validation -------------------------------------------------------------------------------


def fail(where: str, field: str, value, allowed: str):
    raise StudyError(f"{where}.{field} = {value!r}: {allowed}")


def check_value(where: str, cls, name: str, value) -> None:
    """The generic check of one field's value (its declaration); StudyError naming it."""
    try:
        schema.check(schema.meta(cls, name), value)
    except Invalid as e:
        fail(where, name, e.value, e.allowed)


def validate(study: Study, source: str = "<study>") -> Study:
    """Check every field of ``study`` and every rule (:data:`RULES`) on every robot; returns it
    unchanged.

    Raises :class:`StudyError` naming the field, the value and what is allowed. Host-only: no
    JAX tracing or compilation happens here.
    """
    where = f"{source}: study"
    for name, _ in schema.fields(Study):
        check_value(where, Study, name, getattr(study, name))
    if study.physics != "jax" and study.engine != "mjx":  # the C engine steps its own physics
        fail(where, "physics", study.physics, f"'jax' with engine {study.engine!r}")
    if not isinstance(study.groups, tuple | list) or not study.groups:
        fail(where, "groups", study.groups, "a non-empty tuple of Group")
    for i, g in enumerate(study.groups):
        gw = f"{source}: group[{i}]"
        if not isinstance(g, Group):
            raise StudyError(f"{gw}: must be a Group, got {g!r}")
        for name, _ in schema.fields(Group):
            check_value(gw, Group, name, getattr(g, name))
    for i, g in enumerate(study.groups):
        for rule in RULES:
            rule(g, study, f"{source}: group[{i}]")
    return study


# The rules that relate several fields, each named after what it asks for.


def unique_group_names(g: Group, study: Study, where: str) -> None:
    if [h.name for h in study.groups].count(g.name) > 1:
        fail(where, "name", g.name, "unique among the groups of a study")


def trials_given(g: Group, study: Study, where: str) -> None:
    if g.trials is None and patterns.parse(g.amputation) in ("none", "random"):
        fail(where, "trials", None, "required (an integer >= 1) for amputation 'none' or 'random'")


def fixed_needs_alpha(g: Group, study: Study, where: str) -> None:
    if g.mode == "fixed" and g.alpha_fixed is None:
        fail(
            where, "alpha_fixed", None,
            f"required for mode 'fixed': a number >= 0, a table, or {INTACT_ALPHA!r}",
        )  # fmt: skip


def alpha_for_every_robot(g: Group, study: Study, where: str) -> None:
    if isinstance(g.alpha_fixed, Mapping):
        for n in study.robots:
            if n not in g.alpha_fixed:
                fail(
                    where,
                    "alpha_fixed",
                    dict(g.alpha_fixed),
                    f"a value for every robot (missing {n})",
                )


def amputation_before_end(g: Group, study: Study, where: str) -> None:
    if g.amputates and g.amputation_time >= study.seconds:
        fail(
            where, "amputation_time", g.amputation_time,
            f"before the end of the trial (seconds = {study.seconds})",
        )  # fmt: skip


def max_amputated_half(g: Group, study: Study, where: str) -> None:
    for n in study.robots:
        if g.max_amputated is not None and g.max_amputated > n // 2:
            fail(
                where, "max_amputated", g.max_amputated,
                f"at most half the legs ({n // 2}) of the {n}-legged robot",
            )  # fmt: skip


def patterns_fit_robots(g: Group, study: Study, where: str) -> None:
    rule = patterns.parse(g.amputation)
    if isinstance(rule, tuple):
        for n in study.robots:
            for p in rule:
                try:
                    robots.parse_legs(p, n)
                except ValueError as e:
                    raise StudyError(f"{where}.amputation = {p!r} on {n} legs: {e}") from None


def layout_fits_robots(g: Group, study: Study, where: str) -> None:
    layout = models.resolve(g.model).pairs_per_segment
    for n in study.robots:
        try:
            robots.segment_pairs(n, layout)
        except ValueError as e:
            raise StudyError(f"{where}.model = {g.model!r} on {n} legs: {e}") from None


def one_layout_per_program(g: Group, study: Study, where: str) -> None:
    # Every group of a robot runs in one compiled MJX program, which holds one kinematic tree.
    if study.engine != "mjx":
        return
    first = study.groups[0].model
    for n in study.robots:
        mine, theirs = (
            robots.segment_pairs(n, models.resolve(m).pairs_per_segment) for m in (g.model, first)
        )
        if mine != theirs:
            fail(
                where, "model", g.model,
                f"the segment layout of group[0]'s model {first!r} on {n} legs ({theirs} pair(s) "
                f"per segment, not {mine}): one MJX program holds one layout; run the models in "
                'separate studies, or on the C engine (engine = "c")',
            )  # fmt: skip


RULES = (
    unique_group_names,
    trials_given,
    fixed_needs_alpha,
    alpha_for_every_robot,
    amputation_before_end,
    max_amputated_half,
    patterns_fit_robots,
    layout_fits_robots,
    one_layout_per_program,
)
