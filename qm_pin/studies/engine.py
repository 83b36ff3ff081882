"""Running a study on Dask distributed: cluster, chunks, incremental Parquet, resume.

* Cluster: by default an embedded ``LocalCluster`` (one single-threaded worker process per
  core) whose scheduler, workers, nannies and dashboard listen on 127.0.0.1 only (Dask's
  defaults listen on every interface).  ``scheduler="tcp://HOST:PORT"`` (or the
  ``DASK_SCHEDULER_ADDRESS`` environment variable) connects to an existing cluster as given,
  with Dask's TLS settings (``distributed.comm.tls.*`` in the Dask config) passed through.
* Work: the missing rows, in chunks of consecutive rows (:func:`default_chunk`), one task
  per chunk running :func:`qm_pin.studies.runner.run_chunk`.  A worker that dies has its
  chunks rerun elsewhere by the scheduler.
* Results: as each chunk finishes, the client writes ``rows/chunk-<first row>.parquet``
  atomically (temporary name, fsync, rename), so an interrupted study keeps every finished
  chunk; ``resume=True`` computes only the rows no file holds.  A row is in exactly one file.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import QmPinError
from .definition import StudyDefinition, StudyError
from .runner import check_scenario, run_chunk

LOOPBACK = "127.0.0.1"
ROWS_DIR = "rows"
STUDY_JSON = "study.json"


@dataclass
class StudyRun:
    """What :func:`run_study` did: folder, rows computed now, total rows, wall time."""

    out_dir: Path
    computed: int
    n_rows: int
    wall_time_s: float
    dashboard: str | None


# ----------------------------------------------------------------------------- files
def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp name in the same folder, fsync, rename).

    Local helper until the project's shared atomic writer lands."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _write_chunk(rows_dir: Path, records: list[dict]) -> Path:
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(pd.DataFrame.from_records(records), preserve_index=False)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    path = rows_dir / f"chunk-{records[0]['row']:08d}.parquet"
    atomic_write_bytes(path, sink.getvalue().to_pybytes())
    return path


def done_rows(out_dir: str | Path) -> set[int]:
    """Row indices already written (leftover temporary files are removed)."""
    import pyarrow.parquet as pq

    rows_dir = Path(out_dir) / ROWS_DIR
    if not rows_dir.is_dir():
        return set()
    for tmp in rows_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    done: set[int] = set()
    for f in sorted(rows_dir.glob("chunk-*.parquet")):
        done.update(int(r) for r in pq.read_table(f, columns=["row"]).column("row").to_pylist())
    return done


def load_results(out_dir: str | Path):
    """The study's table (pandas DataFrame, one row per run, sorted by ``row``)."""
    import pandas as pd

    files = sorted((Path(out_dir) / ROWS_DIR).glob("chunk-*.parquet"))
    if not files:
        return pd.DataFrame()
    df = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
    return df.sort_values("row", kind="stable").reset_index(drop=True)


def versions() -> dict:
    import casadi
    import dask
    import distributed
    import numpy
    import pinocchio
    import pyarrow

    from .. import __version__

    return {"qm_pin": __version__, "python": platform.python_version(),
            "numpy": numpy.__version__, "pinocchio": pinocchio.__version__,
            "casadi": casadi.__version__, "dask": dask.__version__,
            "distributed": distributed.__version__, "pyarrow": pyarrow.__version__}


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "hostname": platform.node()}


def _write_json(path: Path, data: dict) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=str) + "\n").encode())


def read_study_json(out_dir: str | Path) -> dict | None:
    path = Path(out_dir) / STUDY_JSON
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise StudyError(f"cannot read {path}: {exc}") from None


# ----------------------------------------------------------------------------- cluster
def default_chunk(n_rows: int, n_workers: int) -> int:
    """Rows per task: about 8 tasks per worker (balance, resume granularity), at most 100.

    A simulation row costs >= 5 ms even on the batch loop and a Dask task ~1 ms of
    scheduling, so chunks of >= 20 rows keep the overhead < 1 %; on today's Python loop a
    row costs seconds and any chunk size is far below 5 %."""
    return max(1, min(100, -(-n_rows // (8 * max(1, n_workers)))))


def start_client(scheduler: str | None, workers: int | None):
    """(client, cluster or None): the given scheduler, or an embedded loopback cluster."""
    from distributed import Client, LocalCluster
    from distributed.security import Security

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        try:
            return Client(address, security=Security(), timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise QmPinError(f"cannot connect to the Dask scheduler {address}: {exc}") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=LOOPBACK,
                           dashboard_address=f"{LOOPBACK}:0",
                           worker_dashboard_address=f"{LOOPBACK}:0", silence_logs=40)
    return Client(cluster), cluster


def _n_workers(client) -> int:
    return max(1, len(client.scheduler_info().get("workers", {})))


# ----------------------------------------------------------------------------- study
def run_study(defn: StudyDefinition, out_dir: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, chunk: int | None = None, resume: bool = False,
              progress: bool = True, figures: bool = True, log=sys.stderr) -> StudyRun:
    """Run (or resume) ``defn`` into ``out_dir``; see the module docstring."""
    out = Path(out_dir)
    check_scenario(defn.kind, defn.scenario)
    if workers is not None and workers < 1:
        raise StudyError(f"workers must be >= 1, got {workers}")
    if chunk is not None and chunk < 1:
        raise StudyError(f"chunk must be >= 1, got {chunk}")
    old = read_study_json(out)
    if old is not None:
        if not resume:
            raise StudyError(f"{out} already holds a study ({old.get('study_id')}); "
                             "use --resume to complete it or another --out")
        if old.get("study_id") != defn.study_id:
            raise StudyError(f"{out} holds another study ({old.get('study_id')}, this one is "
                             f"{defn.study_id}): same definition needed to resume")
    try:
        (out / ROWS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise QmPinError(f"cannot create output folder {out}: {exc.strerror}") from None
    done = done_rows(out)
    missing = [i for i in range(defn.n_rows) if i not in done]
    meta = {"study_id": defn.study_id, "definition": defn.as_dict(), "n_rows": defn.n_rows,
            "versions": versions(), "machine": machine(), "status": "running",
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if old:
        meta["runs_before"] = old.get("runs_log", [])
    _write_json(out / STUDY_JSON, meta)
    tic = time.perf_counter()
    dashboard, computed = None, 0
    if missing:
        dashboard, computed = _compute(defn, out, missing, scheduler, workers, chunk,
                                       progress, log, meta)
    wall = time.perf_counter() - tic
    from .report import summarise

    df = load_results(out)
    meta.update(status="complete", rows_written=int(len(df)),
                totals=summarise(defn, df), wall_time_s=wall, computed_now=computed,
                finished=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    meta["runs_log"] = meta.pop("runs_before", []) + [
        {"computed": computed, "wall_time_s": wall, "workers": meta.get("workers")}]
    if figures:
        from .report import write_figures

        meta["figures"] = [p.name for p in write_figures(defn, df, out)]
    _write_json(out / STUDY_JSON, meta)
    return StudyRun(out, computed, defn.n_rows, wall, dashboard)


def _compute(defn, out, missing, scheduler, workers, chunk, progress, log, meta):
    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = start_client(scheduler, workers)
    futures = []
    try:
        n_w = _n_workers(client)
        size = chunk or default_chunk(len(missing), n_w)
        meta.update(workers=n_w, chunk=size, scheduler=client.scheduler.address)
        dashboard = client.dashboard_link
        print(f"qm-pin: study {defn.study_id}: {len(missing)} of {defn.n_rows} rows to run "
              f"on {n_w} worker(s), {size} per chunk; dashboard {dashboard}", file=log)
        chunks = [missing[i:i + size] for i in range(0, len(missing), size)]
        futures = [client.submit(run_chunk, defn.kind, defn.scenario, defn.rows(c),
                                 key=f"qm-pin-study-{defn.study_id}-{c[0]}", pure=False,
                                 retries=2)
                   for c in chunks]
        bar = tqdm(total=defn.n_rows, initial=defn.n_rows - len(missing), unit="run",
                   disable=not progress, file=log, smoothing=0.1)
        computed = 0
        try:
            for fut in as_completed(futures):
                records = fut.result()
                _write_chunk(out / ROWS_DIR, records)
                computed += len(records)
                bar.update(len(records))
                fut.release()
        finally:
            bar.close()
        return dashboard, computed
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        _write_json(out / STUDY_JSON, meta)
        raise
    finally:
        for f in futures:
            f.cancel()
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)
