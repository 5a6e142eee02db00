"""Compare two results directories variable by variable: are the results bit-identical?

    python benchmarks/bit_identity.py BEFORE_DIR AFTER_DIR [--ignore-attr NAME ...]

For every results file ``<study>-legs<n>.nc`` in either directory: every data variable and
coordinate (per-trial metrics, trial parameters, saved time series) must have the same dims,
dtype, shape and values, NaNs equal (``np.array_equal(..., equal_nan=True)``; a ``bits``
column also says whether the raw bytes are the same). Global attributes are compared too,
except provenance that names the run rather than its results (PROVENANCE_ATTRS: run key, git
commit, wall and compile times, where the program came from; more with ``--ignore-attr``).
Prints one table per file and exits 1 on any difference or missing file/variable, else 0.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np
import xarray as xr

# Attributes that describe how a run went, not what it computed (mjx_legs.study.provenance):
# the run key hashes the source code, so it changes with any code change.
PROVENANCE_ATTRS = (
    "run_key",
    "git_commit",
    "wall_s",
    "compile_wait_s",
    "run_s",
    "chunks_run",
    "program",
)


def _values_equal(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind in "fc":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _same_bytes(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind in "OUS":
        return bool(np.array_equal(a, b))
    return (
        a.shape == b.shape
        and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()
    )


def _max_diff(a: np.ndarray, b: np.ndarray) -> str:
    """Largest |a - b| where they differ ("0" if nowhere; NaNs in the same places agree)."""
    if a.dtype.kind not in "fciub" or a.shape != b.shape or not a.size:
        return "-"
    x, y = a.astype(np.float64), b.astype(np.float64)
    same = (x == y) | (np.isnan(x) & np.isnan(y))
    if same.all():
        return "0"
    with np.errstate(invalid="ignore"):
        d = np.abs(x - y)[~same]
    return f"{np.nanmax(d):.3g}" if np.isfinite(d).any() else "nan/inf"


def compare_file(a_path: pathlib.Path, b_path: pathlib.Path, ignore: set[str]):
    """(rows, attribute note, all equal): a row (name, kind, dims, shape, dtype, equal, bits,
    max |diff|) per variable, then one per differing attribute."""
    rows, ok = [], True
    with (
        xr.open_dataset(a_path, engine="h5netcdf") as a,
        xr.open_dataset(b_path, engine="h5netcdf") as b,
    ):
        for name in dict.fromkeys([*a.variables, *b.variables]):
            kind = "coord" if name in a.coords or name in b.coords else "data"
            if name not in a.variables or name not in b.variables:
                where = "before" if name not in a.variables else "after"
                rows.append((name, kind, "-", "-", "-", f"MISSING in {where}", "-", "-"))
                ok = False
                continue
            va, vb = a[name].variable, b[name].variable
            x, y = np.asarray(va.values), np.asarray(vb.values)
            same_meta = va.dims == vb.dims and x.dtype == y.dtype and x.shape == y.shape
            equal = same_meta and _values_equal(x, y)
            bits = same_meta and _same_bytes(x, y)
            ok &= equal
            dims = ",".join(va.dims) if va.dims == vb.dims else f"{va.dims} vs {vb.dims}"
            dtype = str(x.dtype) if x.dtype == y.dtype else f"{x.dtype} vs {y.dtype}"
            shape = "x".join(map(str, x.shape)) if x.shape == y.shape else f"{x.shape} vs {y.shape}"
            rows.append((name, kind, dims, shape, dtype, "yes" if equal else "DIFFERENT",
                         "yes" if bits else "no", _max_diff(x, y)))  # fmt: skip
        present = set(a.attrs) | set(b.attrs)
        for key in sorted(present - ignore):
            va, vb = a.attrs.get(key, "<missing>"), b.attrs.get(key, "<missing>")
            equal = np.shape(va) == np.shape(vb) and _values_equal(np.asarray(va), np.asarray(vb))
            ok &= equal
            if not equal:
                rows.append((f"@{key}", "attr", "-", "-", "-", "DIFFERENT", "-",
                             f"{va!r} vs {vb!r}"[:80]))  # fmt: skip
        note = f"{len(present - ignore)} global attributes compared; ignored as provenance: " + (
            ", ".join(sorted(present & ignore)) or "none"
        )
    return rows, note, ok


def _table(rows: list[tuple]) -> str:
    head = ("variable", "kind", "dims", "shape", "dtype", "equal", "bits", "max |diff|")
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()  # noqa: E731
    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(r) for r in rows])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="benchmarks/bit_identity.py", description=__doc__.split("\n")[0]
    )
    ap.add_argument("before", type=pathlib.Path, help="results directory (reference)")
    ap.add_argument("after", type=pathlib.Path, help="results directory to compare")
    ap.add_argument(
        "--ignore-attr", action="append", default=[], help="another attribute to ignore"
    )
    args = ap.parse_args(argv)
    ignore = set(PROVENANCE_ATTRS) | set(args.ignore_attr)
    files = sorted({p.name for d in (args.before, args.after) for p in d.glob("*-legs*.nc")})
    if not files:
        print(f"no results files (*-legs<n>.nc) in {args.before} or {args.after}", file=sys.stderr)
        return 2
    all_ok = True
    for name in files:
        a, b = args.before / name, args.after / name
        print(f"\n== {name}")
        if not (a.exists() and b.exists()):
            print(f"MISSING: {a if not a.exists() else b}")
            all_ok = False
            continue
        rows, note, ok = compare_file(a, b, ignore)
        print(_table(rows))
        print(note)
        print(f"-> {'bit-identical' if ok else 'DIFFERENT'}")
        all_ok &= ok
    print(f"\n{len(files)} file(s): {'all identical' if all_ok else 'DIFFERENCES FOUND'}")
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
