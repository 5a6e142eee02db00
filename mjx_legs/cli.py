"""Command line: ``mjx-legs walk`` (a few trials, summary + figure) and the study commands.

Every argument is validated before anything is compiled: a bad value fails in milliseconds
with a message naming it, not after a minute of XLA compilation.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

from mjx_legs import controller as ctl
from mjx_legs import robots


def _nonneg(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v >= 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {text!r}")
        return v

    return parse


def _positive(name):
    def parse(text):
        v = _nonneg(name)(text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text!r}")
        return v

    return parse


def _positive_int(name):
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


def _model(text):
    from mjx_legs import rollout as ro

    try:
        ro.parse_model(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def add_trial_arguments(p: argparse.ArgumentParser, *, seconds=30.0, at=15.0) -> None:
    """The options that describe one trial (read back by :func:`trial_params`)."""
    p.add_argument("--legs", type=_legs, default=6, help="even leg count >= 4 (study: 4, 6, 8, 20)")
    p.add_argument("--seconds", type=_positive("--seconds"), default=seconds, help="simulated [s]")
    p.add_argument(
        "--model",
        type=_model,
        default=None,
        help="body and sensing (docs/model.md), e.g. lab, as_written, lab-servo "
        "(default: lab-body_joint)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--amputate", default="", help="legs to disable, e.g. L1,R2")
    p.add_argument("--at", type=_nonneg("--at"), default=at, help="amputation time [s]")
    p.add_argument("--hold", choices=("lift", "fix"), default="lift", help="disabled-leg posture")
    p.add_argument(
        "--learner", choices=[m.name.lower() for m in ctl.LearnerMode], default="adaptive"
    )
    p.add_argument(
        "--alpha", type=_nonneg("--alpha"), default=0.0, help="alpha for --learner fixed"
    )
    for flag, field in (
        ("--As", "a_slow"),
        ("--Af", "a_fast"),
        ("--Bs", "b_slow"),
        ("--Bf", "b_fast"),
    ):
        p.add_argument(flag, type=_nonneg(flag), default=None, dest=field, help=f"override {field}")
    p.add_argument("--noise", type=_nonneg("--noise"), default=0.1, help="foot-load noise std")


def _add_walk(sub):
    p = sub.add_parser(
        "walk",
        help="run one or a few closed-loop trials on one robot; print a summary, write a figure",
    )
    add_trial_arguments(p)
    p.add_argument("--trials", type=_positive_int("--trials"), default=1)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/walk"))
    p.set_defaults(func=walk)


def trial_robot(args) -> robots.Robot:
    """The robot of ``args``: its leg count and the body variant its model names."""
    from mjx_legs import rollout as ro

    body, _ = ro.parse_model(args.model or ro.DEFAULT_MODEL)
    return robots.load_robot(args.legs, body)


def trial_params(args, robot):
    """Host-side validation and construction of one trial's parameters (no JAX tracing)."""
    from mjx_legs import rollout as ro
    from mjx_legs import sensing as sn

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


def walk(args) -> int:
    robot = trial_robot(args)
    params = trial_params(args, robot)  # every check happens before jax compiles anything

    import jax
    import jax.numpy as jnp

    from mjx_legs import metrics, plots
    from mjx_legs import rollout as ro

    settings = ro.Settings(seconds=args.seconds)
    rollout = ro.make_rollout(robot, settings)
    times = settings.record_times()

    def trial(p, key):
        rec = rollout(p, key)
        return rec, metrics.rollout_metrics(rec, times, p.disabled, p.amputation_time)

    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (args.trials,) + x.shape), params)
    keys = jax.random.split(jax.random.key(args.seed), args.trials)
    t0 = time.perf_counter()
    compiled = jax.jit(jax.vmap(trial)).lower(batch, keys).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    rec, met = jax.block_until_ready(compiled(batch, keys))
    t_run = time.perf_counter() - t0
    steps = args.trials * settings.n_ticks * settings.substeps
    rec = jax.tree.map(np.asarray, rec)
    met = jax.tree.map(np.asarray, met)

    names = robot.leg_names
    amp_t = args.at if params.disabled.any() else None
    print(
        f"{robot.n_legs}-legged robot, model {args.model or ro.DEFAULT_MODEL}, "
        f"{args.trials} trial(s) x {args.seconds:g} s, learner {args.learner}; "
        f"compile {t_compile:.1f} s, run {t_run:.1f} s "
        f"({steps / t_run:,.0f} physics steps/s on {jax.devices()[0].device_kind})"
    )
    summaries = []
    for i in range(args.trials):
        m = {k: v[i] for k, v in met.items()}
        summaries.append(_summary(m, names, amp_t))
        print(f"\ntrial {i} (seed {args.seed}, key {i}):\n" + summaries[-1]["text"])

    args.out.mkdir(parents=True, exist_ok=True)
    fig = plots.trial_figure(
        times,
        {k: getattr(rec, k)[0] for k in ("alpha", "contact", "active", "o")},
        names,
        amp_t,
        title=f"{robot.n_legs} legs, trial 0, learner {args.learner}",
    )
    png = args.out / f"walk-{robot.n_legs}legs.png"
    fig.savefig(png, dpi=120)
    (args.out / f"walk-{robot.n_legs}legs.json").write_text(
        json.dumps([{k: v for k, v in s.items() if k != "text"} for s in summaries], indent=1)
    )
    print(f"\nwrote {png}")
    return 0


def _summary(m: dict, names, amputation_time) -> dict:
    from mjx_legs.metrics import GAIT_CLASSES

    def deg(x):
        return " ".join(f"{n}:{v:+4.0f}" for n, v in zip(names, np.degrees(x), strict=True))

    def fmt_time(x):
        return "never" if not np.isfinite(x) else f"{x:.1f} s"

    out = {
        "speed_pre": float(m["speed_pre"]),
        "speed_end": float(m["speed_end"]),
        "gait_time": float(m["gait_time"]),
        "gait_pre": GAIT_CLASSES[int(m["gait_class_pre"])],
        "gait_end": GAIT_CLASSES[int(m["gait_class_end"])],
        "alpha_pre": m["alpha_pre"].round(4).tolist(),
        "alpha_end": m["alpha_end"].round(4).tolist(),
        "phase_pre_deg": np.degrees(m["rel_phase_pre"][0]).round(1).tolist(),
        "phase_end_deg": np.degrees(m["rel_phase_end"][0]).round(1).tolist(),
        "fell": bool(m["fell"]),
        "diverged": bool(m["diverged"]),
    }
    lines = []
    if amputation_time is not None:
        out["readapt_time"] = float(m["readapt_time"])
        lines += [
            f"  forward speed  before amputation {m['speed_pre']:+.3f} m/s, "
            f"last 3 s {m['speed_end']:+.3f} m/s",
            f"  gait formed    {fmt_time(m['gait_time'])} ({out['gait_pre']}); "
            f"re-formed {fmt_time(m['readapt_time'])} after the amputation ({out['gait_end']})",
        ]
    else:
        lines += [
            f"  forward speed  last 3 s {m['speed_end']:+.3f} m/s",
            f"  gait formed    {fmt_time(m['gait_time'])}; gait at the end: {out['gait_end']}",
        ]
    lines += [
        f"  alpha (last 3 s{' before amputation' if amputation_time is not None else ''}): "
        + " ".join(f"{n}:{a:.4f}" for n, a in zip(names, m["alpha_pre"], strict=True)),
        f"  phase lag behind {names[0]} [deg], last 3 s: {deg(m['rel_phase_end'][0])}",
        "  duty factor, last 3 s: "
        + " ".join(f"{n}:{d:.2f}" for n, d in zip(names, m["duty_end"], strict=True)),
    ]
    if out["fell"] or out["diverged"]:
        lines.append(f"  FLAGGED: fell={out['fell']} diverged={out['diverged']}")
    out["text"] = "\n".join(lines)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mjx-legs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_walk(sub)
    _add_study_commands(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        parser.exit(2, f"mjx-legs {args.command}: error: {e}\n")


def _add_study_commands(sub):
    """Subcommands provided by other modules (study, report, video) when present."""
    for module in ("mjx_legs.engine", "mjx_legs.report", "mjx_legs.video"):
        try:
            mod = __import__(module, fromlist=["add_cli"])
        except ImportError:
            continue
        if hasattr(mod, "add_cli"):
            mod.add_cli(sub)


if __name__ == "__main__":
    sys.exit(main())
