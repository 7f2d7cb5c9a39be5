"""The sweep file of :mod:`timesim.commands.sweep`: one HDF5 file per sweep.

Layout (written only by the client, through :class:`SweepFile`)::

    /config, /config_resolved   base config (file + --set), as in timesim.files.results
    root attributes             kind = "sweep", command, options (JSON), axes
                                (JSON [[key, spec], ...]), shape, n_points, n_done,
                                complete, timesim_version, created_utc
    /grid/<key>                 coordinate values of each axis (attribute axis = its
                                position; units are those of the config key)
    /done  (shape)              bool: the point is stored (computed, with any status)
    /status (shape)             int: the command's exit status, -1 while not done
    /points/<flat index>/       one group per stored point: the command's datasets
                                (with units), dataset summary_json (its JSON summary),
                                attributes index, values_json, status, error, wall_s,
                                host, pid, sweep_run, computed_utc
    /stacked/<name>             once complete: each per-point dataset whose shape
                                agrees everywhere, shape (*grid shape, *item shape);
                                NaN where a point lacks it (e.g. an error)
    /summary/<key>              once complete: scalar summary values over the grid

Crash safety: every commit (after each point, or each batch of points finishing
together) copies the file, appends to the copy and renames it over the file, so a
client killed at any moment leaves the previous or the new complete file; a rerun
with the same command, config and grid skips the points already stored. The copy
costs O(file size) per commit (measured with ``benchmarks/sweep_commit.py``:
docs/benchmarks.md, Sweep commits). Layout in full: docs/files.md (Sweep files).
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from pathlib import Path

import numpy as np

from timesim.config.loader import toml_value
from timesim.files.results import resolved_config_text, write_dataset
from timesim.version import __version__


def _utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


class SweepFile:
    """The sweep's HDF5 file (module doc): created or checked against the sweep,
    committed by copy + atomic rename, stacked once complete."""

    def __init__(self, path: Path, shape: tuple, done: np.ndarray):
        self.path = path
        self.shape = shape
        self.done = done

    @classmethod
    def open(cls, path, *, command: str, options: dict, base, axes, n_points: int):
        """Create ``path`` for this sweep, or reopen it if it holds the same sweep
        (command, options, config, grid); otherwise a ValueError saying what differs."""
        import h5py

        path = Path(path)
        shape = tuple(len(a.values) for a in axes)
        ident = {"command": command, "options": json.dumps(options, sort_keys=True),
                 "axes": json.dumps([[a.key, a.spec] for a in axes])}
        if path.exists():
            with h5py.File(path, "r") as f:
                if _text(f.attrs.get("kind", "")) != "sweep":
                    raise ValueError(f"{path}: exists and is not a sweep file; choose "
                                     "another --out")
                for k, v in ident.items():
                    if _text(f.attrs[k]) != v:
                        raise ValueError(f"{path}: holds another sweep ({k} "
                                         f"{_text(f.attrs[k])} here, {v} now); use another "
                                         "--out or delete it")
                if _text(f["config"][()]) != base.text:
                    raise ValueError(f"{path}: holds a sweep of another config; use another "
                                     "--out or delete it")
                done = f["done"][()]
            return cls(path, shape, done)
        text = h5py.string_dtype("utf-8")
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with h5py.File(tmp, "w") as f:
                f.attrs.update(ident | {"kind": "sweep", "timesim_version": __version__,
                                        "created_utc": _utc(), "shape": np.array(shape),
                                        "n_points": n_points, "n_done": 0,
                                        "complete": False})
                f.create_dataset("config", data=base.text, dtype=text)
                f.create_dataset("config_resolved", data=resolved_config_text(base),
                                 dtype=text)
                g = f.create_group("grid")
                for i, a in enumerate(axes):
                    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                  for v in a.values)
                    ds = g.create_dataset(a.key, data=np.array(a.values, float) if numeric
                                          else [toml_value(v) for v in a.values],
                                          dtype=None if numeric else text)
                    ds.attrs.update({"axis": i, "spec": a.spec,
                                     "units": "those of the config key (docs/config.md)"})
                f.create_dataset("done", data=np.zeros(shape, bool))
                f.create_dataset("status", data=np.full(shape, -1, np.int16))
                f.create_group("points")
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return cls(path, shape, np.zeros(shape, bool))

    def commit(self, results, run_id: str) -> None:
        """Store ``results`` [(Point, PointResult)] in one atomic step."""
        import h5py

        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        shutil.copyfile(self.path, tmp)
        try:
            with h5py.File(tmp, "a") as f:
                text = h5py.string_dtype("utf-8")
                for p, r in results:
                    name = f"{p.flat:06d}"
                    if name in f["points"]:   # a point stored twice: keep the first
                        continue
                    g = f["points"].create_group(name)
                    for k, spec in r.datasets.items():
                        write_dataset(g, k, spec[0], spec[1],
                                      description=spec[2] if len(spec) > 2 else None)
                    g.create_dataset("summary_json", data=json.dumps(
                        r.summary, allow_nan=False), dtype=text)
                    g.attrs.update({"index": np.array(p.index, np.int64),
                                    "values_json": json.dumps(list(p.values)),
                                    "status": r.status, "error": r.error,
                                    "wall_s": r.wall_s, "host": r.host, "pid": r.pid,
                                    "sweep_run": run_id, "computed_utc": _utc()})
                    f["done"][p.index] = True
                    f["status"][p.index] = r.status
                done = f["done"][()]
                f.attrs["n_done"] = int(done.sum())
                if done.all():
                    _stack(f)
                    f.attrs["complete"] = True
            os.replace(tmp, self.path)
        finally:
            if tmp.exists():
                tmp.unlink()
        self.done = done


def _stack(f) -> None:
    """/stacked and /summary from the per-point groups (the file is complete)."""
    shape = tuple(int(s) for s in f.attrs["shape"])
    groups = {tuple(int(i) for i in g.attrs["index"]): g for g in f["points"].values()}
    items: dict = {}
    for idx, g in groups.items():
        for name, ds in g.items():
            if name != "summary_json":
                items.setdefault(name, {})[idx] = ds
    for grp in ("stacked", "summary"):
        if grp in f:
            del f[grp]
    st = f.create_group("stacked")
    for name, by_point in items.items():
        first = next(iter(by_point.values()))
        if any(ds.shape != first.shape or ds.dtype != first.dtype
               for ds in by_point.values()):
            continue
        dtype = first.dtype
        if len(by_point) < len(groups) and dtype.kind in "biu":
            dtype = np.dtype(float)
        fill = np.nan if dtype.kind in "fc" else 0
        arr = np.full(shape + first.shape, fill, dtype)
        for idx, ds in by_point.items():
            arr[idx] = ds[()]
        write_dataset(st, name, arr, ds.attrs.get("units", ""),
                      description=ds.attrs.get("description"))
    sm = f.create_group("summary")
    summaries = {idx: json.loads(g["summary_json"][()]) for idx, g in groups.items()}
    keys = {k for s in summaries.values() for k, v in s.items()
            if isinstance(v, (int, float, bool)) or v is None}
    for k in sorted(keys):
        vals = [s.get(k) for s in summaries.values()]
        if not all(isinstance(v, (int, float, bool)) or v is None for v in vals):
            continue
        arr = np.full(shape, np.nan)
        for idx, s in summaries.items():
            v = s.get(k)
            arr[idx] = np.nan if v is None else float(v)
        write_dataset(sm, k, arr, "", description=f"summary key {k!r} per point "
                      "(NaN: absent or null); units as in the command's JSON")


def read_sweep(path) -> dict:
    """A sweep file as plain data: ``attrs``, ``axes`` [(key, values)], ``done``,
    ``status``, ``points`` {multi-index: {"summary", "datasets", "units", "attrs"}},
    ``stacked`` and ``summary`` (empty until complete)."""
    import h5py

    with h5py.File(path, "r") as f:
        attrs = {k: (_text(v) if isinstance(v, (bytes, str)) else v)
                 for k, v in f.attrs.items()}
        axes = sorted(((int(ds.attrs["axis"]), k, ds[()]) for k, ds in f["grid"].items()))
        points = {}
        for g in f["points"].values():
            idx = tuple(int(i) for i in g.attrs["index"])
            points[idx] = {
                "summary": json.loads(g["summary_json"][()]),
                "datasets": {k: ds[()] for k, ds in g.items() if k != "summary_json"},
                "units": {k: _text(ds.attrs.get("units", "")) for k, ds in g.items()
                          if k != "summary_json"},
                "attrs": {k: (_text(v) if isinstance(v, (bytes, str)) else v)
                          for k, v in g.attrs.items()}}
        out = {"attrs": attrs, "axes": [(k, v) for _, k, v in axes],
               "done": f["done"][()], "status": f["status"][()], "points": points}
        for grp in ("stacked", "summary"):
            out[grp] = {k: ds[()] for k, ds in f[grp].items()} if grp in f else {}
    return out
