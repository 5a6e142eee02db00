"""Offscreen rendering of one trial to MP4 or GIF: ``mjx-legs video``.

``render_trial`` replays recorded ``qpos`` through the C engine (``mj_forward`` per frame) and
draws it with ``mujoco.Renderer`` from a camera that tracks the robot's root segment. Each
leg's tibia and foot are green in stance and orange in swing (a bare foot sphere is too small
to read at video size); once a leg is disabled its limbs turn red and its foot grey. Colours
are set per frame in the ``geom_rgba`` of a private render model (:func:`render_model`), never
in ``robot.mj_model`` (shared, cached), and the model is built once per video, not per frame.

OpenGL backend. MuJoCo picks its GL backend from ``MUJOCO_GL`` when ``mujoco`` is first
imported (``mujoco/rendering/classic/gl_context.py``); unset, it means GLFW, which needs a
display. mjx_legs imports ``mujoco`` everywhere, long before a video is asked for, so setting
``MUJOCO_GL`` here would be too late. Instead, when ``MUJOCO_GL`` is unset, :func:`gl_backend`
tries each headless backend once in a child process (a PyOpenGL platform cannot be changed
once loaded, so a failed attempt in this process would rule out the next one) and our
renderers use the first that draws:

1. ``egl``: the GPU's EGL on a GPU machine; on a CPU machine Mesa's software EGL device
   (llvmpipe). Needs ``libegl1 libegl-mesa0 libgl1-mesa-dri`` and no display.
2. ``osmesa``: Mesa's off-screen software renderer. Needs ``libosmesa6``.
3. ``glfw``, only if a display is set (``DISPLAY`` or ``WAYLAND_DISPLAY``).

An explicit ``MUJOCO_GL`` (set before Python starts) is always respected.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import itertools
import math
import os
import pathlib
import subprocess
import sys
import time
import warnings

import jax
import mujoco
import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import engines, robots
from mjx_legs.core.robots import Robot
from mjx_legs.study import options, presets, provenance, schema
from mjx_legs.study import table as tb

# --- Markings [rgba] ----------------------------------------------------------------------
STANCE_RGBA = (0.15, 0.8, 0.2, 1.0)  # foot on the ground (Record.contact)
SWING_RGBA = (1.0, 0.55, 0.0, 1.0)  # foot in the air
DISABLED_LIMB_RGBA = (0.85, 0.1, 0.1, 1.0)  # limbs of a leg whose controller is off
DISABLED_FOOT_RGBA = (0.35, 0.35, 0.35, 1.0)

# Floor checker [m]: without a texture a tracking camera shows no motion at all.
CHECKER_SIZE = 0.25

VIDEO_SUFFIXES = (".mp4", ".gif")
GIF_MAX_FPS = 50  # [Hz] a 20 ms delay, the shortest that GIF players honour


class RenderError(RuntimeError):
    """No offscreen OpenGL backend works, or a video writer is not installed."""


# ------------------------------------------------------------------------------------------
# OpenGL backend
# ------------------------------------------------------------------------------------------

HEADLESS_BACKENDS = ("egl", "osmesa")

_INSTALL_HINT = (
    "install Mesa's software EGL (Debian/Ubuntu: apt-get install -y libegl1 libegl-mesa0 "
    "libgl1-mesa-dri; no MUJOCO_GL needed) or OSMesa (apt-get install -y libosmesa6, then "
    "MUJOCO_GL=osmesa); on an NVIDIA machine the driver's EGL is used with MUJOCO_GL=egl"
)

# Renders a tiny scene: the same steps as a real render, in a child process.
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
with mujoco.Renderer(m, 8, 8) as r:
    r.update_scene(mujoco.MjData(m))
    assert r.render().shape == (8, 8, 3)
"""

_backend: str | None = None


def _probe(name: str) -> str | None:
    """None if backend ``name`` renders in a fresh process, else the reason it does not."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = name
    try:
        # close_fds=False lets Python spawn without fork() (posix_spawn): no JAX fork warning.
        out = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            close_fds=False,
        )
    except subprocess.TimeoutExpired:
        return "timed out"
    if out.returncode == 0:
        return None
    lines = [x for x in out.stderr.strip().splitlines() if x.strip()]
    return lines[-1] if lines else f"exit status {out.returncode}"


def gl_backend() -> str:
    """The OpenGL backend renders use: ``MUJOCO_GL`` if set, else the first that works.

    Chosen once per process (see the module docstring). Raises :class:`RenderError` saying
    what to install when no backend works.
    """
    global _backend
    if _backend is None:
        requested = os.environ.get("MUJOCO_GL", "").strip().lower()
        if requested:
            _backend = requested
        else:
            candidates = list(HEADLESS_BACKENDS)
            if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
                candidates.append("glfw")
            failures = []
            for name in candidates:
                reason = _probe(name)
                if reason is None:
                    _backend = name
                    break
                failures.append(f"{name}: {reason}")
            else:
                raise RenderError(
                    "no offscreen OpenGL backend works here ("
                    + "; ".join(failures)
                    + "); "
                    + _INSTALL_HINT
                )
    return _backend


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` on the backend of :func:`gl_backend`."""
    from mujoco.rendering.classic import gl_context

    name = gl_backend()
    chosen = gl_context.GLContext
    if name in ("egl", "osmesa", "glfw"):
        # mujoco chose its context class when first imported, most likely before MUJOCO_GL
        # was decided; hand this renderer the class of the backend chosen here instead.
        chosen = importlib.import_module(f"mujoco.{name}").GLContext
    default, gl_context.GLContext = gl_context.GLContext, chosen
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:
        raise RenderError(f"cannot render with MUJOCO_GL={name}: {e}; {_INSTALL_HINT}") from e
    finally:
        gl_context.GLContext = default


# ------------------------------------------------------------------------------------------
# Rendering
# ------------------------------------------------------------------------------------------


def render_model(robot: Robot, width: int, height: int) -> mujoco.MjModel:
    """The robot's model for drawing: a checkered floor, a sun that follows the robot and a
    framebuffer of the frame size.

    Only assets, lights and visual settings change, so bodies, joints, geoms and ``qpos`` are
    laid out exactly as in ``robot.mj_model``.
    """
    spec = mujoco.MjSpec.from_string(robot.xml)
    spec.add_texture(
        name="checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.82],
        rgb2=[0.62, 0.62, 0.62],
        width=64,
        height=64,
    )
    textures = [""] * int(mujoco.mjtTextureRole.mjNTEXROLE)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "checker"
    # texuniform: texrepeat counts repeats per metre; one texture holds 2 x 2 squares.
    repeat = 1.0 / (2 * CHECKER_SIZE)
    spec.add_material(name="floor", textures=textures, texrepeat=[repeat, repeat], texuniform=True)
    # The model's sun is fixed in the world, and so is the region its shadow map covers: a
    # robot that walked a metre away lost its shadow. Hang it on the root body instead,
    # tracking the robot's centre of mass at a fixed world offset.
    root = mujoco.mj_id2name(robot.mj_model, mujoco.mjtObj.mjOBJ_BODY, robot.root_body)
    for sun in list(spec.worldbody.lights):
        spec.body(root).add_light(
            pos=sun.pos,
            dir=sun.dir,
            type=sun.type,
            diffuse=sun.diffuse,
            specular=sun.specular,
            ambient=sun.ambient,
            castshadow=sun.castshadow,
            mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        )
        spec.delete(sun)
    floor = spec.geom("floor")
    floor.material = "floor"
    floor.rgba = [1.0, 1.0, 1.0, 1.0]
    spec.visual.global_.offwidth = max(width, spec.visual.global_.offwidth)
    spec.visual.global_.offheight = max(height, spec.visual.global_.offheight)
    # Half MuJoCo's default shadow map: a software (llvmpipe) render spends much of its time
    # on the shadow map, and at video sizes the smaller map loses nothing visible.
    spec.visual.quality.shadowsize = 2048
    return spec.compile()


def leg_geoms(robot: Robot) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per leg, the geom ids marked by contact (tibia and foot) and all of its geoms."""
    m = robot.mj_model

    def body_geoms(name, parts):
        bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{name}_{p}") for p in parts]
        return np.flatnonzero(np.isin(m.geom_bodyid, bodies))

    lower = [body_geoms(n, ("tibia",)) for n in robot.leg_names]
    whole = [body_geoms(n, ("coxa", "femur", "tibia")) for n in robot.leg_names]
    return lower, whole


def frame_indices(n_records: int, record_dt: float, fps: float) -> np.ndarray:
    """(T',) index of the record nearest each output frame, the video at ``fps`` [Hz].

    Record ``i`` is at ``(i + 1) * record_dt`` [s]; output frame ``k`` at ``(k + 1) / fps``.
    The video lasts as long as the records (``T' = floor(n_records * record_dt * fps)``, at
    least 1); frames repeat when ``fps`` exceeds the record rate.
    """
    n_out = max(1, math.floor(n_records * record_dt * fps + 1e-9))
    t = (np.arange(n_out) + 1) / fps
    return np.clip(np.round(t / record_dt).astype(int) - 1, 0, n_records - 1)


def tracking_camera(
    robot: Robot, distance: float | None = None, azimuth: float = 225.0, elevation: float = -30.0
) -> mujoco.MjvCamera:
    """A camera that follows the root segment's subtree (the whole robot's centre of mass).

    azimuth, elevation [deg]: MuJoCo's convention (azimuth 0 looks along +x); the default
    looks from the robot's front left (+x, +y) and 30 degrees above; the camera does not turn
    with the robot. distance [m]: defaults to a view of the whole robot.
    """
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = robot.root_body
    cam.distance = 0.5 + 0.35 * robot.n_segments if distance is None else distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_trial(
    robot: Robot,
    qpos: np.ndarray,
    contact: np.ndarray,
    active: np.ndarray,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    *,
    record_dt: float = 1.0 / ctl.CONTROL_HZ,
    camera: mujoco.MjvCamera | None = None,
) -> np.ndarray:
    """Frames of one recorded trial, at ``fps``.

    qpos: (T, nq) joint positions, one row per record (``Record.qpos``).
    contact: (T, L) bool, foot on the ground (``Record.contact``): tibia and foot green,
      else orange.
    active: (T, L) bool, leg controller running (``Record.active``): if not, red limbs and
      a grey foot.
    fps [Hz]: frames per second of the video; the record nearest each frame is drawn.
    width, height [px]: frame size.
    record_dt [s]: time between records (``Settings.record_dt``; 1/27 s by default).
    camera: defaults to :func:`tracking_camera`.
    Returns (T', height, width, 3) uint8 RGB frames, ``T'`` from :func:`frame_indices`
    (:func:`iter_frames` yields them one at a time, for long trials).
    """
    frames = iter_frames(
        robot, qpos, contact, active, fps, width, height, record_dt=record_dt, camera=camera
    )
    out = np.empty((len(frames), height, width, 3), np.uint8)
    for k, frame in enumerate(frames):
        out[k] = frame
    return out


class _Frames:
    """The frames of :func:`iter_frames`: an iterable with a length, rendered on demand."""

    def __init__(self, render, n):
        self._render, self._n = render, n

    def __len__(self):
        return self._n

    def __iter__(self):
        return self._render()


def iter_frames(
    robot: Robot,
    qpos: np.ndarray,
    contact: np.ndarray,
    active: np.ndarray,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    *,
    record_dt: float = 1.0 / ctl.CONTROL_HZ,
    camera: mujoco.MjvCamera | None = None,
) -> _Frames:
    """The frames of :func:`render_trial` as an iterable of (height, width, 3) uint8 arrays
    with a ``len``, rendered one at a time while iterated (arguments are checked now)."""
    qpos = np.asarray(qpos, np.float64)
    contact = np.asarray(contact, bool)
    active = np.asarray(active, bool)
    n, n_legs, nq = len(qpos), robot.n_legs, robot.mj_model.nq
    if qpos.ndim != 2 or qpos.shape[1] != nq or n == 0:
        raise ValueError(f"qpos must be (T, {nq}) for {n_legs} legs, T >= 1, got {qpos.shape}")
    for name, x in (("contact", contact), ("active", active)):
        if x.shape != (n, n_legs):
            raise ValueError(f"{name} must be (T, L) = {(n, n_legs)}, got {x.shape}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1 [px], got {v!r}")
    index = frame_indices(n, record_dt, fps)
    cam = tracking_camera(robot) if camera is None else camera

    def render():
        model = render_model(robot, width, height)
        lower, whole = leg_geoms(robot)
        feet = np.array([model.geom(f"{name}_foot").id for name in robot.leg_names])
        base_rgba = model.geom_rgba.copy()
        data = mujoco.MjData(model)
        with make_renderer(model, height, width) as renderer:
            for i in index:
                data.qpos[:] = qpos[i]
                mujoco.mj_forward(model, data)  # positions and subtree_com for the camera
                rgba = base_rgba.copy()
                for leg in range(n_legs):
                    if not active[i, leg]:
                        rgba[whole[leg]] = DISABLED_LIMB_RGBA
                        rgba[feet[leg]] = DISABLED_FOOT_RGBA
                    else:
                        rgba[lower[leg]] = STANCE_RGBA if contact[i, leg] else SWING_RGBA
                model.geom_rgba[:] = rgba
                renderer.update_scene(data, camera=cam)
                yield renderer.render()

    return _Frames(render, len(index))


# ------------------------------------------------------------------------------------------
# Writing
# ------------------------------------------------------------------------------------------


def check_video_path(path: str | pathlib.Path, fps: float | None = None) -> None:
    """Check that a video can be written to ``path`` at ``fps`` [Hz] before rendering it.

    Raises ``ValueError`` for a suffix other than .mp4 / .gif or a bad ``fps``, and
    :class:`RenderError` if the writer it needs is not installed (.mp4: imageio +
    imageio-ffmpeg; .gif: Pillow, which matplotlib already brings).
    """
    suffix = pathlib.Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"unknown video format {pathlib.Path(path).suffix or '(no suffix)'!r} for {path}; "
            f"use one of {', '.join(VIDEO_SUFFIXES)}"
        )
    if fps is not None and not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if suffix == ".gif" and fps is not None and fps > GIF_MAX_FPS:
        raise ValueError(
            f"fps {fps:g} is too high for a GIF (players stretch delays under 20 ms); "
            f"use at most {GIF_MAX_FPS} or write an .mp4"
        )
    needs = {".mp4": ("imageio", "imageio_ffmpeg"), ".gif": ("PIL",)}[suffix]
    missing = [m for m in needs if importlib.util.find_spec(m) is None]
    if missing:
        pip = {"imageio": "imageio", "imageio_ffmpeg": "imageio-ffmpeg", "PIL": "pillow"}
        raise RenderError(
            f"writing {suffix} needs {', '.join(pip[m] for m in missing)}: pip install "
            + " ".join(pip[m] for m in missing)
        )


def write_video(frames, path: str | pathlib.Path, fps: float) -> pathlib.Path:
    """Write ``frames`` at ``fps`` [Hz]; the format follows the suffix of ``path``.

    frames: (T, H, W, 3) uint8 array, or an iterable of (H, W, 3) uint8 frames such as
      :func:`iter_frames` (an MP4 is then written without holding the video in memory).
    .mp4: H.264 (yuv420p; an odd width or height is padded by one pixel) via imageio-ffmpeg.
    .gif: via Pillow, looping, at most ``GIF_MAX_FPS``. GIF delays are whole centiseconds
      (30 fps alternates 30 and 40 ms), and Pillow merges repeated consecutive frames into
      one longer frame; the video's length is kept either way.
    Returns ``path``; its folder is created.
    """
    path = pathlib.Path(path)
    check_video_path(path, fps)
    if isinstance(frames, np.ndarray) and frames.ndim != 4:
        raise ValueError(f"frames must be a (T, H, W, 3) uint8 array, got {frames.shape}")

    shape = None

    def checked():
        nonlocal shape
        for frame in frames:
            frame = np.asarray(frame)
            if shape is None:
                shape = frame.shape
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[-1] != 3:
                raise ValueError(
                    f"each frame must be an (H, W, 3) uint8 array, got {frame.dtype} {frame.shape}"
                )
            if frame.shape != shape:
                raise ValueError(f"frame sizes differ: {frame.shape} after {shape}")
            yield frame

    stream = checked()
    first = next(stream, None)
    if first is None:
        raise ValueError("no frames to write")
    stream = itertools.chain([first], stream)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        import imageio.v2 as imageio

        h, w, _ = first.shape
        pad = ((0, h % 2), (0, w % 2), (0, 0))
        writer = imageio.get_writer(
            path,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
        )
        # imageio-ffmpeg starts ffmpeg (at the first frame) with fork + exec; JAX warns about
        # any fork in a process where it runs, but nothing runs in the child before exec.
        with warnings.catch_warnings(), writer:
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            for frame in stream:
                writer.append_data(np.pad(frame, pad, mode="edge"))
    else:
        from PIL import Image

        # GIF delays are whole centiseconds: alternate them (30 fps: 30, 40, 30 ms) so the
        # video keeps its length instead of rounding every frame the same way.
        images = [Image.fromarray(f) for f in stream]
        ends = np.round(np.arange(1, len(images) + 1) * 100.0 / fps)
        delays = (10 * np.diff(ends, prepend=0.0)).astype(int).tolist()  # [ms]
        images[0].save(path, save_all=True, append_images=images[1:], duration=delays, loop=0)
    return path


# ------------------------------------------------------------------------------------------
# mjx-legs video
# ------------------------------------------------------------------------------------------


# One trial of 10 s, the legs lost at 5 s (the trial study of mjx-legs walk, shorter).
VIDEO = presets.trial_study_base("video", {"seconds": 10.0}, {"amputation_time": 5.0})


def add_cli(sub) -> None:
    """``mjx-legs video``: the trial options of ``mjx-legs walk`` (mjx_legs.study.options)."""
    p = sub.add_parser(
        "video",
        help="run one trial and render it offscreen to an .mp4 or .gif (tracking camera)",
        description="Tibia and foot are green in stance, orange in swing; disabled legs turn red.",
    )
    options.add_trial_arguments(p, VIDEO, exclude=("trials",))
    p.add_argument(
        "--out", type=pathlib.Path, default=None, help="default results/video/legs<N>.mp4"
    )
    p.add_argument("--fps", type=options.positive_int("--fps"), default=30)
    p.add_argument("--width", type=options.positive_int("--width"), default=640, help="[px]")
    p.add_argument("--height", type=options.positive_int("--height"), default=480, help="[px]")
    p.add_argument("--distance", type=options.nonneg("--distance"), default=None, help="camera [m]")
    p.add_argument("--azimuth", type=float, default=225.0, help="camera [deg]")
    p.add_argument("--elevation", type=float, default=-30.0, help="camera [deg]")
    p.set_defaults(func=video)


def video(args) -> int:
    """``mjx-legs video``: trial 0 of the one-group study of the options (options.trial_study),
    the trial ``mjx-legs walk`` runs first with the same options, rendered."""
    study = options.trial_study(args)
    if len(study.robots) != 1:
        raise schema.StudyError(
            f"command line: study.robots = {list(study.robots)}: one leg count (a video shows "
            "one robot)"
        )
    table = tb.expand(study, study.robots[0])
    robot = robots.load_robot(table.n_legs, *table.variants[0])
    out = args.out or pathlib.Path("results/video") / f"legs{robot.n_legs}.mp4"
    # Every check before jax compiles anything: parameters, format and writer, GL backend.
    params = jax.tree.map(lambda x: x[0], table.params(np.array([0])))
    if args.distance is not None and args.distance <= 0:
        raise ValueError(f"--distance must be > 0, got {args.distance}")
    try:
        check_video_path(out, args.fps)
        backend = gl_backend()
    except RenderError as e:
        print(f"mjx-legs video: error: {e}", file=sys.stderr)
        return 1

    settings = dataclasses.replace(study.settings(), record_qpos=True)
    key = provenance.trial_keys(study.seed, table.trial[:1])[0]  # = walk's trial 0
    t0 = time.perf_counter()
    # A batch of one trial on the study's engine (the C engine runs one trial in this process).
    batch = jax.tree.map(lambda x: np.asarray(x)[None], params)
    record = engines.get(study.engine).run_trials(robot, settings, batch, key[None])
    rec = jax.tree.map(lambda x: x[0], record)
    t_sim = time.perf_counter() - t0

    t0 = time.perf_counter()
    camera = tracking_camera(robot, args.distance, args.azimuth, args.elevation)
    frames = iter_frames(
        robot,
        rec.qpos,
        rec.contact,
        rec.active,
        args.fps,
        args.width,
        args.height,
        record_dt=settings.record_dt,
        camera=camera,
    )
    try:
        write_video(frames, out, args.fps)
    except RenderError as e:
        print(f"mjx-legs video: error: {e}", file=sys.stderr)
        return 1
    t_render = time.perf_counter() - t0
    dx, dy = rec.pos[-1, :2] - rec.pos[0, :2]
    print(
        f"{robot.n_legs}-legged robot, {study.seconds:g} s, mode {study.groups[0].mode}: "
        f"simulated on the {study.engine} engine in "
        f"{t_sim:.1f} s (with compile); root moved {dx:+.2f} m in x, {dy:+.2f} m in y\n"
        f"{len(frames)} frames at {args.fps} fps rendered with MUJOCO_GL={backend} and "
        f"written in {t_render:.1f} s"
    )
    print(f"wrote {out}")
    return 0
