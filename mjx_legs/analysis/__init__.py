"""Analysis layer: summaries, the study's claims and the fidelity ablation's table, computed from
results files. Imports the core and study layers only.
"""
