"""The intact study of docs/model.md §5 (study format: mjx_legs/study/studyfile.py).

    python sweeps/intact.py --preset quick --out results/quick        # CPU, a few minutes
    python sweeps/intact.py --preset paper --out results/paper        # docs/model.md §5 sizes (GPU)
    python sweeps/intact.py --spec sweeps/intact.toml --robots 6 --trials 64

Prints a per-robot, per-group summary table at the end (mjx_legs/analysis/summary.py).
Rerunning the same command resumes: finished chunks are skipped.
"""

import pathlib
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/intact.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.cli import sweep_main

if __name__ == "__main__":
    sys.exit(sweep_main("intact"))
