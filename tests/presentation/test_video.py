"""Offscreen rendering of the 4-legged robot from synthetic poses (no MJX compile).

Needs a working offscreen OpenGL backend (``video.gl_backend``: Mesa's software EGL on a CPU
machine, packages libegl1 libegl-mesa0 libgl1-mesa-dri); the rendering tests skip, saying so,
where none works.
"""

import numpy as np
import pytest

from mjx_legs import cli
from mjx_legs.core import robots
from mjx_legs.presentation import video

N_LEGS = 4
W, H = 160, 120


@pytest.fixture(scope="module")
def robot():
    return robots.load_robot(N_LEGS)


@pytest.fixture(scope="module")
def backend():
    try:
        return video.gl_backend()
    except video.RenderError as e:
        pytest.skip(f"no offscreen OpenGL backend: {e}")


def _masks(n_frames, contact=True, active=True):
    shape = (n_frames, N_LEGS)
    return np.full(shape, contact), np.full(shape, active)


def test_frame_indices_pick_nearest_record():
    dt = 1 / 27
    np.testing.assert_array_equal(video.frame_indices(54, dt, 27), np.arange(54))
    # 2 s at 13.5 Hz: every second record, the frame at t = 2 k dt is record 2 k - 1.
    np.testing.assert_array_equal(video.frame_indices(54, dt, 13.5), np.arange(1, 54, 2))
    idx = video.frame_indices(270, dt, 30)  # 10 s at 30 fps
    assert len(idx) == 300 and idx[0] == 0 and idx[-1] == 269
    assert np.all(np.diff(idx) >= 0)
    t_frame, t_record = (np.arange(300) + 1) / 30, (idx + 1) * dt
    assert np.max(np.abs(t_frame - t_record)) <= dt / 2 + 1e-12, "nearest record"
    assert len(video.frame_indices(1, dt, 30)) == 1


def test_render_model_keeps_layout(robot):
    m = video.render_model(robot, 1280, 720)
    ref = robot.mj_model
    assert (m.nq, m.nbody, m.ngeom) == (ref.nq, ref.nbody, ref.ngeom)
    np.testing.assert_array_equal(m.geom_bodyid, ref.geom_bodyid)
    assert m.vis.global_.offwidth >= 1280 and m.vis.global_.offheight >= 720


def test_frames_shape_dtype_and_contact_colours(robot, backend):
    qpos = np.tile(robot.stand_qpos, (2, 1))
    stance, active = _masks(2, contact=True)
    swing, _ = _masks(2, contact=False)
    # fps = 27 draws every record once.
    a = video.render_trial(robot, qpos, stance, active, fps=27, width=W, height=H)
    b = video.render_trial(robot, qpos, swing, active, fps=27, width=W, height=H)
    assert a.shape == (2, H, W, 3) and a.dtype == np.uint8
    assert a.std() > 10, "not a blank image"
    changed = np.any(a[0] != b[0], axis=-1)  # (H, W) pixels of the marked tibiae and feet
    assert changed.sum() > 20, "stance and swing legs look the same"
    pa, pb = a[0][changed].astype(int), b[0][changed].astype(int)
    assert np.mean(pa[:, 1] > pa[:, 0]) > 0.8, "stance pixels are green (G > R)"
    assert np.mean(pb[:, 0] > pb[:, 1]) > 0.8, "swing pixels are orange (R > G)"


def test_disabled_leg_is_red_and_camera_tracks(robot, backend):
    qpos = np.tile(robot.stand_qpos, (2, 1))
    contact, active = _masks(2)
    active[1, 0] = False  # L1 disabled in the second frame
    f = video.render_trial(robot, qpos, contact, active, fps=27, width=W, height=H)
    changed = np.any(f[0] != f[1], axis=-1)
    assert changed.sum() > 20, "the disabled leg is not marked"
    red = f[1][changed].astype(int)
    assert np.mean((red[:, 0] > red[:, 1] + 60) & (red[:, 0] > red[:, 2] + 60)) > 0.5

    # Walking 1 m (four checker squares) forward leaves the tracked image unchanged, while a
    # raised leg changes it.
    moved = qpos.copy()
    moved[1, 0] += 4 * video.CHECKER_SIZE
    moved[1, robot.leg_qpos_adr[0, 1]] += 0.8
    g = video.render_trial(robot, moved, contact, _masks(2)[1], fps=27, width=W, height=H)
    still = qpos.copy()
    still[1, 0] += 4 * video.CHECKER_SIZE
    h = video.render_trial(robot, still, contact, _masks(2)[1], fps=27, width=W, height=H)
    assert np.mean(np.abs(h[1].astype(int) - h[0])) < 1.0, "camera follows the robot"
    assert np.mean(np.any(g[1] != g[0], axis=-1)) > 0.002, "the raised leg shows"


def test_write_video(tmp_path, robot, backend):
    from PIL import Image, ImageSequence

    qpos = np.tile(robot.stand_qpos, (6, 1))
    qpos[:, robot.leg_qpos_adr[0, 1]] += np.linspace(0, 0.8, 6)
    contact, active = _masks(6)
    frames = video.render_trial(robot, qpos, contact, active, fps=27, width=W, height=H)
    gif = video.write_video(frames, tmp_path / "sub" / "legs4.gif", fps=27)
    assert gif.stat().st_size > 1000
    with Image.open(gif) as back:
        assert (back.n_frames, back.size) == (6, (W, H))
    gif30 = video.write_video(frames, tmp_path / "legs4-30fps.gif", fps=30)
    with Image.open(gif30) as back:
        delays = [ImageSequence.Iterator(back)[k].info["duration"] for k in range(6)]
    assert sum(delays) == 200, f"6 frames at 30 fps last 0.2 s, delays {delays} ms"
    try:
        video.check_video_path("x.mp4")
    except video.RenderError as e:
        pytest.skip(f"MP4 not checked: {e}")
    mp4 = video.write_video(frames[:, :-1, :-1], tmp_path / "legs4.MP4", fps=27)  # odd size
    assert mp4.stat().st_size > 1000
    # Streamed straight from the renderer, frame by frame.
    stream = video.iter_frames(robot, qpos, contact, active, fps=27, width=W, height=H)
    assert len(stream) == 6
    streamed = video.write_video(stream, tmp_path / "streamed.mp4", fps=27)
    assert streamed.stat().st_size > 1000


def test_bad_inputs_fail_clearly(tmp_path, robot):
    frames = np.zeros((2, 8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="unknown video format '.avi'"):
        video.write_video(frames, tmp_path / "x.avi", fps=10)
    with pytest.raises(ValueError, match="uint8"):
        video.write_video(frames.astype(float), tmp_path / "x.gif", fps=10)
    with pytest.raises(ValueError, match="frame sizes differ"):
        video.write_video([frames[0], frames[0, :4]], tmp_path / "x.gif", fps=10)
    with pytest.raises(ValueError, match="too high for a GIF"):
        video.write_video(frames, tmp_path / "x.gif", fps=60)
    with pytest.raises(ValueError, match="no frames"):
        video.write_video([], tmp_path / "x.gif", fps=10)
    qpos = np.tile(robot.stand_qpos, (2, 1))
    contact, active = _masks(2)
    with pytest.raises(ValueError, match="contact must be"):
        video.render_trial(robot, qpos, contact[:, :2], active)
    with pytest.raises(ValueError, match="qpos must be"):
        video.render_trial(robot, qpos[:, :5], contact, active)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--legs", "5"], "--legs"),
        (["--amputation", "L9"], "unknown leg 'L9'"),
        (
            ["--amputation", "L1", "--amputation-time", "20", "--seconds", "10"],
            "amputation_time = 20.0: before the end",
        ),
        (["--out", "clip.avi"], "unknown video format"),
        (["--fps", "0"], "--fps must be >= 1"),
        (["--fps", "60", "--out", "clip.gif"], "too high for a GIF"),
    ],
)
def test_cli_validates_before_compiling(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["video", *argv])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_no_gl_backend_says_what_to_install(monkeypatch):
    for var in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(video, "_backend", None)
    monkeypatch.setattr(video, "_probe", lambda name: f"no {name} here")
    with pytest.raises(video.RenderError, match="egl: no egl here; osmesa: no osmesa here"):
        video.gl_backend()
    with pytest.raises(video.RenderError, match="libegl1 libegl-mesa0 libgl1-mesa-dri"):
        video.gl_backend()


def test_video_on_the_c_engine(tmp_path, backend, capsys, monkeypatch):
    """``video --engine c`` simulates its trial on MuJoCo's C engine: no MJX program."""
    from mjx_legs.core import rollout as ro

    def refuse(*args, **kwargs):
        raise AssertionError("make_rollout was called: --engine c must not compile MJX")

    monkeypatch.setattr(ro, "make_rollout", refuse)
    out = tmp_path / "legs4.gif"
    argv = ["video", "--robots", "4", "--seconds", "0.5", "--engine", "c", "--fps", "10"]
    assert cli.main([*argv, "--width", "64", "--height", "48", "--out", str(out)]) == 0
    assert "simulated on the c engine" in capsys.readouterr().out
    assert out.stat().st_size > 500
