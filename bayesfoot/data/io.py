"""Reading and writing measurement files (NetCDF4/HDF5 via h5netcdf).

Every read validates the file (:func:`bayesfoot.data.schema.validate`); every
write validates first, writes to a temporary file in the target's directory
and renames it into place with :func:`os.replace`, so a failed write never
leaves a partial file. Writes are deterministic: the same dataset gives the
same bytes (no timestamps are stored; data variables are compressed with
gzip level 4 and byte-shuffle).
"""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

from bayesfoot._files import atomic_write
from bayesfoot.data.schema import validate
from bayesfoot.errors import BayesfootError

ENGINE = "h5netcdf"


def open_netcdf(path: str | os.PathLike) -> xr.Dataset:
    """Read a whole NetCDF file into memory; unreadable files raise BayesfootError."""
    path = Path(path)
    if not path.exists():
        raise BayesfootError(f"{path}: file not found")
    if path.is_dir():
        raise BayesfootError(f"{path}: is a directory, expected a NetCDF file")
    errors = []
    for engine in (ENGINE, None):  # None: let xarray pick (e.g. a NetCDF3 file)
        try:
            with xr.open_dataset(path, engine=engine) as ds:
                return ds.load()
        except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
            errors.append(f"{type(err).__name__}: {err}".splitlines()[0][:200])
    raise BayesfootError(
        f"{path}: cannot be read as NetCDF (truncated, corrupt or not a NetCDF file): {errors[0]}"
    )


def load_measurements(path: str | os.PathLike) -> xr.Dataset:
    """Load and validate a measurement dataset (schema of docs/data.md).

    Raises:
        BayesfootError: "FILE: variable 'NAME': FAULT" for the first fault found.
    """
    return validate(open_netcdf(path), source=str(path))


def _encoding(ds: xr.Dataset) -> dict:
    enc: dict = {}
    for name, var in ds.variables.items():
        e: dict = {}
        if var.dtype.kind == "f":
            e["_FillValue"] = None
        if name in ds.data_vars and var.ndim >= 1:
            e.update(compression="gzip", compression_opts=4, shuffle=True)
        enc[name] = e
    return enc


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write any dataset deterministically and atomically (no validation)."""

    def _write(tmp: Path) -> None:
        try:
            ds.to_netcdf(tmp, engine=ENGINE, encoding=_encoding(ds), invalid_netcdf=False)
        except (OSError, TypeError, ValueError) as err:
            raise BayesfootError(f"{path}: cannot write NetCDF: {err}") from err

    return atomic_write(path, _write)


def save_measurements(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Validate ``ds`` and write it to ``path`` (NetCDF4, atomic, deterministic)."""
    ds = validate(ds, source=str(path))
    return write_netcdf(ds, path)
