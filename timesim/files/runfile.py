"""HDF5 run files: append-as-you-go, crash-safe checkpoints, readable at any moment.

Layout (``schema`` 1; every dataset has a ``units`` attribute, SI, "1" when
dimensionless, "" for labels; time-like axes first, members last)::

    /config                     UTF-8 string: the effective TOML of the run
    root attributes             kind = "run", schema, timesim_version, numpy/numba/
                                h5py/hdf5 versions, created_utc, dt_s, n_members, ...
    /static/<name>              written once: x, h0, C_100, passive_rms, trace_x, ...
    /series/<name>              extendable, chunked, compressed ([output] compression;
                                default gzip level 1 + shuffle, traces uncompressed):
                                rows appended as the run goes (t, traces, C(x,t), m(x,t),
                                batch means); attribute ``names`` of /series lists them
    /checkpoint/slot0, slot1    two complete checkpoints (full state, RNG states,
                                accumulators, status, row counts of every series)
    /checkpoint/active          0-d int64: the slot holding the latest checkpoint
    /status, /message           convenience copies of the active slot's status
    /C                          ensemble-mean C(x) of the latest checkpoint (so a run
                                file is a valid [activity] profile ``path``)

Crash safety. The file is written in HDF5's single-writer/multiple-reader (SWMR)
mode (libver "latest"), in which the library orders its metadata writes so that
the file on disk is consistent at every moment, and a checkpoint is committed in
three steps: the buffered series rows are appended, the *inactive* slot is
overwritten and flushed, then the one-element ``active`` pointer is switched and
flushed. A process killed at any moment (SIGKILL included) leaves the previous
or the new checkpoint complete and pointed to; series rows past the pointed
slot's counts are ignored by readers and discarded on resume. A new file
appears under its final name only once its first checkpoint is on disk.

A writer opens the file directly in SWMR-write mode (never in a plain write
mode, whose on-disk state is not consistent), readers open it without taking
HDF5's file lock (so a reader never blocks a writer's open). Until the file is
closed cleanly it must be read with ``h5py.File(path, "r", swmr=True)`` (HDF5
marks it "open for writing"); :func:`open_run` and :func:`read_run` do this
automatically, and :meth:`RunWriter.reopen` (used by resume) rewrites a file
left by a crash into a clean copy first (tmp file + atomic rename; an HDF5 file
whose writer died cannot be appended to in place). Durability is against
process death, not power loss (no fsync). Layout in full: docs/files.md (Run files).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np

from timesim.files.integrity import check_hdf5

SCHEMA = 1
STATUS_LEN = 16
MESSAGE_LEN = 4096
GZIP_LEVEL = 1          # the fastest level; shuffle first (cost: benchmarks/run_io.py)
CHUNK_BYTES = 1 << 20   # target size of one series chunk
FLUSH_BYTES = 64 << 20  # write buffered rows once they exceed this, even between checkpoints
STATUSES = ("running", "completed", "interrupted", "unstable", "failed")
# slot datasets the integrity record leaves out: the ones a failure rewrites in place
# (status, message), the writer's identity and wall time (so that two runs of one config
# have one record)
UNDIGESTED = ("status", "message", "written_utc", "pid", "host", "wall_s", "digest")
REQUIRED_STATIC = ("x", "C0", "threshold")   # static datasets every run file has
SPACE_MARGIN = 8 << 20  # bytes left free beyond a write's estimate (metadata, chunk rounding)
_FILTERS = {"gzip": dict(compression="gzip", compression_opts=GZIP_LEVEL, shuffle=True),
            "lzf": dict(compression="lzf", shuffle=True),
            "none": {}}


def _h5():
    import h5py
    return h5py


def _fixed(text: str, n: int) -> np.bytes_:
    raw = text.encode("utf-8")[:n]
    return np.bytes_(raw)


def _text(v) -> str:
    if isinstance(v, np.ndarray):
        v = v[()]
    if isinstance(v, (bytes, np.bytes_)):
        return bytes(v).decode("utf-8", "replace")
    return str(v)


def versions() -> dict:
    """Versions that decide bit-identity (stored as root attributes of a run file)."""
    import h5py
    import numba

    from timesim.version import __version__
    return {"timesim_version": __version__, "numpy_version": np.__version__,
            "numba_version": numba.__version__, "h5py_version": h5py.__version__,
            "hdf5_version": h5py.version.hdf5_version}


def _series_chunks(row_shape, itemsize):
    row = int(np.prod(row_shape, dtype=np.int64)) * itemsize
    n = max(1, min(4096, CHUNK_BYTES // max(row, 1)))
    return (n, *row_shape)


class DiskFullError(OSError):
    """The run file's disk has too little free space for the next write; nothing of that
    write was made, so the file holds its last checkpoint intact."""


def ensure_space(path: Path, nbytes: int) -> None:
    """DiskFullError unless the file system of ``path`` has ``2 nbytes`` plus
    ``SPACE_MARGIN`` bytes free (checked before every write of a run file: a write that
    fails half-way inside HDF5 is not always reported)."""
    free = shutil.disk_usage(Path(path).parent).free
    need = 2 * int(nbytes) + SPACE_MARGIN
    if free < need:
        raise DiskFullError(errno.ENOSPC, f"{path}: no space for the next write "
                            f"({free / 2**20:.3g} MiB free, ~{need / 2**20:.3g} MiB needed); "
                            "the file keeps its last checkpoint: free space, then "
                            f"`timesim resume {path}`")


def publish(tmp: Path, path: Path, overwrite: bool) -> None:
    """Rename the finished ``tmp`` to ``path``; without ``overwrite`` atomically only if
    ``path`` does not exist (a hard link), so of two writers started together on one new
    path exactly one gets it."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise ValueError(f"{path}: created meanwhile by another process; pass overwrite "
                         "(CLI: --force) to replace it, or resume it") from None
    except OSError:                  # a file system without hard links
        if path.exists():
            raise ValueError(f"{path}: exists; pass overwrite (CLI: --force) to replace "
                             "it, or resume it") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


def pid_alive(pid: int) -> bool:
    """True if process ``pid`` exists on this host (also when it belongs to another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunWriter:
    """Appends series rows and commits checkpoints to one run file (see module doc).

    ``series``: name -> (row_shape, dtype, units, description); ``slot``: name ->
    (shape, dtype, units, description) of the checkpoint contents.
    """

    def __init__(self, f, path: Path):
        self.f = f
        self.path = path
        self.names = [_text(n) for n in f["series"].attrs["names"]]
        self._buf = {n: [] for n in self.names}
        self._buf_bytes = 0
        ck = read_checkpoint(f)    # the latest intact slot (a damaged one is overwritten next)
        self.rows = dict(zip(self.names, ck["rows"].tolist())) if ck \
            else {n: 0 for n in self.names}
        self.active = ck.get("slot", -1)

    # ------------------------------------------------------------------ create
    @classmethod
    def create(cls, path, *, config_text: str, attrs: dict, static: dict, series: dict,
               slot: dict, first: dict, initial: dict | None = None,
               overwrite: bool = False, compression: str = "auto",
               bulky: tuple = ()) -> "RunWriter":
        """Create ``path`` with its first checkpoint ``first`` (name -> value) and the
        series rows ``initial`` already committed; the file appears under ``path`` only
        then (atomic rename). ``compression``: "gzip" | "lzf" | "none" for every series,
        or "auto": gzip except for the ``bulky`` series (chunked, uncompressed)."""
        h5py = _h5()
        path = Path(path)
        ensure_space(path, sum(np.asarray(v[0]).nbytes for v in static.values()))
        if path.exists() and not overwrite:
            raise ValueError(f"{path}: exists; pass overwrite (CLI: --force) to replace it, "
                             "or resume it")
        if path.exists() and is_run_file(path):
            refuse_if_live(path, "replacing it")
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        f = h5py.File(tmp, "w", libver="latest")
        try:
            for k, v in {**versions(), **attrs}.items():
                f.attrs[k] = "none" if v is None else v
            f.attrs["kind"] = "run"
            f.attrs["schema"] = SCHEMA
            f.attrs["created_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(
                timespec="seconds")
            f.create_dataset("config", data=config_text, dtype=h5py.string_dtype("utf-8"))
            g = f.create_group("static")
            for name, (data, units, desc) in static.items():
                arr = np.asarray(data)
                ds = g.create_dataset(name, data=arr)
                ds.attrs["units"] = units
                ds.attrs["description"] = desc
            g = f.create_group("series")
            g.attrs["names"] = np.array([n.encode() for n in series], dtype="S64")
            for name, (row_shape, dtype, units, desc) in series.items():
                dtype = np.dtype(dtype)
                ds = g.create_dataset(
                    name, shape=(0, *row_shape), maxshape=(None, *row_shape), dtype=dtype,
                    chunks=_series_chunks(row_shape, dtype.itemsize),
                    **_FILTERS[("none" if name in bulky else "gzip")
                               if compression == "auto" else compression])
                ds.attrs["units"] = units
                ds.attrs["description"] = desc
            ck = f.create_group("checkpoint")
            full = dict(slot)
            full["rows"] = ((len(series),), np.int64, "1", "valid rows of each series "
                            "(order: /series attribute names)")
            full["status"] = ((), f"S{STATUS_LEN}", "", "run status: " + ", ".join(STATUSES))
            full["message"] = ((), f"S{MESSAGE_LEN}", "", "status message (UTF-8)")
            full["written_utc"] = ((), "S32", "", "time this checkpoint was written")
            full["pid"] = ((), np.int64, "", "process that wrote this checkpoint")
            full["host"] = ((), "S256", "", "host of that process")
            full["digest"] = ((), "S64", "", "integrity record: SHA-256 (hex) of the slot's "
                              "other datasets in name order, but " + ", ".join(UNDIGESTED[:-1]))
            for k in (0, 1):
                sg = ck.create_group(f"slot{k}")
                for name, (shape, dtype, units, desc) in full.items():
                    ds = sg.create_dataset(name, shape=shape, dtype=dtype)
                    ds.attrs["units"] = units
                    ds.attrs["description"] = desc
            ck.create_dataset("active", data=np.int64(-1))
            f.create_dataset("status", shape=(), dtype=f"S{STATUS_LEN}")
            f.create_dataset("message", shape=(), dtype=f"S{MESSAGE_LEN}")
            nC = static["x"][0].shape[0]
            ds = f.create_dataset("C", shape=(nC,), dtype=np.float64)
            ds.attrs["units"] = "1"
            ds.attrs["description"] = ("ensemble-mean C(x) of the latest checkpoint "
                                       "(a valid [activity] profile path)")
            f.swmr_mode = True
            w = cls(f, path)
            for name, rows in (initial or {}).items():
                w.append(name, rows)
            w.checkpoint(first, "running", "")
            publish(tmp, path, overwrite)
            w.path = path
        except BaseException:
            f.close()
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return w

    # ------------------------------------------------------------------ reopen
    @classmethod
    def reopen(cls, path) -> "RunWriter":
        """Open an existing run file for appending (recovering it after a crash)."""
        path = Path(path)
        if not path.exists():
            raise ValueError(f"{path}: no such run file (start a run with `timesim run`)")
        try:
            f = _open_write(path)
        except BlockingIOError:
            raise
        except OSError:          # left open by a dead writer: rewrite a clean copy
            refuse_if_live(path)
            recover(path)
            f = _open_write(path)
        try:
            if _text(f.attrs.get("kind", "")) != "run":
                raise ValueError(f"{path}: not a timesim run file (kind "
                                 f"{_text(f.attrs.get('kind', '?'))!r})")
            for k in (0, 1):
                if f"checkpoint/slot{k}" not in f:
                    raise ValueError(f"{path}: damaged run file (no checkpoint/slot{k})")
            w = cls(f, path)
            if w.active < 0:
                raise ValueError(f"{path}: holds no checkpoint to resume from")
        except BaseException:
            f.close()
            raise
        return w   # rows past the checkpoint's counts are overwritten as the run goes

    # ------------------------------------------------------------------ writing
    def append(self, name: str, rows) -> None:
        """Buffer rows (first axis) for series ``name``; written at the next checkpoint."""
        rows = np.asarray(rows)
        self._buf[name].append(rows)
        self._buf_bytes += rows.nbytes
        if self._buf_bytes > FLUSH_BYTES:
            self.write_rows()

    def write_rows(self) -> None:
        """Write the buffered rows after each series' valid rows (readers see them only
        once a checkpoint counts them)."""
        if self._buf_bytes:
            ensure_space(self.path, self._buf_bytes)
        g = self.f["series"]
        for name, parts in self._buf.items():
            if not parts:
                continue
            data = np.concatenate(parts) if len(parts) > 1 else parts[0]
            ds = g[name]
            n0 = self.rows[name]
            if ds.shape[0] < n0 + data.shape[0]:
                ds.resize(n0 + data.shape[0], axis=0)
            ds[n0:n0 + data.shape[0]] = data.astype(ds.dtype, copy=False)
            self.rows[name] = n0 + data.shape[0]
            parts.clear()
        self._buf_bytes = 0

    def checkpoint(self, values: dict, status: str, message: str = "",
                   C_mean=None) -> None:
        """Commit: buffered rows, then the inactive slot, then the pointer (module doc)."""
        if status not in STATUSES:
            raise ValueError(f"status {status!r}: must be one of {STATUSES}")
        self.write_rows()
        k = 1 - self.active if self.active >= 0 else 0
        sg = self.f[f"checkpoint/slot{k}"]
        for name, v in values.items():
            sg[name][...] = v
        sg["rows"][...] = np.array([self.rows[n] for n in self.names], np.int64)
        sg["status"][...] = _fixed(status, STATUS_LEN)
        sg["message"][...] = _fixed(message, MESSAGE_LEN)
        sg["written_utc"][...] = _fixed(
            _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), 32)
        sg["pid"][...] = os.getpid()
        sg["host"][...] = _fixed(socket.gethostname(), 256)
        sg["digest"][...] = _fixed(slot_digest(sg), 64)
        self.f.flush()
        self.f["checkpoint/active"][...] = k
        self.f.flush()
        self.active = k
        self.f["status"][...] = _fixed(status, STATUS_LEN)
        self.f["message"][...] = _fixed(message, MESSAGE_LEN)
        if C_mean is not None:
            self.f["C"][...] = C_mean
        self.f.flush()

    def mark(self, status: str, message: str) -> None:
        """Set the status and message of the last checkpoint in place (no other write:
        the way to record a failure to write, e.g. a full disk)."""
        for buf in self._buf.values():
            buf.clear()
        self._buf_bytes = 0
        if self.active >= 0:
            sg = self.f[f"checkpoint/slot{self.active}"]
            sg["status"][...] = _fixed(status, STATUS_LEN)
            sg["message"][...] = _fixed(message, MESSAGE_LEN)
        self.f["status"][...] = _fixed(status, STATUS_LEN)
        self.f["message"][...] = _fixed(message, MESSAGE_LEN)
        self.f.flush()

    def close(self) -> None:
        """Close the file (buffered rows not yet committed are dropped)."""
        if self.f:
            self.f.close()
            self.f = None


class MemoryWriter:
    """The :class:`RunWriter` interface, keeping everything in memory (``out=None``)."""

    def __init__(self, series: dict):
        self.names = list(series)
        self.series = {n: [] for n in series}
        self.last = None
        self.status = "running"
        self.message = ""
        self.path = None

    def append(self, name, rows):
        """Keep a copy of ``rows`` (first axis) for series ``name``."""
        self.series[name].append(np.array(rows))

    def checkpoint(self, values, status, message="", C_mean=None):
        """Keep a copy of the checkpoint ``values`` and the status."""
        self.last = {k: np.array(v) for k, v in values.items()}
        self.status, self.message = status, message

    def data(self, name, row_shape, dtype):
        """All rows of series ``name`` as one array (n_rows, *row_shape) of ``dtype``."""
        parts = self.series[name]
        if not parts:
            return np.zeros((0, *row_shape), dtype)
        return np.concatenate(parts).astype(dtype, copy=False)

    def close(self):
        """Nothing to close."""
        pass


# --------------------------------------------------------------------------- reading

def _open_read(path):
    """Read-only, without taking HDF5's file lock, so that a reader never makes a
    writer's open fail; SWMR read while a writer has the file open (or died)."""
    h5py = _h5()
    check_hdf5(path, "run file")
    errors = []
    # SWMR read first: a plain reader that opens the file in the moment before a
    # (resuming) writer opens it in SWMR-write mode can see half-written metadata
    for kw in (dict(swmr=True, locking=False), dict(locking=False), dict(swmr=True), {}):
        try:       # (the locked variants: the same process already holds the file)
            return h5py.File(path, "r", **kw)
        except OSError as e:
            errors.append(e)
    raise errors[0]


def _open_write(path, retry_s: float = 10.0):
    """Open directly in SWMR-write mode (libver latest): the file is never in a
    non-SWMR write state, so a kill at any moment leaves it readable. Retries while
    another process holds the file's lock for a moment."""
    h5py = _h5()
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    t0 = time.monotonic()
    while True:
        try:
            fid = h5py.h5f.open(os.fsencode(str(path)),
                                h5py.h5f.ACC_RDWR | h5py.h5f.ACC_SWMR_WRITE, fapl=fapl)
            return h5py.File(fid)
        except BlockingIOError:
            if time.monotonic() - t0 > retry_s:
                raise
            time.sleep(0.05)


@contextlib.contextmanager
def open_run(path):
    """h5py.File of a run file, read-only; works on a running or crashed run (SWMR)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such run file")
    f = _open_read(path)
    try:
        if _text(f.attrs.get("kind", "")) != "run":
            raise ValueError(f"{path}: not a timesim run file")
        yield f
    finally:
        f.close()


def slot_digest(sg) -> str:
    """SHA-256 (hex) over the name and bytes of every dataset of slot group ``sg`` but
    the ``UNDIGESTED`` ones, in name order."""
    h = hashlib.sha256()
    for name in sorted(sg):
        if name not in UNDIGESTED:
            h.update(name.encode())
            h.update(np.ascontiguousarray(sg[name][()]).tobytes())
    return h.hexdigest()


def slot_damage(sg) -> str:
    """Why slot group ``sg`` cannot be trusted, or "" if it is intact (a slot of a file
    written before integrity records existed has none and counts as intact)."""
    if "digest" not in sg:
        return ""
    recorded = _text(sg["digest"][()])
    if not recorded:
        return "never written"
    if recorded != slot_digest(sg):
        return "its data do not match its integrity record"
    return ""


def read_checkpoint(f) -> dict:
    """The active slot as a dict (arrays; status/message/host as str), or the other slot
    (the previous checkpoint) when the active one is damaged, with ``damaged`` saying
    so; {} if none was written. ValueError naming the file if both are damaged."""
    active = int(f["checkpoint/active"][()])
    if active < 0:
        return {}
    if active not in (0, 1):
        raise ValueError(f"{f.filename}: checkpoint/active = {active}: must be 0 or 1 "
                         "(damaged run file)")
    why = {}
    for k in (active, 1 - active):
        sg = f[f"checkpoint/slot{k}"]   # KeyError if a writer's commit hides it a moment
        why[k] = slot_damage(sg)
        if why[k]:
            continue
        out = {}
        for name in sg:
            ds = sg[name]
            v = ds[()]
            out[name] = _text(v) if ds.dtype.kind == "S" else v
        out["slot"] = k
        if k != active:
            out["damaged"] = (f"checkpoint slot{active} is damaged ({why[active]}); "
                              f"using the previous checkpoint (slot{k})")
        return out
    raise ValueError(f"{f.filename}: both checkpoints are damaged (slot{active}: "
                     f"{why[active]}; slot{1 - active}: {why[1 - active]}); the run cannot "
                     "be resumed or trusted")


READ_RETRIES = 5    # reads of a file a writer is committing to, before giving up


def _retry_read(read):
    """``read()``, retried a few times (50, 100, .. ms apart) on KeyError/OSError: a SWMR
    reader can catch a live writer mid-commit, when an object is briefly unreadable."""
    for attempt in range(READ_RETRIES):
        try:
            return read()
        except (KeyError, OSError):
            if attempt == READ_RETRIES - 1:
                raise
            time.sleep(0.05 * (attempt + 1))


def read_run(path) -> dict:
    """Everything in a run file: ``attrs``, ``config``, ``static``, ``series`` (valid rows
    only), ``checkpoint`` (the active slot), ``units`` (name -> units). Safe while a
    writer is running (:func:`_retry_read`). ValueError naming the file when a part of
    it is missing (a damaged file)."""
    try:
        return _retry_read(lambda: _read_run_once(path))
    except KeyError as e:
        raise ValueError(f"{path}: damaged run file ({e.args[0] if e.args else e})") from None


def _read_run_once(path) -> dict:
    with open_run(path) as f:
        ck = read_checkpoint(f)
        names = [_text(n) for n in f["series"].attrs["names"]]
        rows = dict(zip(names, ck["rows"].tolist())) if ck else {n: 0 for n in names}
        units = {}
        static = {}
        for name, ds in f["static"].items():
            static[name] = ds[()]
            units[name] = _text(ds.attrs.get("units", ""))
        missing = [n for n in REQUIRED_STATIC if n not in static]
        if missing:
            raise ValueError(f"{path}: damaged run file (no static/{missing[0]})")
        series = {}
        for name in names:
            ds = f["series"][name]
            series[name] = ds[:rows[name]]
            units[name] = _text(ds.attrs.get("units", ""))
        attrs = {k: (_text(v) if isinstance(v, (bytes, str, np.bytes_)) else
                     (v.item() if isinstance(v, np.generic) else v))
                 for k, v in f.attrs.items()}
        return {"attrs": attrs, "config": _text(f["config"][()]), "static": static,
                "series": series, "checkpoint": ck, "units": units}


def _checkpoint_of(path) -> dict:
    with open_run(path) as f:
        return read_checkpoint(f)


def refuse_if_live(path: Path, action: str = "resuming") -> None:
    """ValueError if the run file ``path`` is being written by another live process on
    this host (its checkpoint says running and names that process)."""
    ck = _retry_read(lambda: _checkpoint_of(path))
    if ck and ck.get("status") == "running" and ck.get("host") == socket.gethostname() \
            and int(ck.get("pid", -1)) != os.getpid() and pid_alive(int(ck["pid"])):
        raise ValueError(f"{path}: is being written by process {int(ck['pid'])}, still "
                         f"running; stop it (SIGTERM) before {action}")


def is_run_file(path) -> bool:
    """True if ``path`` is an HDF5 file whose root attribute ``kind`` is "run"."""
    try:
        with _open_read(path) as f:
            return _text(f.attrs.get("kind", "")) == "run"
    except (OSError, ValueError):
        return False


def recover(path) -> None:
    """Rewrite a run file left open by a dead writer into a clean copy (atomic replace)."""
    h5py = _h5()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.recover")
    try:
        with _open_read(path) as src, h5py.File(tmp, "w", libver="latest") as dst:
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            for name in src:
                src.copy(src[name], dst, name=name)
            ck = read_checkpoint(dst)
            if ck:                                  # drop rows past the checkpoint
                names = [_text(n) for n in dst["series"].attrs["names"]]
                for n, rows in zip(names, ck["rows"].tolist()):
                    if dst["series"][n].shape[0] != rows:
                        dst["series"][n].resize(rows, axis=0)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
