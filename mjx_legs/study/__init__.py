"""Study layer: studies as data, their expansion to trials, and running them (plan, compile, run,
results store, stored executables, provenance). Imports the core layer only.
"""
