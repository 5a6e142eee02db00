"""mjx_legs: decentralized neural locomotion control of multi-legged robots in JAX + MuJoCo MJX."""

__version__ = "0.1.0"
