"""Core layer: the robots, one leg's controller and sensing, the closed loop and its engines
(:mod:`mjx_legs.core.engines`: MJX and MuJoCo's C engine), metrics, one trial.

Imports nothing of the other layers (study, analysis, presentation, cli); tests/test_layers.py
checks it.
"""
