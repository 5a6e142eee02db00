"""Studies as plain data: specification, validation, amputation patterns, expansion to trials.

A :class:`Study` is a frozen dataclass that round-trips through a TOML (primary) or JSON file.
It names the robots, the static settings (horizon, substeps, ...), the documented per-trial
randomization and one or more trial **groups** (learner mode, rates, noise, amputation). It is
validated on the host, before anything is traced or compiled: every error names the field, the
value and what is allowed (:class:`StudyError`).

:func:`expand` turns a study into a flat :class:`TrialTable` for one robot: one row per trial,
numpy arrays only, groups one after the other. Host-side random draws (amputation patterns,
friction) come from a numpy Generator seeded by ``(study seed, leg count, group index)``, so a
group's draws never depend on the size of the other groups. Each trial's JAX key is
``fold_in(key(study seed), global trial index)`` (:func:`trial_keys`), never a chunk index.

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

import argparse
import dataclasses
import itertools
import json
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_legs import controller as ctl
from mjx_legs import robots
from mjx_legs import rollout as ro
from mjx_legs import sensing as sn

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
AMPUTATION_KINDS = ("none", "random", "all")  # or an explicit list of patterns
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
    mode: learner mode, one of MODES (see :func:`mjx_legs.controller.mode_params`).
    a_slow, a_fast, b_slow, b_fast: the learner's rates As, Af, Bs, Bf, each in [0, 1]
      (docs/model.md §1 defaults); "slow_only" / "fast_only" zero Bf / Bs on top of these.
    alpha_fixed: feedback strength for mode "fixed" (required there): a number >= 0, a table
      per robot ``{"6" = 0.05, ...}``, or "intact": the mean converged alpha of intact
      adaptive runs of the same robot, filled in by the baselines sweep before it runs
      (:func:`mjx_legs.engine.fixed_alpha_reference`).
    noise: std of the Gaussian noise on the normalized foot load (>= 0; the study: 0.1).
    amputation: "none", "random" (count uniform in 1..max_amputated, then that many legs
      uniformly at random, model.md §5), "all" (every pattern of 1..max_amputated legs) or a list
      of patterns such as ["L1,R3", "L2"].
    max_amputated: at most this many legs per pattern, 1..n_legs/2 (default n_legs/2).
    amputation_time: [s], 0 <= time < study.seconds (the study: 15 s).
    amputation_mode: "lift" (lifted clear of the ground and held) or "fix" (frozen in place).
    model: the robot's body and sensing (:func:`mjx_legs.rollout.parse_model`): "lab",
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
      :class:`mjx_legs.rollout.Settings` (changing one compiles a new program).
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
            dataclasses.replace(g, alpha_fixed=_alpha_for(g, n_legs)) for g in self.groups
        )
        return dataclasses.replace(self, robots=(n_legs,), groups=groups)


INTACT_ALPHA = "intact"  # alpha_fixed placeholder: measured from intact runs before running


def _alpha_for(group: Group, n_legs: int) -> float | str | None:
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
            "use sweeps/baselines.py (or engine.fixed_alpha_reference) or give a number"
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


def _fail(where: str, field: str, value, allowed: str):
    raise StudyError(f"{where}.{field} = {value!r}: {allowed}")


def _is_int(v) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _check_int(where, field, v, lo, allowed=None):
    if not _is_int(v) or v < lo:
        _fail(where, field, v, allowed or f"an integer >= {lo}")


def _check_float(where, field, v, lo=None, hi=None, allowed=None):
    ok = _is_number(v) and math.isfinite(v)
    ok = ok and (lo is None or v >= lo) and (hi is None or v <= hi)
    if not ok:
        bounds = f" in [{lo}, {hi}]" if hi is not None else (f" >= {lo}" if lo is not None else "")
        _fail(where, field, v, allowed or f"a finite number{bounds}")


def validate(study: Study, source: str = "<study>") -> Study:
    """Check every field of ``study`` (and every group on every robot); returns it unchanged.

    Raises :class:`StudyError` naming the field, the value and what is allowed. Host-only: no
    JAX tracing or compilation happens here.
    """
    where = f"{source}: study"
    if not isinstance(study.name, str) or not NAME_RE.match(study.name):
        _fail(where, "name", study.name, "letters, digits, '_', '.', '-' (a file-name part)")
    _check_robots(study.robots, where)
    _check_int(where, "seed", study.seed, 0)
    if study.seed >= 2**32:
        _fail(where, "seed", study.seed, "an integer in [0, 2**32)")
    _check_float(where, "seconds", study.seconds, allowed="a finite number > 0 [s]")
    if study.seconds <= 0:
        _fail(where, "seconds", study.seconds, "a finite number > 0 [s]")
    for field in ("substeps", "record_every", "solver_iterations", "ls_iterations"):
        _check_int(where, field, getattr(study, field), 1)
    _check_float(where, "joint_jitter", study.joint_jitter, lo=0.0)
    _check_float(where, "yaw_jitter", study.yaw_jitter, lo=0.0)
    _check_friction(study.friction, where)
    _check_int(where, "save_series", study.save_series, -1, "an integer >= 0, or -1 for all")
    _check_int(where, "series_every", study.series_every, 1)
    if not isinstance(study.groups, tuple | list) or not study.groups:
        _fail(where, "groups", study.groups, "a non-empty tuple of Group")
    names = [g.name for g in study.groups]
    for i, g in enumerate(study.groups):
        gw = f"{source}: group[{i}]"
        if not isinstance(g, Group):
            raise StudyError(f"{gw}: must be a Group, got {g!r}")
        if names.count(g.name) > 1:
            _fail(gw, "name", g.name, "unique among the groups of a study")
        _check_group(g, study, gw)
    return study


def _check_robots(value, where):
    if not isinstance(value, tuple | list) or not value:
        _fail(where, "robots", value, "a non-empty list of leg counts, e.g. [4, 6, 8, 20]")
    for n in value:
        try:
            robots.validate_leg_count(n)
        except ValueError:
            _fail(where, "robots", n, "an even integer leg count >= 4 (the study: 4, 6, 8, 20)")
    if len(set(value)) != len(value):
        _fail(where, "robots", list(value), "each leg count at most once")


def _check_friction(value, where):
    if not (isinstance(value, tuple | list) and len(value) == 2):
        _fail(where, "friction", value, "a range [lo, hi] of friction factors, 0 < lo <= hi")
    lo, hi = value
    _check_float(where, "friction", lo, allowed="numbers 0 < lo <= hi")
    _check_float(where, "friction", hi, allowed="numbers 0 < lo <= hi")
    if not 0 < lo <= hi:
        _fail(where, "friction", list(value), "a range [lo, hi] with 0 < lo <= hi")


def _check_group(g: Group, study: Study, where: str) -> None:
    if not isinstance(g.name, str) or not NAME_RE.match(g.name):
        _fail(where, "name", g.name, "letters, digits, '_', '.', '-'")
    if g.mode not in MODES:
        _fail(where, "mode", g.mode, f"one of {', '.join(MODES)}")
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
        _fail(where, "trials", None, "required (an integer >= 1) for this amputation rule")


def _check_alpha(g: Group, study: Study, where: str) -> None:
    a = g.alpha_fixed
    if a is None:
        if g.mode == "fixed":
            _fail(
                where,
                "alpha_fixed",
                a,
                f"required for mode 'fixed': a number >= 0, a table, or {INTACT_ALPHA!r}",
            )
        return
    if a == INTACT_ALPHA:
        return
    if isinstance(a, str):
        _fail(where, "alpha_fixed", a, f"a number >= 0, a table per robot, or {INTACT_ALPHA!r}")
    if isinstance(a, Mapping):
        for n in study.robots:
            if n not in a:
                _fail(where, "alpha_fixed", dict(a), f"a value for every robot (missing {n})")
        for n, v in a.items():
            _check_float(where, f"alpha_fixed[{n}]", v, lo=0.0)
    else:
        _check_float(where, "alpha_fixed", a, lo=0.0)


def _check_amputation(g: Group, study: Study, where: str) -> None:
    amp = g.amputation
    if isinstance(amp, str) and amp not in AMPUTATION_KINDS:
        amp = tuple(p for p in amp.split(";") if p.strip())  # "L1,R3;L2": explicit patterns
    if isinstance(amp, tuple):
        if not amp or not all(isinstance(p, str) for p in amp):
            _fail(where, "amputation", g.amputation, "a non-empty list of patterns like 'L1,R3'")
    elif not isinstance(amp, str):
        _fail(where, "amputation", amp, f"one of {', '.join(AMPUTATION_KINDS)} or a pattern list")
    if g.amputation_mode not in AMPUTATION_MODES:
        _fail(where, "amputation_mode", g.amputation_mode, "'lift' or 'fix'")
    _check_float(where, "amputation_time", g.amputation_time, lo=0.0)
    if g.amputates and g.amputation_time >= study.seconds:
        _fail(
            where,
            "amputation_time",
            g.amputation_time,
            f"before the end of the trial (seconds = {study.seconds})",
        )
    for n in study.robots:
        if g.max_amputated is not None:
            _check_int(where, "max_amputated", g.max_amputated, 1, "an integer >= 1")
            if g.max_amputated > n // 2:
                _fail(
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


# --- Amputation patterns ----------------------------------------------------------------------


def pattern_name(legs: Sequence[int], n_legs: int) -> str:
    """Leg indices -> ``"L1,R3"`` (empty string for no leg)."""
    names = robots.leg_names(n_legs)
    return ",".join(names[i] for i in sorted(legs))


def all_patterns(n_legs: int, max_legs: int) -> list[tuple[int, ...]]:
    """Every pattern of 1..max_legs legs, by size then lexicographically.

    4 legs, k = 2: 10 patterns; 6 legs, k = 2: 21; 6 legs, k = 3: 41.
    """
    return [c for k in range(1, max_legs + 1) for c in itertools.combinations(range(n_legs), k)]


def random_patterns(
    rng: np.random.Generator, n_legs: int, n: int, max_legs: int
) -> list[tuple[int, ...]]:
    """``n`` patterns as in the study: count uniform in 1..max_legs, then that many legs."""
    out = []
    for _ in range(n):
        k = int(rng.integers(1, max_legs + 1))
        out.append(tuple(sorted(int(i) for i in rng.choice(n_legs, size=k, replace=False))))
    return out


def group_patterns(g: Group, n_legs: int, rng: np.random.Generator) -> list[tuple[int, ...]] | None:
    """The patterns of a group on ``n_legs`` legs, one per trial (None: no amputation)."""
    k = g.max_amputated or n_legs // 2
    if g.amputation == "none":
        return None
    if g.amputation == "random":
        return random_patterns(rng, n_legs, g.trials, k)
    if g.amputation == "all":
        base = all_patterns(n_legs, k)
    else:
        amp = g.amputation
        items = amp if isinstance(amp, tuple) else tuple(p for p in amp.split(";") if p.strip())
        base = [robots.parse_legs(p, n_legs) for p in items]
    n = g.trials or len(base)
    return [base[i % len(base)] for i in range(n)]


# --- Expansion to trials ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TrialTable:
    """Every trial of a study on one robot: numpy arrays with a leading trial axis (N,).

    trial: (N,) int global trial index; seed: (N,) int study seed; group, mode, pattern,
    amputation_mode: (N,) str (pattern "L1,R3" or "", amputation_mode "none" without one);
    a_slow, a_fast, b_slow, b_fast, alpha_fixed, learn: (N,) effective controller values after
    :func:`mjx_legs.controller.mode_params`; noise_std, friction, joint_jitter [rad],
    yaw_jitter [rad]: (N,); disabled: (N, L) bool; amputation_time: (N,) [s], +inf without
    an amputation; n_amputated: (N,) int; model, body, sensing: (N,) str, the group's model
    name and the body variant and sensing map it names (:func:`mjx_legs.rollout.parse_model`).
    """

    n_legs: int
    trial: np.ndarray
    seed: np.ndarray
    group: np.ndarray
    mode: np.ndarray
    a_slow: np.ndarray
    a_fast: np.ndarray
    b_slow: np.ndarray
    b_fast: np.ndarray
    alpha_fixed: np.ndarray
    learn: np.ndarray
    noise_std: np.ndarray
    friction: np.ndarray
    joint_jitter: np.ndarray
    yaw_jitter: np.ndarray
    disabled: np.ndarray
    amputation_time: np.ndarray
    amputation_mode: np.ndarray
    n_amputated: np.ndarray
    pattern: np.ndarray
    model: np.ndarray
    body: np.ndarray
    sensing: np.ndarray

    def __len__(self) -> int:
        return len(self.trial)

    def columns(self) -> dict[str, np.ndarray]:
        """Every per-trial array by name (not n_legs)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)[1:]}

    def take(self, index: np.ndarray) -> TrialTable:
        """The rows ``index`` (1-D int array)."""
        return dataclasses.replace(self, **{k: v[index] for k, v in self.columns().items()})

    def replace(self, **columns) -> TrialTable:
        return dataclasses.replace(self, **columns)

    @property
    def bodies(self) -> tuple[str, ...]:
        """The body variants of the table, in order of first appearance: the program's
        RobotSet (:func:`mjx_legs.robots.load_set`), indexed by each row's body."""
        return tuple(dict.fromkeys(str(b) for b in self.body))

    def params(self, index: np.ndarray | None = None) -> ro.TrialParams:
        """Traced parameters of the rows ``index`` (all rows if None): float32 leaves (n,)."""
        body_index = np.array([self.bodies.index(str(b)) for b in self.body])
        if index is not None:
            body_index = body_index[index]
        t = self if index is None else self.take(index)
        n = len(t)
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        base = ctl.ControllerParams()
        controller = ctl.ControllerParams(
            a_slow=f32(t.a_slow),
            a_fast=f32(t.a_fast),
            b_slow=f32(t.b_slow),
            b_fast=f32(t.b_fast),
            learn=f32(t.learn),
            alpha_fixed=f32(t.alpha_fixed),
            **{k: f32(np.full(n, getattr(base, k))) for k in _CONSTANT_CONTROLLER_FIELDS},
        )
        mode = np.array(
            [AMPUTATION_MODES.index(m) if m != "none" else 0 for m in t.amputation_mode]
        )
        sensing = jax.tree.map(lambda *xs: f32(xs), *[sn.SENSING[str(name)] for name in t.sensing])
        return ro.TrialParams(
            controller=controller,
            sensing=sensing,
            body=f32(body_index),
            disabled=f32(t.disabled),
            noise_std=f32(t.noise_std),
            amputation_time=f32(t.amputation_time),
            amputation_mode=f32(mode),
            friction=f32(t.friction),
            joint_jitter=f32(t.joint_jitter),
            yaw_jitter=f32(t.yaw_jitter),
        )


def concat_tables(tables: Sequence[TrialTable]) -> TrialTable:
    """The rows of several studies' tables on one robot, one table after another.

    Each row keeps its own ``trial`` (index within its study) and ``seed``, so it gets the same
    JAX key and parameters as when its study runs alone (mjx_legs.engine runs such a table as
    one batch of trials).
    """
    if len({t.n_legs for t in tables}) != 1:
        raise ValueError("tables of different robots cannot be joined")
    cols = {k: np.concatenate([t.columns()[k] for t in tables]) for k in tables[0].columns()}
    return TrialTable(n_legs=tables[0].n_legs, **cols)


# Controller fields a study does not vary: the study's values of ControllerParams.
_CONSTANT_CONTROLLER_FIELDS = ("gamma", "signed_error", "mi", "lift_sign")


def group_rng(seed: int, n_legs: int, group_index: int) -> np.random.Generator:
    """The host-side Generator of one group on one robot (patterns, friction)."""
    return np.random.default_rng([seed, n_legs, group_index])


def expand(study: Study, n_legs: int) -> TrialTable:
    """All trials of ``study`` on the ``n_legs`` robot, groups in order (host only, no JAX)."""
    if n_legs not in study.robots:
        _fail("<study>", "robots", n_legs, f"one of the study's robots {list(study.robots)}")
    check_resolved(study)
    parts = [_expand_group(study, g, gi, n_legs) for gi, g in enumerate(study.groups)]
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    cols["trial"] = np.arange(len(cols["group"]))
    return TrialTable(n_legs=n_legs, **cols)


def _expand_group(study: Study, g: Group, gi: int, n_legs: int) -> dict[str, np.ndarray]:
    rng = group_rng(study.seed, n_legs, gi)
    patterns = group_patterns(g, n_legs, rng)
    body, sensing = ro.parse_model(g.model)
    n = g.trials if patterns is None else len(patterns)
    rates = {k: getattr(g, k) for k in RATE_FIELDS}
    cp = ctl.mode_params(g.mode, _alpha_for(g, n_legs) or 0.0, **rates)
    disabled = np.zeros((n, n_legs), bool)
    for i, p in enumerate(patterns or ()):
        disabled[i, list(p)] = True
    lo, hi = study.friction
    full = lambda v, dtype=np.float32: np.full(n, v, dtype)  # noqa: E731
    return {
        "seed": full(study.seed, np.int64),
        "group": np.array([g.name] * n),
        "mode": np.array([g.mode] * n),
        **{k: full(getattr(cp, k)) for k in (*RATE_FIELDS, "alpha_fixed", "learn")},
        "noise_std": full(g.noise),
        "friction": rng.uniform(lo, hi, n).astype(np.float32),
        "joint_jitter": full(study.joint_jitter),
        "yaw_jitter": full(study.yaw_jitter),
        "disabled": disabled,
        "amputation_time": full(g.amputation_time if patterns else np.inf),
        "amputation_mode": np.array([g.amputation_mode if patterns else "none"] * n),
        "n_amputated": disabled.sum(axis=1).astype(np.int64),
        "pattern": np.array([pattern_name(p, n_legs) for p in patterns] if patterns else [""] * n),
        "model": np.array([g.model] * n),
        "body": np.array([body] * n),
        "sensing": np.array([sensing] * n),
    }


def series_trials(study: Study, table: TrialTable) -> np.ndarray:
    """Global indices of the trials whose time series are saved: the first N of each group."""
    if study.save_series < 0:
        return table.trial.copy()
    keep = [table.trial[table.group == g.name][: study.save_series] for g in study.groups]
    return np.sort(np.concatenate(keep)).astype(np.int64)


def trial_key(seed, index) -> jax.Array:
    """The JAX key of trial ``index`` (global, traced ok): ``fold_in(key(seed), index)``."""
    return jax.random.fold_in(jax.random.key(seed), index)


def trial_keys(seed: int, index: np.ndarray) -> jax.Array:
    """(n,) keys of the trials ``index`` (to replay single trials outside a study)."""
    return jax.vmap(trial_key, in_axes=(None, 0))(seed, jnp.asarray(index, jnp.uint32))


# --- Presets ----------------------------------------------------------------------------------

KINDS = ("intact", "amputation", "baselines")
PRESETS = ("quick", "paper")
# quick: the 6-legged robot, 30 s trials, on a 2-core CPU in under 1.5 minutes per sweep,
# compile included (measured: intact 50 s, amputation 53 s, baselines 87 s with its
# 16-trial intact reference run; one 16-trial tile of 30 s runs in about 12 s there).
QUICK_ROBOTS = (6,)
QUICK_TRIALS = {"intact": 32, "amputation": 32, "baselines": 8}
# paper: docs/model.md §5 sizes (baselines: 200 trials per mode, like the intact study).
PAPER_TRIALS = {"intact": 200, "amputation": 500, "baselines": 200}
BASELINE_MODES = ("adaptive", "fixed", "slow_only", "fast_only", "none")
# Trials of the intact run that sets the baselines' fixed alpha when no intact results are
# given (quick: enough for a mean over 16 x 6 legs; paper: the intact study's size).
REFERENCE_TRIALS = {"quick": 16, "paper": 200}


def preset(name: str, kind: str, **overrides) -> Study:
    """A ready study: ``name`` in PRESETS, ``kind`` in KINDS; ``overrides`` replace Study fields.

    Baselines' "fixed" group gets ``alpha_fixed = "intact"``: fill it with
    :func:`with_fixed_alpha` (the baselines sweep measures it from intact results).
    """
    if name not in PRESETS:
        _fail("preset", "name", name, f"one of {', '.join(PRESETS)}")
    if kind not in KINDS:
        _fail("preset", "kind", kind, f"one of {', '.join(KINDS)}")
    quick = name == "quick"
    trials = (QUICK_TRIALS if quick else PAPER_TRIALS)[kind]
    if kind == "intact":
        groups = (Group(name="intact", trials=trials),)
    elif kind == "amputation":
        groups = (Group(name="random", trials=trials, amputation="random"),)
    else:
        groups = tuple(
            Group(name=m, mode=m, trials=trials, alpha_fixed=INTACT_ALPHA if m == "fixed" else None)
            for m in BASELINE_MODES
        )
    fields = dict(
        name=kind,
        groups=groups,
        robots=QUICK_ROBOTS if quick else robots.STUDY_ROBOTS,
        seconds=30.0,
    )
    fields.update(overrides)
    return Study(**fields)


def with_fixed_alpha(study: Study, alpha: Mapping[int, float]) -> Study:
    """``study`` with every "intact" alpha_fixed placeholder set per robot from ``alpha``."""
    groups = tuple(
        dataclasses.replace(g, alpha_fixed=dict(alpha)) if g.alpha_fixed == INTACT_ALPHA else g
        for g in study.groups
    )
    return dataclasses.replace(study, groups=groups)


def with_trials(study: Study, trials: int) -> Study:
    """Every group with ``trials`` trials."""
    groups = tuple(dataclasses.replace(g, trials=trials) for g in study.groups)
    return dataclasses.replace(study, groups=groups)


# --- Command-line options shared by the sweep scripts and the CLI -----------------------------


def add_arguments(parser: argparse.ArgumentParser, kind: str) -> argparse.ArgumentParser:
    """Options of a ``kind`` sweep (see :func:`from_args`); kind "all" adds every option."""
    parser.add_argument("--preset", choices=PRESETS, default="quick")
    parser.add_argument("--spec", type=pathlib.Path, help="a study file (TOML/JSON) instead")
    parser.add_argument("--robots", help="leg counts, e.g. 4,6,8,20 (default: the preset's)")
    parser.add_argument("--trials", type=int, help="trials per group (default: the preset's)")
    parser.add_argument("--seconds", type=float, help="simulated time per trial [s]")
    parser.add_argument("--seed", type=int, help="study seed")
    parser.add_argument("--name", help="study name (output files <name>-legs<n>.nc)")
    parser.add_argument("--save-series", type=int, help="series for the first N per group")
    parser.add_argument(
        "--model", help="every group's body and sensing, e.g. as_written, lab (docs/model.md)"
    )
    parser.add_argument("--substeps", type=int, help="physics steps per 1/27 s tick (default 8)")
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("results"), help="output directory"
    )
    parser.add_argument("--chunk-size", type=int, help="trials per chunk file")
    parser.add_argument("--tile", type=int, help="trials per device and program call")
    parser.add_argument("--no-progress", action="store_true")
    if kind in ("amputation", "all"):
        parser.add_argument("--amputation", help="random (default), all, or patterns 'L1,R3;L2'")
        parser.add_argument("--max-legs", type=int, help="at most this many legs per pattern")
        parser.add_argument("--amputation-time", type=float, help="[s] (default 15, or T/2)")
        parser.add_argument("--amputation-mode", choices=AMPUTATION_MODES)
    if kind in ("baselines", "all"):
        parser.add_argument(
            "--intact", type=pathlib.Path, help="intact results (file, or directory of them)"
        )
        parser.add_argument(
            "--reference-trials", type=int, help="trials of the intact run made without --intact"
        )
    return parser


def from_args(kind: str, args: argparse.Namespace) -> Study:
    """The validated study of a sweep's parsed options (preset or --spec, then overrides)."""
    study = load(args.spec) if args.spec else preset(args.preset, kind)
    top = {}
    if args.robots:
        top["robots"] = _parse_robots(args.robots)
    for opt, field in (("seconds", "seconds"), ("seed", "seed"), ("name", "name")):
        if getattr(args, opt) is not None:
            top[field] = getattr(args, opt)
    if args.save_series is not None:
        top["save_series"] = args.save_series
    if getattr(args, "substeps", None) is not None:
        top["substeps"] = args.substeps
    if getattr(args, "model", None) is not None:
        top["groups"] = tuple(dataclasses.replace(g, model=args.model) for g in study.groups)
    study = dataclasses.replace(study, **top)
    if args.trials is not None:
        study = with_trials(study, args.trials)
    if kind == "amputation":
        study = _amputation_overrides(study, args)
    return validate(study, "command line" if not args.spec else str(args.spec))


def _parse_robots(text: str) -> tuple[int, ...]:
    """Leg counts from ``"4,6,8,20"`` (checked later by ``validate``); StudyError if not ints."""
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise StudyError(
            f"--robots = {text!r}: comma-separated leg counts, e.g. 4,6,8,20"
        ) from None


def _amputation_overrides(study: Study, args: argparse.Namespace) -> Study:
    """Apply --amputation/--max-legs/--amputation-time/--amputation-mode to amputating groups."""
    change = {}
    if args.amputation:
        amp = args.amputation
        change["amputation"] = amp if amp in AMPUTATION_KINDS else tuple(amp.split(";"))
        if amp != "random" and args.trials is None:
            change["trials"] = None  # enumerated patterns: one trial per pattern by default
    if args.max_legs is not None:
        change["max_amputated"] = args.max_legs
    if args.amputation_mode:
        change["amputation_mode"] = args.amputation_mode
    if args.amputation_time is not None:
        change["amputation_time"] = args.amputation_time
    elif args.seconds is not None and args.seconds <= DEFAULT_AMPUTATION_TIME:
        change["amputation_time"] = args.seconds / 2  # keep the amputation mid-trial
    groups = tuple(
        dataclasses.replace(g, **change) if g.amputates or "amputation" in change else g
        for g in study.groups
    )
    return dataclasses.replace(study, groups=groups)
