"""Compare two results directories variable by variable: are the results bit-identical?

    python benchmarks/bit_identity.py BEFORE_DIR AFTER_DIR [--ignore-attr NAME ...]

For every results file ``<study>-legs<n>.nc`` in either directory: every data variable and
coordinate (per-trial metrics, trial parameters, saved time series) must have the same dims,
dtype, shape and values, NaNs equal (``np.array_equal(..., equal_nan=True)``; a ``bits``
column also says whether the raw bytes are the same). Global attributes are compared too,
except provenance that names the run rather than its results (PROVENANCE_ATTRS: run key, git
commit, wall and compile times, where the program came from; more with ``--ignore-attr``).
Prints one table per file and exits 1 on any difference or missing file/variable, else 0.

Encodings changed by design are read through explicit mappings (LEGACY), applied only where the
reference file uses the old encoding and reported under the table: since parameters are declared
once (mjx_legs/study/schema.py), the group key ``noise`` of the ``study`` attribute is
``noise_std``, and a trial without a disabled leg (``n_amputated`` 0, the one encoding of no
amputation) carries its group's ``amputation_time`` and ``amputation_mode`` instead of +inf and
"none". The mapping checks both sides: the old file must hold exactly +inf / "none" there, the
new one exactly the group's setting from its own ``study`` attribute. Studies now record their
kind (the study field ``kind``, the attribute ``study_kind``); a file from before holds neither,
which reads as the kind "" (none) when the new file says "".
"""

from __future__ import annotations

import argparse
import json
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


# Old -> new names of study keys (the results files' ``study`` attribute), per group table.
LEGACY_GROUP_KEYS = {"noise": "noise_std"}
# Study fields added since, with the value a study that predates them has (study attribute and
# the global attribute that records them).
LEGACY_STUDY_FIELDS = {"kind": ""}
LEGACY_ATTRS = {"study_kind": ""}
# Coordinates that had an encoding of "no amputation" of their own: (old value, group key).
LEGACY_NO_AMPUTATION = {"amputation_time": np.inf, "amputation_mode": "none"}


def legacy(a: xr.Dataset, b: xr.Dataset) -> tuple[dict, list[str], bool]:
    """The reference file's values read through the mappings of the module docstring:
    ({variable or "@study": value for the comparison}, notes, mapping consistent)."""
    out, notes, ok = {}, [], True
    if "study" in a.attrs and "study" in b.attrs:
        old, new = json.loads(a.attrs["study"]), json.loads(b.attrs["study"])
        renamed = 0
        for g in old.get("group", []):
            for k_old, k_new in LEGACY_GROUP_KEYS.items():
                if k_old in g and k_new not in g:
                    g[k_new] = g.pop(k_old)
                    renamed += 1
        added = [k for k, v in LEGACY_STUDY_FIELDS.items() if k not in old and new.get(k) == v]
        for k in added:
            old[k] = LEGACY_STUDY_FIELDS[k]
        if renamed or added:
            out["@study"] = json.dumps(old, sort_keys=True, separators=(",", ":"))
        if renamed:
            names = ", ".join(f"{k} -> {v}" for k, v in LEGACY_GROUP_KEYS.items())
            notes.append(f"mapped: study attribute, group keys {names} ({renamed} groups)")
        if added:
            notes.append(f"mapped: study attribute, fields added since: {', '.join(added)}")
        groups = {g["name"]: g for g in new.get("group", [])}
    else:
        groups = {}
    for key, value in LEGACY_ATTRS.items():
        if key not in a.attrs and b.attrs.get(key) == value:
            out[f"@{key}"] = value
            notes.append(f"mapped: attribute {key} added since, {value!r} in a study without it")
    if "n_amputated" not in a or "group" not in a:
        return out, notes, ok
    intact = np.asarray(a.n_amputated.values) == 0
    for name, old_value in LEGACY_NO_AMPUTATION.items():
        if name not in a or name not in b or not intact.any():
            continue
        x, y = np.asarray(a[name].values), np.asarray(b[name].values)
        was_old = np.array([v == old_value for v in x[intact]])
        if not was_old.any():
            continue
        if not was_old.all() or x.shape != y.shape:
            ok = False
            notes.append(f"mapping FAILED: {name} of trials without a disabled leg is mixed")
            continue
        expected = np.array(
            [groups.get(str(g), {}).get(name) for g in np.asarray(a.group.values)[intact]],
            dtype=object,
        )
        got = y[intact]
        match = [
            e is not None and (np.float32(e) == v if name == "amputation_time" else e == v)
            for e, v in zip(expected, got, strict=True)
        ]
        if not all(match):
            ok = False
            notes.append(
                f"mapping FAILED: {name} of trials without a disabled leg is not the group's"
            )
            continue
        mapped = x.copy()
        mapped[intact] = got
        out[name] = mapped
        notes.append(
            f"mapped: {name} of {int(intact.sum())} trials without a disabled leg, "
            f"{old_value!r} -> the group's setting"
        )
    return out, notes, ok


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
        mapped, notes, ok = legacy(a, b)
        for name in dict.fromkeys([*a.variables, *b.variables]):
            kind = "coord" if name in a.coords or name in b.coords else "data"
            if name not in a.variables or name not in b.variables:
                where = "before" if name not in a.variables else "after"
                rows.append((name, kind, "-", "-", "-", f"MISSING in {where}", "-", "-"))
                ok = False
                continue
            va, vb = a[name].variable, b[name].variable
            x, y = np.asarray(mapped.get(name, va.values)), np.asarray(vb.values)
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
            va, vb = (
                mapped.get(f"@{key}", a.attrs.get(key, "<missing>")),
                b.attrs.get(key, "<missing>"),
            )
            equal = np.shape(va) == np.shape(vb) and _values_equal(np.asarray(va), np.asarray(vb))
            ok &= equal
            if not equal:
                rows.append((f"@{key}", "attr", "-", "-", "-", "DIFFERENT", "-",
                             f"{va!r} vs {vb!r}"[:80]))  # fmt: skip
        note = f"{len(present - ignore)} global attributes compared; ignored as provenance: " + (
            ", ".join(sorted(present & ignore)) or "none"
        )
        note = "\n".join([note, *notes])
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
