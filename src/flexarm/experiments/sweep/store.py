"""[experiments] The result store: ``DIR/metrics.parquet`` (a directory of parquet parts), time series, the spec.

Layout::

    DIR/spec.json                       the spec that wrote the store (resume checks it)
    DIR/metrics.parquet/part-*.parquet  one file per finished chunk (a parquet dataset)
    DIR/timeseries/chunk-*.nc           one NetCDF file per chunk, indexed by case id (if kept)
    DIR/.tmp/                           files being written
    DIR/.lock                           pid and host of the sweep writing the store
    DIR/damaged/                        parts found unreadable, moved aside

One writer at a time: :class:`ResultStore` takes an exclusive lock on
``DIR/.lock`` (``fcntl.flock``, released by the kernel when the process dies,
also on ``kill -9``) and records its pid, host and start time there.  A second
sweep on the same store raises :class:`StoreLocked` naming the holder; a lock
file left by a dead process is taken over with a :class:`StoreWarning`.

Damaged parts: every part is read in full (page checksums verified, written
since this version) and its column types compared with the spec's before a
store is resumed or read; a truncated, garbage or mistyped part is moved to
``DIR/damaged/`` with a one-line :class:`StoreWarning` naming it, and a resumed
sweep runs the cases it held again (they are no longer in the store).

Every file is written under ``DIR/.tmp`` and moved into place with
``os.replace`` after an ``fsync``, the series before the metrics part that
refers to it: a part file is either complete or absent, so SIGINT, SIGTERM or
``kill -9`` lose at most the chunks in flight and never corrupt the store.  A
finished sweep compacts its parts into one file (written first, old parts
removed after); readers drop duplicate case ids, so a crash during compaction
is harmless too.

``pandas.read_parquet("DIR/metrics.parquet")`` reads the table as well;
:func:`load_results` is the supported reader (it unifies columns across
parts and removes duplicates).
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
import warnings
from pathlib import Path

__all__ = ["ResultStore", "load_results", "load_timeseries", "read_store_spec", "StoreLocked", "StoreWarning",
           "StoreLock", "check_parts", "quarantine_parts"]

METRICS_DIR = "metrics.parquet"
SERIES_DIR = "timeseries"
TMP_DIR = ".tmp"
SPEC_FILE = "spec.json"
LOCK_FILE = ".lock"
DAMAGED_DIR = "damaged"


class StoreWarning(UserWarning):
    """Something in a result store was repaired (a damaged part moved aside, a stale lock taken over)."""


class StoreLocked(RuntimeError):
    """The store is being written by another running sweep; ``.holder`` is its lock record (pid, host, ...)."""

    def __init__(self, root, holder: dict):
        self.root = str(root)
        self.holder = holder
        who = (f"pid {holder.get('pid', '?')} on host {holder.get('host', '?')}, started {holder.get('started', '?')}"
               if holder else "another process (no details recorded yet)")
        super().__init__(f"--out = {self.root!r} is being written by another flexarm sweep ({who}): wait for it to "
                         f"finish, or use another output directory; a lock that outlives its process is taken over "
                         f"automatically ({Path(self.root) / LOCK_FILE})")


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError, TypeError):
        return True
    return True


class StoreLock:
    """Exclusive lock of one writer on a store directory (``DIR/.lock``; see the module docstring).

    ``acquire()`` raises :class:`StoreLocked` if another live process holds it.  The lock
    file is kept (emptied) on release, so there is no unlink race between writers.
    """

    def __init__(self, root):
        self.root = Path(root)
        self.path = self.root / LOCK_FILE
        self.fd = None

    @staticmethod
    def _read(fd) -> dict:
        os.lseek(fd, 0, os.SEEK_SET)
        data = b""
        while chunk := os.read(fd, 65536):
            data += chunk
        try:
            record = json.loads(data.decode()) if data.strip() else {}
        except (UnicodeDecodeError, json.JSONDecodeError):
            record = {"garbage": True}
        return record if isinstance(record, dict) else {"garbage": True}

    def acquire(self) -> dict:
        """Take the lock; returns the record of a stale holder taken over (``{}`` if none)."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                import fcntl
            except ImportError:  # pragma: no cover - not POSIX: fall back to the recorded pid
                fcntl = None
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise StoreLocked(self.root, self._read(fd)) from None
                old = self._read(fd)
            else:  # pragma: no cover
                old = self._read(fd)
                if old.get("pid") and old.get("host") == socket.gethostname() and _pid_alive(old["pid"]):
                    raise StoreLocked(self.root, old)
            record = {"pid": os.getpid(), "host": socket.gethostname(),
                      "started": time.strftime("%Y-%m-%d %H:%M:%S %z")}
            os.lseek(fd, 0, os.SEEK_SET)
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps(record).encode())
            os.fsync(fd)
        except BaseException:
            os.close(fd)
            raise
        self.fd = fd
        stale = old if old.get("pid") not in (None, os.getpid()) or old.get("garbage") else {}
        if stale:
            warnings.warn(f"took over the stale lock of {self.root}: pid {stale.get('pid', '?')} on host "
                          f"{stale.get('host', '?')} (started {stale.get('started', '?')}) is no longer running",
                          StoreWarning, stacklevel=3)
        return stale

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.ftruncate(self.fd, 0)
        except OSError:  # pragma: no cover - e.g. the disk went away; the kernel drops the lock on close anyway
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - not supported on this platform
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _atomic_write_bytes(tmp_dir: Path, final: Path, data: bytes) -> None:
    tmp = tmp_dir / f"{final.name}.{uuid.uuid4().hex}.tmp"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _arrow_schema(column_types: dict):
    import pyarrow as pa

    types = {"string": pa.string(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}
    return pa.schema([pa.field(name, types[t]) for name, t in column_types.items()])


def _part_files(root: Path) -> list[Path]:
    d = root / METRICS_DIR
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith((".", "_")))


_ARROW_KINDS = {"string": ("string", "large_string"), "float64": ("double",), "int64": ("int64",), "bool": ("bool",)}


def _read_part(path: Path, column_types: dict | None = None, columns=None):
    """Read a part in full (page checksums verified) and check its columns; ``ValueError`` says what is wrong."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except FileNotFoundError:
        raise
    except (pa.ArrowException, OSError, ValueError, EOFError) as exc:
        raise ValueError(f"unreadable ({' '.join(str(exc).split())[:160]})") from None
    if "case_id" not in table.column_names:
        raise ValueError("no case_id column")
    for name in table.column_names:
        want = (column_types or {}).get(name)
        got = table.schema.field(name).type
        if want is not None and not pa.types.is_null(got) and str(got) not in _ARROW_KINDS.get(want, (want,)):
            raise ValueError(f"column {name!r} has type {got}, the store's spec says {want}")
    if columns is not None:
        table = table.select([c for c in columns if c in table.column_names])
    return table


def check_parts(root, column_types: dict | None = None, columns=None) -> tuple[list, list[tuple[Path, str]]]:
    """Read every part of the store ``root``: ``([(good part, its table), ...], [(damaged part, reason), ...])``.

    ``column_types`` (the spec's, ``spec.json["columns"]``) are checked when given; each kept
    table holds only ``columns`` (default all; every column is read and verified anyway, one
    part at a time, so ``columns=[]`` checks a store in bounded memory).  If a
    part is compacted away by a running sweep while this reads, the parts are listed and
    read again (the compacted file holds its rows).
    """
    for attempt in range(20):
        good, damaged, vanished = [], [], False
        for p in _part_files(Path(root)):
            try:
                good.append((p, _read_part(p, column_types, columns)))
            except FileNotFoundError:
                vanished = True
                break
            except ValueError as exc:
                damaged.append((p, str(exc)))
        if not vanished:
            return good, damaged
        time.sleep(0.05 * (attempt + 1))
    raise OSError(f"could not read {Path(root) / METRICS_DIR}: its parts keep changing")  # pragma: no cover


def quarantine_parts(root, damaged) -> list[Path]:
    """Move damaged parts (and their chunks' time series) to ``root/damaged/``, one :class:`StoreWarning` each."""
    root = Path(root)
    dest = root / DAMAGED_DIR
    moved = []
    for path, reason in damaged:
        dest.mkdir(exist_ok=True)
        target = dest / f"{path.name}.{time.strftime('%Y%m%d%H%M%S')}-{uuid.uuid4().hex[:6]}"
        try:
            os.replace(path, target)
        except FileNotFoundError:  # pragma: no cover - moved by a concurrent reader
            continue
        name = path.name[len("part-"):-len(".parquet")] if path.name.startswith("part-") else None
        series = root / SERIES_DIR / f"chunk-{name}.nc" if name else None
        if series is not None and series.is_file():
            os.replace(series, dest / f"{series.name}.{target.name.rsplit('.', 1)[-1]}")
        moved.append(target)
        warnings.warn(f"damaged part {path} moved to {target}: {reason}; its cases are no longer in the store "
                      "(a resumed sweep runs them again)", StoreWarning, stacklevel=3)
    return moved


def _first_difference(old, new, prefix=""):
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            if k not in old or k not in new:
                return f"{prefix}{k}", old.get(k, "<absent>"), new.get(k, "<absent>")
            d = _first_difference(old[k], new[k], f"{prefix}{k}.")
            if d:
                return d
        return None
    return None if old == new else (prefix.rstrip("."), old, new)


class ResultStore:
    """Incremental, atomic writer of a sweep's results (one instance per running sweep).

    Creating it takes the store's lock (:class:`StoreLock`; :class:`StoreLocked` if another
    sweep holds it) and moves damaged parts aside; :meth:`close` releases the lock.
    """

    def __init__(self, root, spec):
        self.root = Path(root)
        self.spec = spec
        self.column_types = spec.column_types()
        self.schema = _arrow_schema(self.column_types)
        self.tag = f"{time.strftime('%Y%m%d%H%M%S')}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self._count = 0
        self._done = None
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"--out = {str(root)!r} is not allowed: must be a directory (it is a file)")
        spec_path = self.root / SPEC_FILE
        identity = json.loads(json.dumps(spec.store_identity()))
        if spec_path.is_file():
            old = _read_spec_record(spec_path)
            diff = _first_difference(old.get("identity"), identity)
            if diff:
                key, a, b = diff
                raise ValueError(
                    f"--out = {str(root)!r} holds a sweep with {key} = {a!r}, this spec has {key} = {b!r}: "
                    "a store is resumed or extended (more grid values or draws) by the same spec; "
                    "use another output directory for a different experiment"
                )
        elif _part_files(self.root):
            raise ValueError(f"--out = {str(root)!r} holds results but no {SPEC_FILE}: use another output directory")
        self.root.mkdir(parents=True, exist_ok=True)
        self.lock = StoreLock(self.root)
        self.lock.acquire()
        try:
            for d in (self.root / METRICS_DIR, self.root / TMP_DIR):
                d.mkdir(parents=True, exist_ok=True)
            if spec.output["timeseries"]:
                (self.root / SERIES_DIR).mkdir(exist_ok=True)
            self._clean_tmp()
            good, damaged = check_parts(self.root, self.column_types, columns=["case_id"])
            quarantine_parts(self.root, damaged)
            self._done = set()
            for _, t in good:
                self._done.update(t.column("case_id").to_pylist())
            from ..._version import __version__

            record = {"identity": identity, "spec": spec.to_dict(), "n_cases": spec.n_cases,
                      "columns": self.column_types, "flexarm_version": __version__}
            _atomic_write_bytes(self.root / TMP_DIR, spec_path, json.dumps(record, indent=1, default=str).encode())
        except BaseException:
            self.lock.release()
            raise

    def close(self) -> None:
        """Release the store's lock (the store stays readable and resumable)."""
        self.lock.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _clean_tmp(self) -> None:
        # leftovers of a killed writer (this process holds the lock: no other writer is active)
        for p in (self.root / TMP_DIR).iterdir():
            try:
                p.unlink()
            except OSError:  # pragma: no cover
                pass

    # ------------------------------------------------------------------ reading
    def done_ids(self) -> set[str]:
        """Case ids already in the store (of the parts that passed the check when the store was opened)."""
        if self._done is None:  # pragma: no cover - set in __init__
            good, _ = check_parts(self.root, self.column_types, columns=["case_id"])
            self._done = {i for _, t in good for i in t.column("case_id").to_pylist()}
        return set(self._done)

    # ------------------------------------------------------------------ writing
    def write_chunk(self, rows: list[dict], timeseries: bytes | None = None) -> Path:
        """Write one finished chunk atomically (its series first); returns the part file."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self._count += 1
        name = f"{self.tag}-{self._count:06d}"
        tmp_dir = self.root / TMP_DIR
        if timeseries is not None:
            series_name = f"chunk-{name}.nc"
            _atomic_write_bytes(tmp_dir, self.root / SERIES_DIR / series_name, timeseries)
            for r in rows:
                r["timeseries"] = series_name
        elif self.spec.output["timeseries"]:
            for r in rows:
                r["timeseries"] = None
        cols = {c: [r.get(c) for r in rows] for c in self.column_types}
        table = pa.Table.from_pydict(cols, schema=self.schema)
        final = self.root / METRICS_DIR / f"part-{name}.parquet"
        tmp = tmp_dir / f"part-{name}.parquet.tmp"
        try:
            # our own file object, closed even when the write fails (a full disk must not keep a deleted file open)
            with open(tmp, "wb") as fh:
                pq.write_table(table, fh, write_page_checksum=True)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        _fsync_dir(final.parent)
        return final

    def compact(self) -> int:
        """Merge all parts into one file; returns the rows kept."""
        return compact_store(self.root, self.column_types)


def compact_store(root, column_types: dict | None = None) -> int:
    """Merge all parts of ``root`` into one (duplicates dropped); damaged parts are moved aside first."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    good, damaged = check_parts(root, column_types, columns=[])
    quarantine_parts(root, damaged)
    if len(good) <= 1:
        return sum(pq.ParquetFile(p).metadata.num_rows for p, _ in good)
    schema = pa.unify_schemas([pq.read_schema(p) for p, _ in good])
    final = root / METRICS_DIR / f"part-{time.strftime('%Y%m%d%H%M%S')}-{os.getpid()}-all-{uuid.uuid4().hex[:6]}.parquet"
    tmp = root / TMP_DIR / (final.name + ".tmp")
    seen = set()
    kept = 0
    try:
        with open(tmp, "wb") as fh, pq.ParquetWriter(fh, schema, write_page_checksum=True) as writer:
            for p, _ in good:
                t = pq.read_table(p)
                ids = t.column("case_id").to_pylist()
                mask = []
                for i in ids:
                    mask.append(i not in seen)
                    seen.add(i)
                if not all(mask):
                    t = t.filter(pa.array(mask))
                if t.num_rows == 0:
                    continue
                for name in schema.names:
                    if name not in t.column_names:
                        t = t.append_column(pa.field(name, schema.field(name).type),
                                            pa.nulls(t.num_rows, schema.field(name).type))
                writer.write_table(t.select(schema.names).cast(schema))
                kept += t.num_rows
        with open(tmp, "rb+") as fh:  # the writer closed its end; make the merged file durable
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(final.parent)
    for p, _ in good:
        try:
            p.unlink()
        except FileNotFoundError:  # pragma: no cover
            pass
    return kept


def _read_spec_record(path: Path) -> dict:
    try:
        record = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON ({' '.join(str(exc).split())}): not a flexarm sweep store, or "
                         "its spec record is damaged") from None
    if not isinstance(record, dict) or not isinstance(record.get("identity", {}), dict):
        raise ValueError(f"{path} is not a flexarm sweep spec record (expected a JSON object with 'identity')")
    return record


def read_store_spec(root) -> dict:
    """The ``spec.json`` record of a store (``{"identity", "spec", "n_cases", "columns"}``)."""
    if not isinstance(root, (str, os.PathLike)):
        raise ValueError(f"root must be the path of a sweep's result store (its --out DIR), got {root!r}")
    path = Path(root) / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"DIR = {str(root)!r} is not allowed: must be a sweep output directory (no {SPEC_FILE})")
    return _read_spec_record(path)


def load_results(root, columns=None):
    """All finished cases of the store ``root`` as a :class:`pandas.DataFrame`, one row per case.

    Columns: ``case_id``, one per swept parameter, ``seed``/``draw`` (Monte
    Carlo), ``status`` ("ok"/"failed"), ``error``, ``<metric>_<joint>``,
    ``elapsed_s`` and ``timeseries`` (file of the case's series, if kept).
    Safe to call while a sweep is writing (it sees the finished chunks).
    """
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    record = read_store_spec(root)
    root = Path(root)
    if columns is not None:
        if isinstance(columns, str) or not all(isinstance(c, str) for c in columns):
            raise ValueError(f"columns = {columns!r} is not allowed: must be a list of column names")
        columns = list(columns)
    types = record.get("columns") if isinstance(record.get("columns"), dict) else None
    good, damaged = check_parts(root, types)
    quarantine_parts(root, damaged)
    tables = [t.select([c for c in columns if c in t.column_names]) if columns is not None else t for _, t in good]
    if tables:
        table = pa.concat_tables(tables, promote_options="default")
        df = table.to_pandas()
    else:
        cols = record.get("columns", {})
        df = pd.DataFrame({c: pd.Series(dtype="object" if t == "string" else t) for c, t in cols.items()})
        if columns is not None:
            df = df[[c for c in columns if c in df.columns]]
    if "case_id" in df.columns:
        df = df.drop_duplicates("case_id", keep="last").reset_index(drop=True)
    df.attrs["spec"] = record.get("spec", {})
    df.attrs["n_cases"] = record.get("n_cases")
    return df


def load_timeseries(root, case_ids=None):
    """Time series of cases (all kept ones if ``case_ids`` is None) as an :class:`xarray.Dataset`.

    Dimensions ``case`` (the case ids), ``sample`` (NaN padded past a case's
    ``n_samples``), ``joint`` / ``axis``; variable ``t`` holds the times.
    """
    import xarray as xr

    read_store_spec(root)
    root = Path(root)
    df = load_results(root, columns=["case_id", "timeseries"] if _has_series(root) else ["case_id"])
    if "timeseries" not in df.columns:
        raise ValueError(f"DIR = {str(root)!r} holds no time series (the sweep ran with output.timeseries = false)")
    if case_ids is not None:
        wanted = list(case_ids)
        df = df.set_index("case_id").reindex(wanted)
        missing = df.index[df["timeseries"].isna()].tolist()
        if missing:
            raise ValueError(f"case_ids {missing[:5]} have no time series in {str(root)!r}")
        df = df.reset_index()
    df = df.dropna(subset=["timeseries"])
    parts = []
    for fname, group in df.groupby("timeseries", sort=True):
        with xr.open_dataset(root / SERIES_DIR / fname, engine="scipy") as ds:
            ds = ds.load()
        ids = [i for i in group["case_id"] if i in set(ds["case"].values.tolist())]
        parts.append(ds.sel(case=ids))
    if not parts:
        raise ValueError(f"no time series found in {str(root)!r}")
    out = xr.concat(parts, dim="case", join="outer", data_vars="all", coords="minimal", compat="override")
    if case_ids is not None:
        out = out.sel(case=list(case_ids))
    return out


def _has_series(root) -> bool:
    return bool(read_store_spec(root).get("columns", {}).get("timeseries"))
