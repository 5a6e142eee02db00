"""Command-line options shared by the sweep scripts, ``mjx-legs study``, ``walk`` and ``video``.

Sweeps: :func:`add_arguments` declares a sweep's options (preset or ``--spec``, then overrides);
:func:`from_args` turns them into a validated :class:`mjx_legs.study.spec.Study`.

One trial (``mjx-legs walk`` and ``mjx-legs video``): :func:`add_trial_arguments` declares the
options, :func:`trial_robot` and :func:`trial_params` read them back into a robot and its
:class:`mjx_legs.core.rollout.TrialParams`. Every value is checked on the host, before anything
is compiled: a bad value fails in milliseconds with a message naming it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib

import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import robots
from mjx_legs.core import rollout as ro
from mjx_legs.core import sensing as sn
from mjx_legs.study import patterns
from mjx_legs.study.presets import PRESETS, preset, with_trials
from mjx_legs.study.spec import (
    AMPUTATION_MODES,
    DEFAULT_AMPUTATION_TIME,
    Study,
    StudyError,
    load,
    validate,
)

# --- Sweeps -----------------------------------------------------------------------------------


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
        top["robots"] = parse_robots(args.robots)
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


def parse_robots(text: str) -> tuple[int, ...]:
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
        change["amputation"] = patterns.parse(amp)  # a kind, or patterns "L1,R3;L2"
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


# --- One trial (mjx-legs walk, mjx-legs video) -------------------------------------------------


def nonneg(name):
    """An argparse type: a finite number >= 0; messages name the option ``name``."""

    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v >= 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {text!r}")
        return v

    return parse


def positive(name):
    """An argparse type: a finite number > 0."""

    def parse(text):
        v = nonneg(name)(text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text!r}")
        return v

    return parse


def positive_int(name):
    """An argparse type: an integer >= 1."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {v}")
        return v

    return parse


def _legs(text):
    # argparse names the option itself ("argument --legs: ..."): the message says the rest.
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"the leg count must be an even integer >= 4 (e.g. 4, 6, 8, 20), got {text!r}"
        ) from None
    try:
        return robots.validate_leg_count(n)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _seed(text):
    # A study seed (mjx_legs.study.spec.validate allows the same range).
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(
            f"the seed must be an integer in [0, 2**32) (a study seed), got {text!r}"
        )
    return v


def _model(text):
    try:
        ro.parse_model(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def add_trial_arguments(p: argparse.ArgumentParser, *, seconds=30.0, at=15.0) -> None:
    """The options that describe one trial (read back by :func:`trial_params`)."""
    p.add_argument("--legs", type=_legs, default=6, help="even leg count >= 4 (study: 4, 6, 8, 20)")
    p.add_argument("--seconds", type=positive("--seconds"), default=seconds, help="simulated [s]")
    p.add_argument(
        "--model",
        type=_model,
        default=None,
        help="body and sensing (docs/model.md), e.g. lab, as_written, lab-servo "
        "(default: lab-body_joint)",
    )
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="study seed: trial i runs with the JAX key of trial i of a study with this seed "
        "(mjx_legs.study.provenance.trial_key), so trial 0 replays the key of a study's trial 0; "
        "the trial's parameters are the options given here",
    )
    p.add_argument("--amputate", default="", help="legs to disable, e.g. L1,R2")
    p.add_argument("--at", type=nonneg("--at"), default=at, help="amputation time [s]")
    p.add_argument("--hold", choices=("lift", "fix"), default="lift", help="disabled-leg posture")
    p.add_argument(
        "--learner", choices=[m.name.lower() for m in ctl.LearnerMode], default="adaptive"
    )
    p.add_argument("--alpha", type=nonneg("--alpha"), default=0.0, help="alpha for --learner fixed")
    for flag, field in (
        ("--As", "a_slow"),
        ("--Af", "a_fast"),
        ("--Bs", "b_slow"),
        ("--Bf", "b_fast"),
    ):
        p.add_argument(flag, type=nonneg(flag), default=None, dest=field, help=f"override {field}")
    p.add_argument("--noise", type=nonneg("--noise"), default=0.1, help="foot-load noise std")


def trial_robot(args) -> robots.Robot:
    """The robot of ``args``: its leg count and the body variant its model names."""
    body, _ = ro.parse_model(args.model or ro.DEFAULT_MODEL)
    return robots.load_robot(args.legs, body)


def trial_params(args, robot):
    """Host-side validation and construction of one trial's parameters (no JAX tracing)."""
    rates = {k: getattr(args, k) for k in ("a_slow", "a_fast", "b_slow", "b_fast")}
    rates = {k: v for k, v in rates.items() if v is not None}
    cparams = ctl.validate_params(ctl.mode_params(args.learner, args.alpha, **rates))
    disabled = np.zeros(robot.n_legs)
    disabled[list(robots.parse_legs(args.amputate, robot.n_legs))] = 1.0
    if disabled.any() and args.at >= args.seconds:
        raise ValueError(f"--at {args.at} s is not before the end of the trial ({args.seconds} s)")
    mode = ro.AmputationMode.NAMES.index(args.hold)
    _, sensing = ro.parse_model(args.model or ro.DEFAULT_MODEL)
    return ro.default_params(
        robot,
        controller=cparams,
        sensing=sn.SENSING[sensing],
        disabled=disabled,
        amputation_time=args.at,
        amputation_mode=mode,
        noise_std=args.noise,
    )
