"""Study results: chunk files while a study runs, one netCDF file per study and robot after.

Why xarray + netCDF (HDF5, through h5netcdf): every array carries named axes (``trial``,
``leg``, ``time``, ...) and coordinates (each trial's seed, mode, rates, noise, amputation
pattern, friction...), so selections read ``ds.walk_speed_end.where(ds.mode == "fixed")`` instead of
index bookkeeping; the study spec, versions and model hash travel inside the file as
attributes; files open lazily (only the variables touched are read, so a 500-trial file with
time series loads in milliseconds); and netCDF/HDF5 is a standard format that any language
(C, Fortran, Julia, R, MATLAB, ...) reads without this package.

Final file ``<out>/<study>-legs<n>.nc``, dimensions:
  trial (N), leg (L), leg2 (L), series (S <= N), time (T'), xyz (3), neuron (2).
Coordinates on ``trial``: every column of :class:`mjx_legs.study.table.TrialTable`
  (``table.COLUMNS``, derived from the parameters' declarations in mjx_legs/study/spec.py), with
  the declared unit as ``units``: seed, group, mode, a_slow, a_fast, b_slow, b_fast,
  alpha_fixed, learn, noise_std, friction, joint_jitter, yaw_jitter, amputation_time,
  amputation_mode, n_amputated, pattern, model, body, sensing, and ``disabled`` (trial, leg).
  A trial without a disabled leg (``n_amputated`` 0, ``pattern`` "") has no amputation; its
  amputation_time and amputation_mode are its group's settings and had no effect.
Data variables: the per-trial metrics of :func:`mjx_legs.core.metrics.trial_metrics` on (trial,),
  (trial, leg) or (trial, leg, leg2), with their ``units`` (METRIC_UNITS): walk_speed_pre,
  walk_speed_end [m/s] (along the body's current heading), turn_rate_pre, turn_rate_end
  [deg/s], speed_pre, speed_end [m/s] (net displacement along the initial heading),
  heading_change [rad] (unwrapped: a full circle is 2 pi), ...; heading_track [rad] on
  (trial, heading_time), the unwrapped heading every second (``heading_time`` [s] after the
  first record);
  time series of the saved trials on (series, time, ...):
  pos (xyz), yaw, up_z, o (leg, neuron), alpha, load, f_pred, error, expected, contact, active.
  ``series`` holds the global trial index of each saved trial (``ds.alpha.sel(series=12)``);
  ``time`` [s] the record times kept (every ``series_every``-th record).
Attributes: study (canonical JSON of the whole study), study_name, n_legs, run_key,
  package_version, git_commit, model_hash, jax_version, jaxlib_version, mujoco_version,
  mujoco_mjx_version, platform, device_kind, n_devices, n_processes, chunk_size, tile,
  record_dt [s], series_every, gait_classes.

Chunk files ``<out>/<study>-legs<n>.chunks/chunk-00012-<key>.npz`` (numpy ``.npz``): arrays
``trial`` (n,), ``m.<metric>`` (n, ...), ``series_trial`` (s,), ``s.<field>`` (s, T', ...) and
``key``. Written to a temporary name and moved into place with ``os.replace``, so a chunk file
either exists complete or not at all.

Files of an older version lack the metrics added since (STAND_INS: the walking speed, the
turn rate and the heading track; without the heading track, a file's heading_change is wrapped
to (-pi, pi], where a full circle reads as no turn): :func:`load` warns of them
(:class:`OlderFileWarning`), analyses read metrics through :func:`metric`, which gives such a
file's stand-in (the net speed along the initial heading for the walking speed, NaN for the
turn rate and the heading track), and :func:`older_version_note` says so in a table's notes.
"""

from __future__ import annotations

import os
import pathlib
import tempfile
import warnings

import numpy as np
import xarray as xr

from mjx_legs.core import metrics
from mjx_legs.core.gaits import GAIT_CLASSES

CHUNK_DIGITS = 5  # chunk-00012: up to 100 000 chunks per study and robot
# Compression of every variable in the final file (zlib level 4: most of the gain of level 9
# at a fraction of the time; series of contact flags and smooth signals shrink several-fold).
COMPRESSION = {"zlib": True, "complevel": 4}

# Record fields saved as time series, with their dimensions after (series, time).
SERIES_DIMS = {
    "pos": ("xyz",),
    "yaw": (),
    "up_z": (),
    "o": ("leg", "neuron"),
    "alpha": ("leg",),
    "feedback": ("leg",),
    "load": ("leg",),
    "f_pred": ("leg",),
    "error": ("leg",),
    "expected": ("leg",),
    "contact": ("leg",),
    "active": ("leg",),
}
SERIES_UNITS = {"pos": "m", "yaw": "rad"}

METRIC_UNITS = {
    "walk_speed_pre": "m/s",
    "walk_speed_end": "m/s",
    "turn_rate_pre": "deg/s",
    "turn_rate_end": "deg/s",
    "speed_pre": "m/s",
    "speed_end": "m/s",
    "heading_change": "rad",
    "heading_track": "rad",
    "gait_time": "s",
    "readapt_time": "s",
    "rel_phase_pre": "rad",
    "rel_phase_end": "rad",
    "wave_lag_pre": "rad",
    "wave_lag_end": "rad",
}
# Metrics that files of an older version lack, with the variable read in their place (None:
# NaN): the walking speed falls back to the net speed along the initial heading.
STAND_INS = {
    "walk_speed_pre": "speed_pre",
    "walk_speed_end": "speed_end",
    "turn_rate_pre": None,
    "turn_rate_end": None,
    "heading_track": None,
}
# Per-trial metrics with a dimension of their own (the others are (trial,), (trial, leg) or
# (trial, leg, leg2) by their rank).
METRIC_DIMS = {"heading_track": ("trial", "heading_time")}


# --- Chunk files ------------------------------------------------------------------------------


def chunk_dir(out_dir: pathlib.Path, study_name: str, n_legs: int) -> pathlib.Path:
    return pathlib.Path(out_dir) / f"{study_name}-legs{n_legs}.chunks"


def result_path(out_dir: pathlib.Path, study_name: str, n_legs: int) -> pathlib.Path:
    return pathlib.Path(out_dir) / f"{study_name}-legs{n_legs}.nc"


def chunk_path(directory: pathlib.Path, index: int, key: str) -> pathlib.Path:
    return pathlib.Path(directory) / f"chunk-{index:0{CHUNK_DIGITS}d}-{key}.npz"


def atomic_write(path: pathlib.Path, write) -> None:
    """Call ``write(tmp_path)``, fsync, then ``os.replace`` the temporary file onto ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_chunk(path: pathlib.Path, chunk: dict[str, np.ndarray], key: str) -> None:
    """Write one chunk atomically. chunk: ``trial``, ``m.*``, ``series_trial``, ``s.*`` arrays."""

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, key=np.array(key), **chunk)

    atomic_write(pathlib.Path(path), write)


def read_chunk(path: pathlib.Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != "key"}


def concat_chunks(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate chunks (in trial order) along their first axis.

    Chunks without saved time series lack the ``s.*`` arrays; the others are concatenated.
    """
    keys = dict.fromkeys(k for c in chunks for k in c)
    return {k: np.concatenate([c[k] for c in chunks if k in c]) for k in keys}


# --- The final dataset ------------------------------------------------------------------------


def build_dataset(
    table,
    results: dict[str, np.ndarray],
    leg_names: tuple[str, ...],
    times: np.ndarray,
    attrs: dict,
) -> xr.Dataset:
    """The results of one study on one robot as a Dataset.

    table: :class:`mjx_legs.study.table.TrialTable` (N trials); results: concatenated chunks (rows
    in trial order); leg_names: (L,); times: (T',) [s] of the saved series; attrs: metadata.
    """
    if not np.array_equal(results["trial"], table.trial):
        raise ValueError("chunk results do not cover the trials 0..N-1 in order")
    coords = {
        "trial": table.trial,
        "leg": list(leg_names),
        "leg2": list(leg_names),
        "series": results["series_trial"].astype(np.int64),
        "time": times.astype(np.float64),
        "xyz": ["x", "y", "z"],
        "neuron": [1, 2],
    }
    for name, col in table.columns().items():
        if name != "trial":
            coords[name] = (("trial", "leg") if col.ndim == 2 else ("trial",), col)
    data = {}
    for key, value in results.items():
        if key.startswith("m."):
            name = key[2:]
            dims = METRIC_DIMS.get(name, ("trial", "leg", "leg2")[: value.ndim])
            data[name] = xr.Variable(dims, value, _metric_attrs(name))
            if name == "heading_track":  # the track's nominal times after the first record
                track = np.arange(value.shape[1]) * metrics.HEADING_TRACK_S
                coords["heading_time"] = ("heading_time", track, {"units": "s"})
        elif key.startswith("s."):
            name = key[2:]
            dims = ("series", "time") + SERIES_DIMS[name]
            data[name] = xr.Variable(dims, value, _unit_attrs(SERIES_UNITS.get(name)))
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    for name, unit in table.units().items():
        ds[name].attrs["units"] = unit
    ds["time"].attrs["units"] = "s"
    return ds


def _unit_attrs(unit: str | None) -> dict:
    return {"units": unit} if unit else {}


def _metric_attrs(name: str) -> dict:
    attrs = _unit_attrs(METRIC_UNITS.get(name))
    if name.startswith("gait_class"):
        attrs["flag_values"] = np.arange(len(GAIT_CLASSES), dtype=np.int32)
        attrs["flag_meanings"] = " ".join(GAIT_CLASSES)
    return attrs


# --- Files of an older version ---------------------------------------------------------------


class OlderFileWarning(UserWarning):
    """A results file of an older version lacks a metric; its stand-in is read (``metric``)."""


def lacking(ds: xr.Dataset) -> tuple[str, ...]:
    """The metrics of STAND_INS that ``ds`` lacks (a file of an older version); () if none."""
    return tuple(name for name in STAND_INS if name not in ds.variables)


def older_version_note(ds: xr.Dataset) -> str:
    """'' for a file with every metric; else what is read in place of those it lacks, e.g.
    "intact: a results file of an older version, without walk_speed_*, turn_rate_*; the walking
    speed reads speed_* (net speed along the initial heading); turn_rate_*: not measured"."""
    missing = lacking(ds)
    if not missing:
        return ""

    def names(metrics):  # walk_speed_pre, walk_speed_end -> walk_speed_*
        windows = ("_pre", "_end")
        short = (f"{m.rsplit('_', 1)[0]}_*" if m.endswith(windows) else m for m in metrics)
        return ", ".join(dict.fromkeys(short))

    text = f"{ds.attrs.get('study_name', 'results')}: a results file of an older version"
    text += f", without {names(missing)}"
    if read := [STAND_INS[m] for m in missing if STAND_INS[m]]:
        text += f"; the walking speed reads {names(read)} (net speed along the initial heading)"
    if nan := [m for m in missing if not STAND_INS[m] and m != "heading_track"]:
        text += f"; {names(nan)}: not measured"
    if "heading_track" in missing:
        text += "; heading_change is wrapped to ±180° (a full circle reads as no turn)"
    return text


def metric(ds: xr.Dataset, name: str) -> xr.DataArray:
    """``ds[name]``; for a metric of STAND_INS that ``ds`` lacks (a file of an older version),
    its stand-in on (trial,) (NaN where there is none). ``load`` warns of such a file, and the
    tables that read it print ``older_version_note``."""
    if name in ds.variables or name not in STAND_INS:
        return ds[name]
    stand_in = STAND_INS[name]
    if stand_in is None:
        values = np.full(ds.sizes["trial"], np.nan)
        out = xr.DataArray(values, coords={"trial": ds["trial"].values}, dims=("trial",))
    else:
        out = ds[stand_in].copy()
    out.attrs = dict(_metric_attrs(name), comment=f"older file, stand-in: {stand_in or 'NaN'}")
    return out.rename(name)


def write_dataset(ds: xr.Dataset, path: pathlib.Path) -> pathlib.Path:
    """Write ``ds`` to netCDF (h5netcdf) atomically; returns ``path``."""
    path = pathlib.Path(path)
    encoding = {
        name: dict(COMPRESSION)
        for name, var in ds.variables.items()
        if var.dtype.kind in "fiub" and var.ndim > 0
    }
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="h5netcdf", encoding=encoding))
    return path


def load(path: str | os.PathLike, lazy: bool = True) -> xr.Dataset:
    """Open a results file: ``ds = mjx_legs.study.store.load("results/intact-legs6.nc")``.

    Lazy by default (variables are read when used); ``lazy=False`` reads everything and closes
    the file. A file of an older version, without metrics added since (STAND_INS), is read as
    it is, with an OlderFileWarning: analyses read their stand-ins (``metric``).
    """
    ds = xr.open_dataset(path, engine="h5netcdf")
    if note := older_version_note(ds):
        warnings.warn(f"{path}: {note}", OlderFileWarning, stacklevel=2)
    if lazy:
        return ds
    with ds:
        return ds.load()


def read_attrs(path: pathlib.Path) -> dict:
    """The global attributes of a results file, numpy scalars as Python numbers ({} if the
    file is missing or unreadable)."""
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return {k: v.item() if isinstance(v, np.generic) else v for k, v in ds.attrs.items()}
    except (OSError, ValueError):
        return {}


def read_attr(path: pathlib.Path, name: str) -> str | None:
    """One global attribute of a results file (None if the file or attribute is missing)."""
    return read_attrs(path).get(name)


def trials_csv(paths, out: str | os.PathLike) -> pathlib.Path:
    """Per-trial scalar metrics of results files as one CSV (one row per trial and file).

    Columns: study (the file's study name), n_legs, the trial coordinates (group, model,
    pattern, ...), every scalar metric, and the leg means of the per-leg metrics
    (``<name>_mean``). Written atomically.
    """
    import pandas as pd

    frames = []
    for p in paths:
        ds = load(p)
        cols = {"study": pathlib.Path(p).stem.rsplit("-legs", 1)[0], "n_legs": ds.sizes["leg"]}
        for name, var in ds.coords.items():
            if var.dims == ("trial",):
                cols[name] = var.values
        for name, var in ds.data_vars.items():
            if var.dims == ("trial",):
                cols[name] = var.values
            elif var.dims == ("trial", "leg"):
                cols[f"{name}_mean"] = np.nanmean(var.values, axis=1)
        frames.append(pd.DataFrame(cols))
    out = pathlib.Path(out)
    text = pd.concat(frames, ignore_index=True).to_csv(index=False, float_format="%.6g")
    atomic_write(out, lambda tmp: pathlib.Path(tmp).write_text(text))
    return out
