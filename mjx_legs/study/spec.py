"""Studies as plain data: the specification of a study, every parameter declared once.

A :class:`Study` is a frozen dataclass. It names the robots, the static settings (horizon,
substeps, ...), the documented per-trial randomization and one or more trial **groups**
(:class:`Group`: learner mode, rates, noise, amputation). Each field of the two is one
parameter, declared once with :func:`mjx_legs.study.schema.param` (default, unit, allowed
values, kind, help); the structured values (names, robots, friction, alpha, amputation, model)
are checked and read by :mod:`mjx_legs.study.values`. Derived from these declarations: the
validation (:mod:`mjx_legs.study.validation`), the study file, TOML or JSON
(:mod:`mjx_legs.study.studyfile`), the command-line options (:mod:`mjx_legs.study.options`), the
per-trial columns (:mod:`mjx_legs.study.table`) and the store's coordinates. The defaults that
the study does not fix are documented here, beside the fields that take them.

Here too: :func:`alpha_for` resolves a group's per-robot alpha_fixed, :func:`check_resolved`
refuses the "intact" placeholder before a study runs, and :func:`override` sets fields of a
study and of all its groups (the sweeps' options, ``walk``). :func:`mjx_legs.study.table.expand`
turns a study into a flat table of trials for one robot (amputation patterns:
:mod:`mjx_legs.study.patterns`); each trial's JAX key is
:func:`mjx_legs.study.provenance.trial_key` of the study seed and its global trial index.
Ready studies: :mod:`mjx_legs.study.presets`.

No amputation has one encoding per trial: no disabled leg (``disabled`` all False, hence
``pattern`` "" and ``n_amputated`` 0). A group without amputation has the rule "none"
(:attr:`Group.amputates`); its trials still carry the group's ``amputation_time`` and
``amputation_mode``, which then have no effect.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp
from mjx_legs.core import models
from mjx_legs.core.engines import ENGINES
from mjx_legs.study import patterns, schema
from mjx_legs.study.schema import StudyError, param
from mjx_legs.study.values import (
    AMPUTATION_ALLOWED,
    INTACT_ALPHA,
    NAME_ALLOWED,
    ROBOTS_ALLOWED,
    check_alpha,
    check_amputation,
    check_friction,
    check_model,
    check_name,
    check_robots,
    load_alpha,
    parse_alpha,
    parse_pair,
    parse_robots,
)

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
AMPUTATION_MODES = lp.AmputationMode.NAMES  # ("lift", "fix")
RATE_FIELDS = ("a_slow", "a_fast", "b_slow", "b_fast")
_CP = ctl.ControllerParams  # the model's learner values (docs/model.md §1) are the defaults
_SETTINGS = lp.Settings  # ... and the closed loop's settings


# --- Specification ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Group:
    """A group of trials that share a learner mode, rates, noise and amputation rule.

    Every field is one parameter declared with :func:`mjx_legs.study.schema.param`: its
    ``help`` says what it is (``mjx-legs study --help`` lists them all with unit and range).
    """

    name: str = param(
        "adaptive", kind="host", unit="-", type=str, check=check_name, columns=("group",),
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
        None, kind="traced", unit="1", type=object, optional=True, check=check_alpha,
        parse=parse_alpha, load=load_alpha, symbol="alpha", label="fixed feedback strength",
        formerly=("--alpha",),
        allowed=f"a number >= 0, a table per robot (4=0.05,6=0.04), or {INTACT_ALPHA!r}",
        help="feedback strength alpha of mode 'fixed' (required there; other modes ignore it): "
        "a number, a table per robot, or 'intact', the mean converged alpha of intact adaptive "
        "runs of the same robot, measured by the baselines sweep before it runs",
    )  # fmt: skip
    noise_std: float = param(
        lp.TrialParams.noise_std, kind="traced", unit="1", lo=0.0,
        label="foot-load noise std (normalized load)",
        formerly=("noise", "--noise"),
        help="std of the Gaussian noise on every normalized foot-load reading (the study: 0.1)",
    )  # fmt: skip
    amputation: str | tuple[str, ...] = param(
        "none", kind="host", unit="-", type=object, check=check_amputation, parse=patterns.parse,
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
        models.DEFAULT_MODEL, kind="traced", unit="-", type=str, check=check_model,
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
        kind="host", unit="-", type=str, check=check_name, trial_option=False, allowed=NAME_ALLOWED,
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
        (6,), kind="static", unit="legs", type=object, check=check_robots, parse=parse_robots,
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
        _SETTINGS.physics, kind="static", unit="-", choices=lp.PHYSICS,
        help="the mjx engine's physics step: jax (MJX's JAX physics) or warp (MuJoCo Warp's "
        "kernels through MJX, GPU; needs warp-lang, the 'warp' extra)",
    )  # fmt: skip
    servo_scheme: str = param(
        _SETTINGS.servo_scheme, kind="static", unit="-", choices=lp.SERVO_SCHEMES,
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
        DEFAULT_FRICTION, kind="host", unit="1", type=object, check=check_friction,
        parse=parse_pair, columns=("friction",), allowed="lo,hi with 0 < lo <= hi",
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

    def settings(self) -> lp.Settings:
        """The static rollout settings of this study (its static fields that are Settings')."""
        names = {f.name for f in dataclasses.fields(lp.Settings)}
        values = {n: getattr(self, n) for n, m in schema.fields(Study) if n in names}
        values["seconds"] = float(values["seconds"])
        return lp.Settings(**values)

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
    """Raise :class:`~mjx_legs.study.schema.StudyError` if a group's alpha_fixed is still
    "intact"."""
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
    Not validated here (:func:`mjx_legs.study.validation.validate`).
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
