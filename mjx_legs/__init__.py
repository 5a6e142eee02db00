"""mjx_legs: decentralized neural locomotion control of multi-legged robots in JAX + MuJoCo MJX."""

import contextlib
import io

__version__ = "0.1.0"

# mujoco.mjx probes for its optional MuJoCo Warp backend on import and prints "Failed to import
# warp" and "Failed to import mujoco_warp" when the warp package is absent. mjx_legs uses MJX's
# JAX implementation unless Settings.physics is "warp" (which says itself that warp-lang is
# missing), so the messages are noise: import MJX once here with those lines dropped, anything
# else kept.
_out = io.StringIO()
with contextlib.redirect_stdout(_out):
    from mujoco import mjx as _mjx  # noqa: F401
for _line in _out.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
        print(_line)
del _out
