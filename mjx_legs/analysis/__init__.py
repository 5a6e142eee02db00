"""Analysis layer: summaries, the study's claims and the explanations of their verdicts, the
sensitivity table and the fidelity ablation's table, computed from results files. Imports the
core and study layers only.
"""
