"""[experiments] The result store: ``DIR/metrics.parquet`` (a directory of parquet parts), time series, the spec.

Layout::

    DIR/spec.json                       the spec that wrote the store (resume checks it)
    DIR/metrics.parquet/part-*.parquet  one file per finished chunk (a parquet dataset)
    DIR/timeseries/chunk-*.nc           one NetCDF file per chunk, indexed by case id (if kept)
    DIR/.tmp/                           files being written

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
import time
import uuid
from pathlib import Path

__all__ = ["ResultStore", "load_results", "load_timeseries", "read_store_spec"]

METRICS_DIR = "metrics.parquet"
SERIES_DIR = "timeseries"
TMP_DIR = ".tmp"
SPEC_FILE = "spec.json"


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
    """Incremental, atomic writer of a sweep's results (one instance per running sweep)."""

    def __init__(self, root, spec):
        self.root = Path(root)
        self.spec = spec
        self.column_types = spec.column_types()
        self.schema = _arrow_schema(self.column_types)
        self.tag = f"{time.strftime('%Y%m%d%H%M%S')}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self._count = 0
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"--out = {str(root)!r} is not allowed: must be a directory (it is a file)")
        spec_path = self.root / SPEC_FILE
        identity = json.loads(json.dumps(spec.store_identity()))
        if spec_path.is_file():
            old = json.loads(spec_path.read_text())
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
        for d in (self.root, self.root / METRICS_DIR, self.root / TMP_DIR):
            d.mkdir(parents=True, exist_ok=True)
        if spec.output["timeseries"]:
            (self.root / SERIES_DIR).mkdir(exist_ok=True)
        self._clean_tmp()
        from ..._version import __version__

        record = {"identity": identity, "spec": spec.to_dict(), "n_cases": spec.n_cases,
                  "columns": self.column_types, "flexarm_version": __version__}
        _atomic_write_bytes(self.root / TMP_DIR, spec_path, json.dumps(record, indent=1, default=str).encode())

    def _clean_tmp(self) -> None:
        # leftovers of a killed writer; only files older than a minute (another writer may be active)
        now = time.time()
        for p in (self.root / TMP_DIR).iterdir():
            try:
                if now - p.stat().st_mtime > 60:
                    p.unlink()
            except OSError:  # pragma: no cover
                pass

    # ------------------------------------------------------------------ reading
    def done_ids(self) -> set[str]:
        """Case ids already in the store."""
        import pyarrow.parquet as pq

        done = set()
        for p in _part_files(self.root):
            try:
                col = pq.read_table(p, columns=["case_id"]).column("case_id")
            except FileNotFoundError:  # compacted meanwhile
                continue
            done.update(col.to_pylist())
        return done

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
            pq.write_table(table, tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        _fsync_dir(final.parent)
        return final

    def compact(self) -> int:
        """Merge all parts into one file (bounded memory: one part at a time); returns the rows kept."""
        return compact_store(self.root)


def compact_store(root) -> int:
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    parts = _part_files(root)
    if len(parts) <= 1:
        return sum(pq.ParquetFile(p).metadata.num_rows for p in parts)
    schemas = []
    for p in parts:
        schemas.append(pq.read_schema(p))
    schema = pa.unify_schemas(schemas)
    final = root / METRICS_DIR / f"part-{time.strftime('%Y%m%d%H%M%S')}-{os.getpid()}-all-{uuid.uuid4().hex[:6]}.parquet"
    tmp = root / TMP_DIR / (final.name + ".tmp")
    seen = set()
    kept = 0
    with pq.ParquetWriter(tmp, schema) as writer:
        for p in parts:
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
                    t = t.append_column(pa.field(name, schema.field(name).type), pa.nulls(t.num_rows, schema.field(name).type))
            writer.write_table(t.select(schema.names).cast(schema))
            kept += t.num_rows
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    _fsync_dir(final.parent)
    for p in parts:
        try:
            p.unlink()
        except FileNotFoundError:  # pragma: no cover
            pass
    return kept


def read_store_spec(root) -> dict:
    """The ``spec.json`` record of a store (``{"identity", "spec", "n_cases", "columns"}``)."""
    path = Path(root) / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"DIR = {str(root)!r} is not allowed: must be a sweep output directory (no {SPEC_FILE})")
    return json.loads(path.read_text())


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

    root = Path(root)
    record = read_store_spec(root)
    for attempt in range(5):
        tables = []
        try:
            for p in _part_files(root):
                tables.append(pq.read_table(p, columns=columns))
            break
        except FileNotFoundError:  # a part was compacted away while reading: list again
            time.sleep(0.05 * (attempt + 1))
    else:  # pragma: no cover
        raise RuntimeError(f"could not read {root / METRICS_DIR}: parts keep changing")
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
