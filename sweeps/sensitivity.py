"""Sensitivity of the study's results to the dual-rate learner, the sensor noise and alpha.

    python sweeps/sensitivity.py --preset quick --out results/quick     # CPU, a few minutes
    python sweeps/sensitivity.py --preset paper --out results/paper     # every robot (GPU)
    python sweeps/sensitivity.py --preset paper --robots 6 --trials 32 --out results/sens6
    python sweeps/sensitivity.py --preset paper --write-spec sens.json  # edit, then --spec

One study, ``sensitivity``, with one group per grid point and condition: every point of a
robot runs in ONE compiled program (rates, retention factors, noise, alpha and amputation
patterns are traced trial parameters; see mjx_legs/study/spec.py). The grid (PRESETS):

- plane "slow": As x Bs (the slow integrator's retention and rate), Af, Bf at the study's values;
- plane "fast": Af x Bf, As, Bs at the study's values;
- plane "noise": the foot-load noise std, adaptive learner at the study's rates;
- plane "fixed": a fixed alpha (learner off), to compare with the adaptive alpha.

Rates are log-spaced, and each plane contains the study's own values (As 0.992, Bs 4e-4,
Af 0.57, Bf 5e-3, noise 0.1). Each point runs intact and with an amputation at half time (a
random 1 .. n/2 legs lifted, model.md §5), ``trials`` seeds per point and condition. Group names
are ``<plane>-<condition>-<field><value>...``: ``mjx-legs report`` reads the plane from the
prefix and the axes from the trial coordinates that vary within it, and draws heatmaps of the
outputs per point (fraction forming a gait, gait-formed time, walking speed and net speed,
converged alpha, fraction re-forming a gait and re-adaptation time, each with its spread;
mjx_legs/analysis/sensitivity.py and mjx_legs/presentation/sensitivity_figures.py).

Options are the other sweeps' (mjx_legs.study.options.add_arguments); ``--trials`` sets the
seeds per point, ``--seconds`` the horizon (the amputation stays at half of it). The Study is
run through the sweeps' path (mjx_legs.cli.run_sweep), so resuming, chunking and the summary
table work as for the other sweeps.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

if __package__ in (None, ""):  # run as a script: python sweeps/sensitivity.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs import cli
from mjx_legs.core import controller as ctl
from mjx_legs.core import robots
from mjx_legs.study import options, schema, studyfile, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

NAME = "sensitivity"
# Study values of the learner (docs/model.md §1); every plane passes through them.
STUDY_RATES = {f: getattr(ctl.ControllerParams, f) for f in st.RATE_FIELDS}


def _log_spaced(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """n log-spaced values from lo to hi, rounded to 6 significant digits (4e-4, not 3.99..e-4)."""
    return tuple(float(f"{x:.6g}") for x in np.geomspace(lo, hi, n))


# Grids per preset. Rates log-spaced by factors of 2 around the study's value (Bs 4e-4 and
# Bf 5e-3 are grid points); retention factors as listed in the issue. Fixed alphas bracket the
# converged alpha of intact adaptive runs (about 0.015-0.04 per leg, README/walk runs) by 4x
# on either side. quick keeps 3 values per axis around the study's point.
PRESETS = {
    "quick": {
        "robots": (6,),
        "seconds": 20.0,  # the 6-legged gait forms after ~7 s; 10 s after the amputation
        "trials": 2,
        "slow": {"a_slow": (0.98, 0.992, 0.996), "b_slow": (2e-4, 4e-4, 8e-4)},
        "fast": {"a_fast": (0.5, 0.57, 0.7), "b_fast": (2.5e-3, 5e-3, 1e-2)},
        "noise": {"noise_std": (0.05, 0.1, 0.2)},
        "fixed": {"alpha_fixed": (0.01, 0.025, 0.05)},
    },
    "paper": {
        "robots": robots.STUDY_ROBOTS,
        "seconds": 30.0,
        "trials": 16,
        "slow": {
            "a_slow": (0.96, 0.98, 0.992, 0.996),
            "b_slow": _log_spaced(1e-4, 1.6e-3, 5),
        },
        "fast": {
            "a_fast": (0.3, 0.5, 0.57, 0.7, 0.8),
            "b_fast": _log_spaced(1.25e-3, 2e-2, 5),
        },
        "noise": {"noise_std": (0.0, 0.05, 0.1, 0.2, 0.3)},
        "fixed": {"alpha_fixed": (0.005, 0.01, 0.02, 0.04, 0.08, 0.16)},
    },
}
PLANES = ("slow", "fast", "noise", "fixed")
CONDITIONS = ("intact", "amputation")
# Only metrics are needed per grid point (no time series): keeps the paper files small.
SAVE_SERIES = 0


def _label(field: str, value: float) -> str:
    """``Bs0.0004``: a grid value in a group name, the field's symbol (docs/model.md) or name."""
    return f"{schema.meta(st.Group, field).symbol or field}{value:.4g}"


def grid_groups(
    grid: dict, trials: int, seconds: float, planes=PLANES, conditions=CONDITIONS
) -> tuple[st.Group, ...]:
    """One Group per grid point and condition (names ``<plane>-<condition>-<values>``)."""
    groups = []
    for plane in planes:
        axes = grid[plane]
        fields = list(axes)
        for values in (
            np.array(np.meshgrid(*axes.values(), indexing="ij")).reshape(len(fields), -1).T
        ):
            point = {f: float(v) for f, v in zip(fields, values, strict=True)}
            extra = {"mode": "fixed"} if "alpha_fixed" in point else {}
            for cond in conditions:
                amp = (
                    {"amputation": "random", "amputation_time": seconds / 2}
                    if cond == "amputation"
                    else {}
                )
                name = "-".join([plane, cond] + [_label(f, v) for f, v in point.items()])
                groups.append(st.Group(name=name, trials=trials, **point, **extra, **amp))
    return tuple(groups)


def sensitivity_study(
    preset: str = "quick",
    *,
    robots: tuple[int, ...] | None = None,
    seconds: float | None = None,
    trials: int | None = None,
    planes=PLANES,
    conditions=CONDITIONS,
    grid: dict | None = None,
    **study_fields,
) -> st.Study:
    """The sensitivity study of ``preset`` (PRESETS), validated; keywords override it.

    grid: {plane: {field: values}} replacing the preset's planes (e.g. a 2 x 2 plane in tests).
    """
    p = PRESETS[preset]
    seconds = float(seconds if seconds is not None else p["seconds"])
    grid = {**{k: p[k] for k in PLANES}, **(grid or {})}
    groups = grid_groups(grid, trials or p["trials"], seconds, planes, conditions)
    study = st.Study(
        name=NAME,
        kind="sensitivity",
        groups=groups,
        robots=tuple(robots or p["robots"]),
        seconds=seconds,
        save_series=SAVE_SERIES,
        **study_fields,
    )
    return validation.validate(study, f"sensitivity preset {preset!r}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="sweeps/sensitivity.py", description=__doc__.split("\n\n")[0]
    )
    options.add_arguments(parser, NAME)
    parser.add_argument(
        "--write-spec",
        type=pathlib.Path,
        help="write the study (JSON, options applied) here and exit",
    )
    args = parser.parse_args(argv)
    # A preset is built here (with the horizon, so the amputation stays at half of it), then
    # the other options set their fields in it, as in every sweep (options.from_args).
    try:
        base = None if args.spec else sensitivity_study(args.preset, seconds=args.seconds)
        study = options.from_args(NAME, args, base=base)
    except schema.StudyError as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")
    if args.write_spec is not None:
        args.write_spec.write_text(json.dumps(studyfile.to_dict(study), indent=1) + "\n")
        print(f"wrote {args.write_spec} ({len(study.groups)} groups); run it with --spec")
        return 0
    n = len(tb.expand(study, study.robots[0]))
    print(
        f"sensitivity {args.spec or args.preset}: {len(study.groups)} grid points x conditions, "
        f"{n} trials per robot, robots {list(study.robots)}"
    )
    return cli.run_sweep(NAME, args, parser, study=study)


if __name__ == "__main__":
    sys.exit(main())
