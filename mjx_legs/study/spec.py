"""Studies as plain data: specification, reading and writing, validation.

A :class:`Study` is a frozen dataclass that round-trips through a TOML (primary) or JSON file.
It names the robots, the static settings (horizon, substeps, ...), the documented per-trial
randomization and one or more trial **groups** (learner mode, rates, noise, amputation). It is
validated on the host, before anything is traced or compiled: every error names the field, the
value and what is allowed (:class:`StudyError`).

:func:`mjx_legs.study.table.expand` turns a study into a flat table of trials for one robot
(amputation patterns: :mod:`mjx_legs.study.patterns`); each trial's JAX key is
:func:`mjx_legs.study.provenance.trial_key` of the study seed and its global trial index.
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
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping

import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import robots
from mjx_legs.core import rollout as ro
from mjx_legs.study import patterns

# --- Defaults not fixed by the study (documented here) -------------------------------------------

# Std [rad] of the offset added to each leg joint's initial angle: about 1 degree, small
# enough that every trial starts standing, large enough that the physics of trials differs
# beyond the sensor noise (docs/model.md §5 "small randomization of initial pose").
DEFAULT_JOINT_JITTER = 0.02
# Std [rad] of the initial heading (about 3 degrees); speed is measured along the initial
# heading, so this only varies the world-frame direction of travel.
DEFAULT_YAW_JITTER = 0.05
# Ground friction factor per trial, uniform in this range (+-10 % around the model's value).
DEFAULT_FRICTION = (0.9, 1.1)
# Time series are saved for the first N trials of every group (0: none, -1: all) ...
DEFAULT_SAVE_SERIES = 16
# ... every ``series_every``-th record (1: the full 27 Hz record, needed for gait diagrams).
DEFAULT_SERIES_EVERY = 1
# docs/model.md §5: the amputation happens at 15 s of a 30 s trial.
DEFAULT_AMPUTATION_TIME = 15.0
STUDY_NOISE = 0.1  # docs/model.md §1: 10 % sensor noise on every foot-load reading

MODES = tuple(m.name.lower() for m in ctl.LearnerMode)  # adaptive, fixed, slow_only, ...
AMPUTATION_KINDS = patterns.KINDS  # ("none", "random", "all"), or an explicit list of patterns
AMPUTATION_MODES = ro.AmputationMode.NAMES  # ("lift", "fix")
RATE_FIELDS = ("a_slow", "a_fast", "b_slow", "b_fast")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # study and group names: file-name safe


class StudyError(ValueError):
    """A study specification is invalid; the message names the field, value and what is allowed."""


# --- Specification ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Group:
    """A group of trials that share a learner mode, rates, noise and amputation rule.

    name: label stored per trial (file-name characters only).
    trials: number of trials; required unless ``amputation`` enumerates patterns ("all" or a
      list), where it defaults to the number of patterns and trials cycle through them in order.
    mode: learner mode, one of MODES (see :func:`mjx_legs.core.controller.mode_params`).
    a_slow, a_fast, b_slow, b_fast: the learner's rates As, Af, Bs, Bf, each in [0, 1]
      (docs/model.md §1 defaults); "slow_only" / "fast_only" zero Bf / Bs on top of these.
    alpha_fixed: feedback strength for mode "fixed" (required there): a number >= 0, a table
      per robot ``{"6" = 0.05, ...}``, or "intact": the mean converged alpha of intact
      adaptive runs of the same robot, filled in by the baselines sweep before it runs
      (:func:`mjx_legs.study.run.fixed_alpha_reference`).
    noise: std of the Gaussian noise on the normalized foot load (>= 0; the study: 0.1).
    amputation: "none", "random" (count uniform in 1..max_amputated, then that many legs
      uniformly at random, model.md §5), "all" (every pattern of 1..max_amputated legs) or a list
      of patterns such as ["L1,R3", "L2"] (or the string "L1,R3;L2": :func:`patterns.parse`).
    max_amputated: at most this many legs per pattern, 1..n_legs/2 (default n_legs/2).
    amputation_time: [s], 0 <= time < study.seconds (the study: 15 s).
    amputation_mode: "lift" (lifted clear of the ground and held) or "fix" (frozen in place).
    model: the robot's body and sensing (:func:`mjx_legs.core.rollout.parse_model`): "lab",
      "as_written", or either with +ingredient / -ingredient terms; the default
      "lab-body_joint" is the lab's model with the study's passive body joints.
    """

    name: str = "adaptive"
    trials: int | None = None
    mode: str = "adaptive"
    a_slow: float = ctl.ControllerParams.a_slow
    a_fast: float = ctl.ControllerParams.a_fast
    b_slow: float = ctl.ControllerParams.b_slow
    b_fast: float = ctl.ControllerParams.b_fast
    alpha_fixed: float | Mapping[int, float] | str | None = None
    noise: float = STUDY_NOISE
    amputation: str | tuple[str, ...] = "none"
    max_amputated: int | None = None
    amputation_time: float = DEFAULT_AMPUTATION_TIME
    amputation_mode: str = "lift"
    model: str = ro.DEFAULT_MODEL

    @property
    def amputates(self) -> bool:
        return self.amputation != "none"


@dataclasses.dataclass(frozen=True)
class Study:
    """A whole study: robots, static settings, randomization and trial groups.

    name: names the output files ``<name>-legs<n>.nc`` (file-name characters only).
    robots: leg counts (even, >= 4; the study: 4, 6, 8, 20).
    seed: study seed; trial keys and host draws derive from it (module docstring).
    seconds, substeps, record_every, solver_iterations, ls_iterations: static
      :class:`mjx_legs.core.rollout.Settings` (changing one compiles a new program).
    joint_jitter, yaw_jitter: std [rad] of the initial joint-angle and heading randomization.
    friction: (lo, hi) range of the uniform per-trial ground-friction factor (lo = hi: fixed).
    save_series: time series are saved for the first N trials of each group (0 none, -1 all).
    series_every: keep every n-th record of the saved time series.
    groups: the trial groups, run one after the other in one flat batch per robot.
    """

    name: str
    groups: tuple[Group, ...]
    robots: tuple[int, ...] = (6,)
    seed: int = 0
    seconds: float = 30.0
    substeps: int = ro.Settings.substeps
    record_every: int = ro.Settings.record_every
    solver_iterations: int = ro.Settings.solver_iterations
    ls_iterations: int = ro.Settings.ls_iterations
    joint_jitter: float = DEFAULT_JOINT_JITTER
    yaw_jitter: float = DEFAULT_YAW_JITTER
    friction: tuple[float, float] = DEFAULT_FRICTION
    save_series: int = DEFAULT_SAVE_SERIES
    series_every: int = DEFAULT_SERIES_EVERY

    def settings(self) -> ro.Settings:
        """The static rollout settings of this study."""
        return ro.Settings(
            seconds=float(self.seconds),
            substeps=self.substeps,
            record_every=self.record_every,
            solver_iterations=self.solver_iterations,
            ls_iterations=self.ls_iterations,
        )

    def for_robot(self, n_legs: int) -> Study:
        """This study restricted to one robot, with per-robot alpha_fixed resolved to a number."""
        groups = tuple(
            dataclasses.replace(g, alpha_fixed=alpha_for(g, n_legs)) for g in self.groups
        )
        return dataclasses.replace(self, robots=(n_legs,), groups=groups)


INTACT_ALPHA = "intact"  # alpha_fixed placeholder: measured from intact runs before running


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
    _check_keys(data, Study, source, exclude={"groups"})
    if not isinstance(groups, list) or not groups:
        raise StudyError(
            f"{source}: group = {groups!r}: a study needs at least one [[group]] table"
        )
    parsed = []
    for i, g in enumerate(groups):
        where = f"{source}: group[{i}]"
        if not isinstance(g, Mapping):
            raise StudyError(f"{where}: must be a table of keys, got {g!r}")
        _check_keys(g, Group, where)
        g = dict(g)
        if isinstance(g.get("amputation"), list):
            g["amputation"] = tuple(g["amputation"])
        if isinstance(g.get("alpha_fixed"), Mapping):
            g["alpha_fixed"] = _robot_table(g["alpha_fixed"], f"{where}.alpha_fixed")
        parsed.append(Group(**g))
    for key in ("robots", "friction"):
        if isinstance(data.get(key), list):
            data[key] = tuple(data[key])
    if "name" not in data:
        raise StudyError(f"{source}: name is missing; give the study a name (file-name safe)")
    study = Study(groups=tuple(parsed), **data)
    return validate(study, source)


def _check_keys(data: Mapping, cls, where: str, exclude=frozenset()) -> None:
    allowed = [f.name for f in dataclasses.fields(cls) if f.name not in exclude]
    for key in data:
        if key not in allowed:
            raise StudyError(f"{where}: unknown key {key!r}; allowed keys: {', '.join(allowed)}")


def _robot_table(table: Mapping, where: str) -> dict[int, float]:
    out = {}
    for k, v in table.items():
        try:
            out[int(k)] = v
        except (TypeError, ValueError):
            raise StudyError(f'{where}: key {k!r} is not a leg count (e.g. "6")') from None
    return out


def to_dict(study: Study) -> dict:
    """Plain data (TOML/JSON layout) with every field, defaults included."""
    out = {f.name: getattr(study, f.name) for f in dataclasses.fields(Study) if f.name != "groups"}
    out["robots"], out["friction"] = list(study.robots), list(study.friction)
    out["group"] = []
    for g in study.groups:
        d = dataclasses.asdict(g)
        if isinstance(g.amputation, tuple):
            d["amputation"] = list(g.amputation)
        if isinstance(g.alpha_fixed, Mapping):
            d["alpha_fixed"] = {str(k): v for k, v in sorted(g.alpha_fixed.items())}
        out["group"].append(d)
    return out


def to_json(study: Study) -> str:
    """Canonical JSON text (sorted keys): stored in result files and hashed for chunk keys."""
    return json.dumps(to_dict(study), sort_keys=True, separators=(",", ":"))


# --- Validation -------------------------------------------------------------------------------


def fail(where: str, field: str, value, allowed: str):
    raise StudyError(f"{where}.{field} = {value!r}: {allowed}")


def is_int(v) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def is_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _check_int(where, field, v, lo, allowed=None):
    if not is_int(v) or v < lo:
        fail(where, field, v, allowed or f"an integer >= {lo}")


def _check_float(where, field, v, lo=None, hi=None, allowed=None):
    ok = is_number(v) and math.isfinite(v)
    ok = ok and (lo is None or v >= lo) and (hi is None or v <= hi)
    if not ok:
        bounds = f" in [{lo}, {hi}]" if hi is not None else (f" >= {lo}" if lo is not None else "")
        fail(where, field, v, allowed or f"a finite number{bounds}")


def validate(study: Study, source: str = "<study>") -> Study:
    """Check every field of ``study`` (and every group on every robot); returns it unchanged.

    Raises :class:`StudyError` naming the field, the value and what is allowed. Host-only: no
    JAX tracing or compilation happens here.
    """
    where = f"{source}: study"
    if not isinstance(study.name, str) or not NAME_RE.match(study.name):
        fail(where, "name", study.name, "letters, digits, '_', '.', '-' (a file-name part)")
    _check_robots(study.robots, where)
    _check_int(where, "seed", study.seed, 0)
    if study.seed >= 2**32:
        fail(where, "seed", study.seed, "an integer in [0, 2**32)")
    _check_float(where, "seconds", study.seconds, allowed="a finite number > 0 [s]")
    if study.seconds <= 0:
        fail(where, "seconds", study.seconds, "a finite number > 0 [s]")
    for field in ("substeps", "record_every", "solver_iterations", "ls_iterations"):
        _check_int(where, field, getattr(study, field), 1)
    _check_float(where, "joint_jitter", study.joint_jitter, lo=0.0)
    _check_float(where, "yaw_jitter", study.yaw_jitter, lo=0.0)
    _check_friction(study.friction, where)
    _check_int(where, "save_series", study.save_series, -1, "an integer >= 0, or -1 for all")
    _check_int(where, "series_every", study.series_every, 1)
    if not isinstance(study.groups, tuple | list) or not study.groups:
        fail(where, "groups", study.groups, "a non-empty tuple of Group")
    names = [g.name for g in study.groups]
    for i, g in enumerate(study.groups):
        gw = f"{source}: group[{i}]"
        if not isinstance(g, Group):
            raise StudyError(f"{gw}: must be a Group, got {g!r}")
        if names.count(g.name) > 1:
            fail(gw, "name", g.name, "unique among the groups of a study")
        _check_group(g, study, gw)
    return study


def _check_robots(value, where):
    if not isinstance(value, tuple | list) or not value:
        fail(where, "robots", value, "a non-empty list of leg counts, e.g. [4, 6, 8, 20]")
    for n in value:
        try:
            robots.validate_leg_count(n)
        except ValueError:
            fail(where, "robots", n, "an even integer leg count >= 4 (the study: 4, 6, 8, 20)")
    if len(set(value)) != len(value):
        fail(where, "robots", list(value), "each leg count at most once")


def _check_friction(value, where):
    if not (isinstance(value, tuple | list) and len(value) == 2):
        fail(where, "friction", value, "a range [lo, hi] of friction factors, 0 < lo <= hi")
    lo, hi = value
    _check_float(where, "friction", lo, allowed="numbers 0 < lo <= hi")
    _check_float(where, "friction", hi, allowed="numbers 0 < lo <= hi")
    if not 0 < lo <= hi:
        fail(where, "friction", list(value), "a range [lo, hi] with 0 < lo <= hi")


def _check_group(g: Group, study: Study, where: str) -> None:
    if not isinstance(g.name, str) or not NAME_RE.match(g.name):
        fail(where, "name", g.name, "letters, digits, '_', '.', '-'")
    if g.mode not in MODES:
        fail(where, "mode", g.mode, f"one of {', '.join(MODES)}")
    for field in RATE_FIELDS:
        _check_float(where, field, getattr(g, field), lo=0.0, hi=1.0)
    _check_float(where, "noise", g.noise, lo=0.0, allowed="a finite number >= 0 (the study: 0.1)")
    try:
        ro.parse_model(g.model)
    except ValueError as e:
        raise StudyError(f"{where}.model = {g.model!r}: {e}") from None
    _check_alpha(g, study, where)
    _check_amputation(g, study, where)
    if g.trials is not None:
        _check_int(where, "trials", g.trials, 1, "an integer >= 1")
    elif g.amputation in ("none", "random"):
        fail(where, "trials", None, "required (an integer >= 1) for this amputation rule")


def _check_alpha(g: Group, study: Study, where: str) -> None:
    a = g.alpha_fixed
    if a is None:
        if g.mode == "fixed":
            fail(
                where,
                "alpha_fixed",
                a,
                f"required for mode 'fixed': a number >= 0, a table, or {INTACT_ALPHA!r}",
            )
        return
    if a == INTACT_ALPHA:
        return
    if isinstance(a, str):
        fail(where, "alpha_fixed", a, f"a number >= 0, a table per robot, or {INTACT_ALPHA!r}")
    if isinstance(a, Mapping):
        for n in study.robots:
            if n not in a:
                fail(where, "alpha_fixed", dict(a), f"a value for every robot (missing {n})")
        for n, v in a.items():
            _check_float(where, f"alpha_fixed[{n}]", v, lo=0.0)
    else:
        _check_float(where, "alpha_fixed", a, lo=0.0)


def _check_amputation(g: Group, study: Study, where: str) -> None:
    amp = g.amputation
    if isinstance(amp, str):
        amp = patterns.parse(amp)  # a kind, or "L1,R3;L2": explicit patterns
    if isinstance(amp, tuple):
        if not amp or not all(isinstance(p, str) for p in amp):
            fail(where, "amputation", g.amputation, "a non-empty list of patterns like 'L1,R3'")
    elif not isinstance(amp, str):
        fail(where, "amputation", amp, f"one of {', '.join(AMPUTATION_KINDS)} or a pattern list")
    if g.amputation_mode not in AMPUTATION_MODES:
        fail(where, "amputation_mode", g.amputation_mode, "'lift' or 'fix'")
    _check_float(where, "amputation_time", g.amputation_time, lo=0.0)
    if g.amputates and g.amputation_time >= study.seconds:
        fail(
            where,
            "amputation_time",
            g.amputation_time,
            f"before the end of the trial (seconds = {study.seconds})",
        )
    for n in study.robots:
        if g.max_amputated is not None:
            _check_int(where, "max_amputated", g.max_amputated, 1, "an integer >= 1")
            if g.max_amputated > n // 2:
                fail(
                    where,
                    "max_amputated",
                    g.max_amputated,
                    f"at most half the legs ({n // 2}) of the {n}-legged robot",
                )
        if isinstance(amp, tuple):
            for p in amp:
                try:
                    robots.parse_legs(p, n)
                except ValueError as e:
                    raise StudyError(f"{where}.amputation = {p!r} on {n} legs: {e}") from None
