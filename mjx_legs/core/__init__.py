"""Core layer: the robots, one leg's controller and sensing, the closed loop, metrics, one trial.

Imports nothing of the other layers (study, analysis, presentation, cli); tests/test_layers.py
checks it.
"""
