"""Running a study on Dask distributed: cluster, chunks, incremental Parquet, resume.

* Cluster: by default an embedded ``LocalCluster`` (one single-threaded worker process per
  core, the workers' statistical profiler off and the periodic checks slowed:
  :data:`EMBEDDED_CONFIG`) whose scheduler, workers, nannies and dashboard listen on
  127.0.0.1 only (Dask's
  defaults listen on every interface).  ``scheduler="tcp://HOST:PORT"`` (or the
  ``DASK_SCHEDULER_ADDRESS`` environment variable) connects to an existing cluster as given,
  with Dask's TLS settings (``distributed.comm.tls.*`` in the Dask config) passed through.
* Work: the missing rows, in chunks of consecutive rows, one task per chunk running
  :func:`qm_pin.studies.runner.run_chunk`; chunks are submitted as earlier ones finish
  (two per worker thread in flight), one row each until a row's cost is measured, then
  sized to take about CHUNK_SECONDS (from 1 s, doubling, at the start; smaller near the
  end: :func:`chunk_size`).  A worker that dies has its
  chunks rerun elsewhere by the scheduler.
* Results: as each chunk finishes, the client writes ``rows/chunk-<first row>.parquet``
  atomically (temporary name, fsync, rename), so an interrupted study keeps every finished
  chunk; ``resume=True`` computes only the rows no file holds.  A row is in exactly one file.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..infra.errors import QmPinError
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

    Not :func:`qm_pin.infra.atomic.write_bytes`, which refuses to write once a signal has arrived:
    a study interrupted by Ctrl-C still records its finished chunks and ``study.json``'s
    "interrupted" status, so that ``--resume`` knows what is done."""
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

    from ..infra._version import __version__

    return {"qm_pin": __version__, "python": platform.python_version(),
            "numpy": numpy.__version__, "pinocchio": pinocchio.__version__,
            "casadi": casadi.__version__, "dask": dask.__version__,
            "distributed": distributed.__version__, "pyarrow": pyarrow.__version__}


def machine() -> dict:
    from ..infra.compile import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
            "hostname": platform.node()}


def _write_json(path: Path, data: dict) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=str) + "\n").encode())


def read_study_json(out_dir: str | Path) -> dict | None:
    from ..infra.checks import read_text

    path = Path(out_dir) / STUDY_JSON
    if not path.exists():
        return None
    try:
        data = json.loads(read_text(path, "study index", StudyError))
    except json.JSONDecodeError as exc:
        raise StudyError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict):
        raise StudyError(f"{path} is not a study index (a JSON object)")
    return data


# ----------------------------------------------------------------------------- cluster
#: Wall time aimed at per chunk once the row cost is known (s): Dask's ~ms per task, the
#: client's row descriptions (~35 us a row) and the Parquet write (~10 ms a chunk) are then
#: < 1 % of the work, and an interrupt loses at most this per worker.
CHUNK_SECONDS = 10.0
#: Rows per chunk at most (memory of a result: ~400 B a row).  The batch loop runs a 7 s
#: paper run in ~10 ms, a 0.15 s one in < 1 ms: CHUNK_SECONDS of those is 1,000-10,000+ rows.
MAX_CHUNK = 20_000
#: Tasks kept in flight per worker thread (one running, one queued).
IN_FLIGHT = 2
#: The rows left are split in at least this many chunks per slot, so that the last chunks
#: end together on every worker (no worker idle for a whole chunk at the end) and the
#: progress bar moves at least this often per slot until the end.
TAIL_SPLIT = 2


#: The first sized chunks aim at this many seconds, doubling with each chunk written up to
#: CHUNK_SECONDS: the progress bar moves within seconds of the start.
RAMP_SECONDS = 1.0


def chunk_seconds(chunks_done: int) -> float:
    """Seconds of work aimed at by the next chunk: RAMP_SECONDS x 2^chunks_done, at most
    CHUNK_SECONDS."""
    return min(CHUNK_SECONDS, RAMP_SECONDS * 2.0 ** min(chunks_done, 60))


def chunk_size(row_seconds: float | None, remaining: int | None = None, slots: int = 1,
               seconds: float = CHUNK_SECONDS) -> int:
    """Rows for the next chunk: 1 until a row's cost is measured, then ``seconds``' worth,
    at most MAX_CHUNK and at most ``remaining / (TAIL_SPLIT * slots)`` (rows left, tasks in
    flight at once)."""
    if row_seconds is None or not row_seconds > 0:
        return 1
    size = min(MAX_CHUNK, int(seconds / row_seconds))
    if remaining is not None:
        size = min(size, -(-remaining // (TAIL_SPLIT * max(1, slots))))
    return max(1, size)


#: Dask settings of the embedded cluster (a remote one keeps its own).  The workers'
#: statistical profiler (the dashboard's Profile page) wakes every 10 ms and takes the GIL:
#: measured 22-28 s against 31 s for 1,500 paper runs on one worker.  The event-loop tick
#: (20 ms), the system monitor (0.5 s) and the nannies' memory checks (0.1 s) kept an idle
#: 2-worker cluster at 13-15 % of one core (client, scheduler and nannies 6-8 %, each worker
#: 3-4 %; psutil over 6 s); at 1 s, 2 s and 1 s, 2 %.
EMBEDDED_CONFIG = {"distributed.worker.profile.enabled": False,
                   "distributed.admin.tick.interval": "1s",
                   "distributed.admin.system-monitor.interval": "2s",
                   "distributed.worker.memory.monitor-interval": "1s"}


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
    import dask

    n = workers or os.cpu_count() or 1
    with _sigint_ignored(), dask.config.set(EMBEDDED_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host=LOOPBACK, dashboard_address=f"{LOOPBACK}:0",
                               worker_dashboard_address=f"{LOOPBACK}:0", silence_logs=40)
    return Client(cluster), cluster


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT while the embedded workers are spawned, so that they inherit it: a
    Ctrl-C (sent to the whole foreground process group) then interrupts the client alone,
    which closes the cluster, instead of printing a traceback from every worker."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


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
    tic = time.perf_counter()
    dashboard, computed = None, 0
    if missing:  # the index says "running" while rows are added (nothing to add: untouched)
        from ..infra.interrupt import note_kept

        _write_json(out / STUDY_JSON, meta)
        note_kept(f"the finished rows are kept in {out / ROWS_DIR} (--resume completes the "
                  "study)")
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
    from ..infra.atomic import OutputSet, write_text
    from .report import FIGURE_NAMES, write_figures

    with OutputSet(out, stale=FIGURE_NAMES):  # the report: study.json and figures at once
        if figures:
            meta["figures"] = [p.name for p in write_figures(defn, df, out)]
        write_text(out / STUDY_JSON, json.dumps(meta, indent=2, default=str) + "\n")
    return StudyRun(out, computed, defn.n_rows, wall, dashboard)


def _compute(defn, out, missing, scheduler, workers, chunk, progress, log, meta):
    """Submit chunks as earlier ones finish (IN_FLIGHT per worker thread), sized from the
    measured row cost unless ``chunk`` is given; write each finished chunk."""
    from collections import deque
    from statistics import median

    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = start_client(scheduler, workers)
    pending = as_completed()
    queue = deque(missing)
    row_times: list[float] = []
    written = [0]  # chunks written so far

    def slots() -> int:
        return IN_FLIGHT * max(1, sum(client.nthreads().values()))

    def submit() -> None:
        size = chunk or chunk_size(median(row_times[-200:]) if row_times else None,
                                   len(queue), slots(), chunk_seconds(written[0]))
        rows = [queue.popleft() for _ in range(min(size, len(queue)))]
        pending.add(client.submit(run_chunk, defn.kind, defn.scenario, defn.rows(rows),
                                  key=f"qm-pin-study-{defn.study_id}-{rows[0]}", pure=False))

    try:
        n_w = _n_workers(client)
        meta.update(workers=n_w, chunk=chunk or f"adaptive ({CHUNK_SECONDS:g} s)",
                    scheduler=client.scheduler.address)
        dashboard = client.dashboard_link
        print(f"qm-pin: study {defn.study_id}: {len(missing)} of {defn.n_rows} rows to run "
              f"on {n_w} worker(s); dashboard {dashboard}", file=log)
        bar = tqdm(total=defn.n_rows, initial=defn.n_rows - len(missing), unit="run",
                   disable=not progress, file=log, smoothing=0.1)
        computed = 0
        try:
            while queue and pending.count() < slots():
                submit()
            for fut in pending:
                records = [{"study_id": defn.study_id, **r} for r in fut.result()]
                fut.release()
                _write_chunk(out / ROWS_DIR, records)
                computed += len(records)
                row_times.extend(r["wall_time_s"] for r in records[-200:])
                written[0] += 1
                bar.update(len(records))
                while queue and pending.count() < slots():
                    submit()
        finally:
            bar.close()
        return dashboard, computed
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        _write_json(out / STUDY_JSON, meta)
        raise
    finally:
        pending.clear()
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)
