"""Run a sweep: every cell of a spec, on this machine or on Ray, results streamed to disk.

A cell is one training of ``spec.seeds`` seeds (P-DHP, CS-based RL: the compiled kernel runs the
seeds in parallel) or one closed loop (an MPC). ``run_cell`` is a pure function of a plain dict
(the cell's scenario as a dict, the method, the seeds, the Variant fields), so the same code runs
in this process, in a worker process or as a Ray task, and a cell's rows are the same wherever
it runs.

Engines:
  local    learner cells in this process, one after the other (each uses every core), or, when a
           cell has fewer seeds than there are cores, in a pool of worker processes with one
           thread each; MPC cells always in the pool (CasADi is single-threaded)
  ray      every cell a Ray task (``--ray`` for a local Ray, ``--ray ADDRESS`` for a cluster):
           tasks retry when their worker dies, results stream back as they finish

Files in the output folder (docs/sweeps.md): ``results.csv`` (one row per cell and seed, written
as each cell finishes: one append + fsync per cell), ``summary.csv`` and ``figures/`` (at the
end, also after Ctrl-C) and ``spec.yaml`` (the spec and the package version). ``resume=True``
reads ``results.csv`` back, drops a cell that was cut short and runs only the cells missing.
"""
from __future__ import annotations

import csv
import io
import json
import os
import socket
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

from ..atomic import write_atomic
from .spec import Cell, SpecError, SweepSpec, cell_scenario, cell_variant

__all__ = ["run_cell", "cell_docs", "run_sweep", "SweepRun", "result_columns", "read_results", "SweepError",
           "METRIC_COLUMNS", "TIMING_COLUMNS"]

METRIC_COLUMNS = ["success", "diverged", "diverged_at", "collided", "min_clearance_m", "passed_all_obstacles",
                  "final_tracking_error_m", "path_length_m", "J_e", "step_time_us_median", "phase1_iterations",
                  "phase2_iterations", "J_r1", "J_r2", "eta_per_iteration", "clearance_per_iteration",
                  "solver_failures"]
BOOL_COLUMNS = {"success", "diverged", "collided", "passed_all_obstacles"}
INT_COLUMNS = {"cell", "seed", "phase1_iterations", "phase2_iterations", "solver_failures"}
JSON_COLUMNS = {"diverged_at", "J_r1", "J_r2", "eta_per_iteration", "clearance_per_iteration"}
TIMING_COLUMNS = {"step_time_us_median"}      # wall-clock: differs between two runs of the same cell


class SweepError(RuntimeError):
    """A sweep that cannot start or continue (a message for the user)."""


def result_columns(spec: SweepSpec) -> list[str]:
    return ["cell", "method", *[a.name for a in spec.axes], "seed", *METRIC_COLUMNS, "error"]


# -- one cell, anywhere ----------------------------------------------------------------------
def cell_docs(spec: SweepSpec, cells: list[Cell]) -> list[dict]:
    """The plain-dict description of each cell (what a worker or a Ray task receives)."""
    from ..scenario_io import scenario_to_dict

    base = spec.base_scenario()
    trained = _train_base(spec, base) if spec.deploy else {}
    out = []
    for c in cells:
        doc = {"cell": c.index, "method": c.method, "values": list(c.values), "seeds": spec.seed_list(c.method)}
        if spec.deploy:
            doc["deploy"] = trained[c.method]
            if spec.resize_gain is not None:
                doc["resize_gain"] = spec.resize_gain
        try:
            doc["scenario"] = scenario_to_dict(cell_scenario(spec, c.values, base, where=f"cell {c.index}"))
            doc["variant"] = asdict(cell_variant(spec, c.values))
        except SpecError as exc:
            doc["error"] = str(exc)
        out.append(doc)
    return out


def _train_base(spec: SweepSpec, base) -> dict:
    """deploy: each method's seeds trained once on the base scenario (plain lists, to travel)."""
    from ..learn import Learner
    from ..scenario_io import scenario_to_dict

    out = {}
    for m in spec.methods:
        L = Learner(base, m, seeds=spec.seed_list(m), variant=spec.variant_obj(), keep=0)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        r = L.result()
        out[m] = {"scenario": scenario_to_dict(base), "weights": list(r.weights),
                  "iterations": [[mt.get("phase1_iterations"), mt.get("phase2_iterations")] for mt in r.metrics]}
    return out


def _deploy_rows(doc: dict, sc) -> list[dict]:
    """deploy: each seed's policy, trained on the base, rolled out on the cell's scene."""
    from ..deploy import RESIZE_GAIN, Trained, paired, what_if
    from ..learn import Variant
    from ..scenario_io import parse_scenario

    d = doc["deploy"]
    trained_sc = parse_scenario(d["scenario"], "base")
    vd = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["variant"].items()}
    origin = paired(trained_sc, sc)      # the sweep moves obstacles, keeps them
    out = []
    for seed, w, (it1, it2) in zip(doc["seeds"], d["weights"], d["iterations"]):
        t = Trained.from_result(doc["method"], trained_sc, w, Variant(**vd))
        m = what_if(t, sc, origin, doc.get("resize_gain", RESIZE_GAIN)).metrics
        m.update(seed=seed, phase1_iterations=it1, phase2_iterations=it2)
        out.append(m)
    return out


def run_cell(doc: dict) -> list[dict]:
    """The rows of one cell: one per seed (one for an MPC), or one row with the error."""
    base = {"cell": doc["cell"], "method": doc["method"], **{k: v for k, v in doc["values"]}}
    if "error" in doc:
        return [{**base, "seed": None, "error": doc["error"]}]
    try:
        from ..learn import Learner, Variant
        from ..scenario_io import parse_scenario

        sc = parse_scenario(doc["scenario"], f"cell {doc['cell']}")
        vd = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["variant"].items()}
        if "deploy" in doc:
            metrics = _deploy_rows(doc, sc)
        elif doc["method"] in ("pdhp", "cs-rl"):
            L = Learner(sc, doc["method"], seeds=doc["seeds"], variant=Variant(**vd), keep=0)
            for ph in L.phases():
                for _ in L.iterate(ph):
                    pass
            metrics = L.result().metrics
        else:
            from ..evaluate import rollout_metrics, simulate
            from ..mpc import MPCController

            ctrl = MPCController(sc, doc["method"].split("-")[1])
            m = rollout_metrics(sc, simulate(sc, ctrl, n=1))[0]
            m.update(seed=None, phase1_iterations=0, phase2_iterations=0, J_r1=[], J_r2=[],
                     solver_failures=int(ctrl.failures))
            metrics = [m]
        return [{**base, **{k: m.get(k) for k in ["seed", *METRIC_COLUMNS]}, "error": ""} for m in metrics]
    except Exception as exc:          # a failed cell is a row with its error; the sweep goes on
        return [{**base, "seed": None, "error": f"{type(exc).__name__}: {exc}"[:500]}]


def _run_cell_one_thread(doc: dict) -> list[dict]:
    """run_cell in a worker process or Ray task: one kernel thread, the parallelism is across cells."""
    import numba

    numba.set_num_threads(1)
    return run_cell(doc)


# -- results.csv ----------------------------------------------------------------------------
def _encode(k: str, v) -> str:
    if v is None:
        return ""
    if k in JSON_COLUMNS:
        return json.dumps(v, separators=(",", ":"), allow_nan=True)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _decode(k: str, s: str):
    if k in ("method", "error"):
        return s
    if s == "":
        return None
    if k in JSON_COLUMNS:
        return json.loads(s)
    if k in BOOL_COLUMNS:
        return s == "True"
    if k in INT_COLUMNS:
        return int(s)
    try:
        return float(s)
    except ValueError:
        return s


def _rows_csv(columns: list[str], rows: list[dict], header: bool) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(columns)
    for r in rows:
        w.writerow([_encode(k, r.get(k)) for k in columns])
    return buf.getvalue().encode("utf-8")


def read_results(path: Path) -> tuple[list[str], list[dict]]:
    """Columns and rows of a results.csv (a last line without its newline is dropped: a write cut short)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[:data.rfind(b"\n") + 1]
    lines = data.decode("utf-8").splitlines()
    if not lines:
        return [], []
    rd = csv.reader(lines)
    columns = next(rd)
    rows = []
    for vals in rd:
        if len(vals) != len(columns):
            continue
        rows.append({k: _decode(k, v) for k, v in zip(columns, vals)})
    return columns, rows


def _complete_cells(spec: SweepSpec, rows: list[dict]) -> dict[int, list[dict]]:
    """Rows per cell, for the cells whose rows are all there (every seed, or their error row).
    A cell whose worker process died (Ctrl-C, out of memory: ``WORKER_DIED``) is run again."""
    by: dict[int, list[dict]] = {}
    for r in rows:
        by.setdefault(r["cell"], []).append(r)
    out = {}
    for i, rs in by.items():
        method = rs[0]["method"]
        if any(str(r.get("error") or "").startswith(WORKER_DIED) for r in rs):
            continue
        if any(r.get("error") for r in rs) or len(rs) == len(spec.seed_list(method)):
            out[i] = rs
    return out


WORKER_DIED = "worker failed"     # a cell's error when its worker process died (retried by --resume)
GUARD_HINT = (" (before any cell came back: if a script of yours runs the sweep, keep its work under "
              "`if __name__ == \"__main__\":`, as each worker imports the script again; docs/python-api.md)")


# -- the run ------------------------------------------------------------------------------------
@dataclass
class SweepRun:
    """What a sweep produced (in memory; the files hold the same)."""

    spec: SweepSpec
    rows: list = field(default_factory=list)          # every row, in the order the cells finished
    cells_total: int = 0
    cells_done: int = 0
    cells_failed: int = 0
    resumed: int = 0                                  # cells read back from results.csv
    interrupted: bool = False
    elapsed_s: float = 0.0
    engine: str = "local"


def run_sweep(spec: SweepSpec, out: Optional[Path] = None, *, workers: Optional[int] = None, resume: bool = False,
              ray: Optional[str] = None, progress=None, on_cell: Optional[Callable[[Cell, list], None]] = None,
              stop: Optional[threading.Event] = None, figures: bool = True) -> SweepRun:
    """Run every cell of ``spec`` (``out``: the folder for the files, None: in memory only).

    ``workers``: processes of the local pool (default: the CPU count); ``ray``: None (local engine),
    "" (a local Ray) or a cluster address; ``on_cell(cell, rows)`` after each cell (any thread
    that runs the sweep); ``stop``: set it to end the sweep after the cells running now.
    """
    t0 = time.perf_counter()
    cells = spec.cells_list()
    run = SweepRun(spec=spec, cells_total=len(cells), engine="ray" if ray is not None else "local")
    results_path = None
    columns = result_columns(spec)
    done: dict[int, list[dict]] = {}
    if out is not None:
        out = Path(out)
        results_path = _prepare(out, spec, resume)
        if resume and results_path.exists():
            _, rows = read_results(results_path)
            done = _complete_cells(spec, rows)
            kept = [r for i in sorted(done) for r in done[i]]
            write_atomic(results_path, _rows_csv(columns, kept, header=True))   # drop cells cut short
            run.rows = kept
            run.resumed = run.cells_done = len(done)
            run.cells_failed = sum(1 for rs in done.values() if any(r.get("error") for r in rs))
        elif not results_path.exists():
            write_atomic(results_path, _rows_csv(columns, [], header=True))
    todo = [c for c in cells if c.index not in done]
    lock = threading.Lock()

    def record(cell: Cell, rows: list[dict]) -> None:
        with lock:
            if results_path is not None:
                with open(results_path, "ab") as f:           # one write per cell, then fsync
                    f.write(_rows_csv(columns, rows, header=False))
                    f.flush()
                    os.fsync(f.fileno())
            run.rows.extend(rows)
            run.cells_done += 1
            if any(r.get("error") for r in rows):
                run.cells_failed += 1
        if progress is not None:
            progress.update(run.cells_done / max(run.cells_total, 1),
                            f"{run.cells_done}/{run.cells_total} cells" +
                            (f" · {run.cells_failed} failed" if run.cells_failed else ""))
        if on_cell is not None:
            on_cell(cell, rows)

    try:
        if ray is not None:
            _run_ray(spec, todo, ray, workers, record, stop)
        else:
            _run_local(spec, todo, workers, record, stop)
    except KeyboardInterrupt:
        run.interrupted = True
    run.interrupted = run.interrupted or (stop is not None and stop.is_set() and run.cells_done < run.cells_total)
    run.elapsed_s = time.perf_counter() - t0
    if out is not None:
        from .report import write_summary_and_figures

        write_summary_and_figures(out, run, figures=figures)
    if progress is not None:
        progress.close()
    return run


def _prepare(out: Path, spec: SweepSpec, resume: bool) -> Path:
    """The output folder, with spec.yaml; refuse to mix two sweeps' results."""
    import yaml

    from .. import __version__
    from ..scenario_io import safe_dump, safe_load

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"cannot create the output folder {out}: {exc.strerror}") from None
    from ..scenario_io import scenario_to_dict

    results = out / "results.csv"
    spec_file = out / "spec.yaml"
    # the base scenario as it was run: a base file edited between two runs is another sweep
    doc = {"pdhp_lab_version": __version__, **spec.to_dict(), "base_scenario": scenario_to_dict(spec.base_scenario())}
    if results.exists() and results.stat().st_size > 0:
        if not resume:
            raise SweepError(f"{out} has the results of a sweep already: --resume continues it; or choose "
                             "another --out")
        if not spec_file.exists():
            raise SweepError(f"{out} has results but no spec.yaml, so it cannot tell which sweep they are of: "
                             "--resume continues a sweep only with its spec.yaml; choose another --out")
        try:
            old = safe_load(spec_file.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise SweepError(f"{spec_file}: not the spec a sweep wrote ({str(exc).splitlines()[0]}); "
                             "choose another --out") from None
        if not isinstance(old, dict):
            raise SweepError(f"{spec_file}: not the spec a sweep wrote; choose another --out")
        old.pop("pdhp_lab_version", None)
        old_base = old.pop("base_scenario", None)       # (spec.yaml of earlier versions: none)
        now = spec.to_dict()
        if old_base is not None:         # the scenario itself is compared below: not the path to its file,
            old.pop("base", None)        # which depends on the folder the command runs in
            now.pop("base", None)
        if old != now:
            raise SweepError(f"{spec_file} is another spec than this one: --resume continues the same sweep "
                             "only; choose another --out for a new one")
        if old_base is not None and old_base != safe_load(safe_dump(doc["base_scenario"])):
            raise SweepError(f"the base scenario {spec.base_name} has changed since {out} was started (its "
                             f"spec.yaml keeps the scenario it ran): --resume would mix two scenarios' "
                             "results; choose another --out")
    write_atomic(spec_file, safe_dump(doc, sort_keys=False).encode("utf-8"))
    return results


# -- worker processes and Ctrl-C ---------------------------------------------------------------
# Ctrl-C in a terminal reaches every process of the group. The parent stops the sweep and says
# so; a worker should neither print a traceback nor keep the parent waiting for its cell.
def _may_lack_the_guard(exc: BaseException) -> bool:
    """A pool broken before any cell came back, while a user's script is the main module (not
    ``pdhp-lab``, ``python -m ...``): the likely cause is a missing ``__main__`` guard."""
    import sys

    main = sys.modules.get("__main__")
    f = getattr(main, "__file__", None)
    if type(exc).__name__ != "BrokenProcessPool" or not f or getattr(main, "__spec__", None) is not None:
        return False
    p = Path(f)
    return p.name != "pdhp-lab" and "pdhp_lab" not in p.parts


def quiet_worker() -> None:
    """A pool worker's initializer: Ctrl-C ends the worker at once, without a traceback. (It
    started with SIGINT blocked, ``submit_quietly``: a Ctrl-C while it imported is pending, and
    ends it here.)"""
    import signal

    signal.signal(signal.SIGINT, lambda *_: os._exit(130))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def start_pool(workers: int):
    """A process pool (spawn: no fork of a process with numba's threads) of quiet workers."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=quiet_worker)


def submit_quietly(pool, fn, *args):
    """``pool.submit``, with SIGINT blocked while it may start a worker (main thread only). A
    new process inherits the mask, so a Ctrl-C while the worker imports numpy and numba waits
    for ``quiet_worker`` instead of printing a traceback; here it is delivered once the mask
    is restored, so no Ctrl-C is lost."""
    import signal

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        return pool.submit(fn, *args)
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return pool.submit(fn, *args)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def kill_pool(pool) -> None:
    """After Ctrl-C: end the workers now (a worker that was still starting ignored the signal
    and would run its cell to the end) and drop the queued cells."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):    # (no public way)
        try:
            proc.terminate()
        except Exception:
            pass
    pool.shutdown(wait=True, cancel_futures=True)


def _run_local(spec, todo, workers, record, stop) -> None:
    from concurrent.futures import FIRST_COMPLETED, wait

    workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
    by_index = {c.index: c for c in todo}
    docs = cell_docs(spec, todo)
    small = spec.seeds < (os.cpu_count() or 1)           # fewer seeds than cores: parallel across cells
    in_pool = [d["method"].startswith("mpc") or (small and workers > 1) for d in docs]
    pooled = [d for d, p in zip(docs, in_pool) if p]
    here = [d for d, p in zip(docs, in_pool) if not p]
    pool = start_pool(workers) if pooled else None
    futures = {}
    pool_cells_done = [0]
    try:
        it = iter(pooled)
        # keep the pool busy without queuing every cell at once (a stop is then quick)

        def top_up():
            while len(futures) < 2 * workers:
                d = next(it, None)
                if d is None:
                    return
                futures[submit_quietly(pool, _run_cell_one_thread, d)] = d

        def collect(block: bool):
            if not futures:
                return
            finished, _ = wait(list(futures), timeout=None if block else 0, return_when=FIRST_COMPLETED)
            for f in finished:
                d = futures.pop(f)
                try:
                    rows = f.result()
                    pool_cells_done[0] += 1
                except Exception as exc:       # the worker process died
                    rows = [{"cell": d["cell"], "method": d["method"], **dict(d["values"]), "seed": None,
                             "error": f"{WORKER_DIED}: {type(exc).__name__}: {exc}"[:300] +
                             (GUARD_HINT if not pool_cells_done[0] and _may_lack_the_guard(exc) else "")}]
                record(by_index[d["cell"]], rows)

        if pool is not None:
            top_up()
        for d in here:
            if stop is not None and stop.is_set():
                break
            record(by_index[d["cell"]], run_cell(d))
            if pool is not None:
                collect(block=False)
                top_up()
        while futures:
            if stop is not None and stop.is_set():
                break
            collect(block=True)
            if stop is None or not stop.is_set():
                top_up()
    except KeyboardInterrupt:
        if pool is not None:
            kill_pool(pool)
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


RAY_CONNECT_TIMEOUT_S = 5.0       # s: Ray itself retries an unreachable head for minutes


def check_ray_address(address: str) -> None:
    """A cluster address for ``--ray``, or a SweepError. HOST:PORT (a Ray head's GCS, e.g.
    10.0.0.5:6379) and ray://HOST:PORT (Ray Client) must be well formed and answer a TCP
    connection within RAY_CONNECT_TIMEOUT_S. ``auto``, ``local`` and other schemes
    (``scheme://...``) are left to ray.init, which says what is wrong with them."""
    if address in ("auto", "local"):
        return
    scheme, sep, rest = address.partition("://")
    if sep and scheme.lower() != "ray":
        return
    rest = (rest if sep else address).rstrip("/")
    host, sep, port = rest.rpartition(":")
    host = host.strip().removeprefix("[").removesuffix("]")      # [::1]:6379
    if not (sep and host and port.isdigit() and 1 <= int(port) <= 65535):
        raise SweepError(f"--ray {address!r}: give HOST:PORT of a Ray head (e.g. 10.0.0.5:6379), "
                         "ray://HOST:PORT (Ray Client) or auto")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise SweepError(f"--ray {address}: nothing answers at {host}:{port} ({exc.strerror or exc}); "
                         "is a Ray head running there ('ray start --head')?") from None


def _run_ray(spec, todo, address, workers, record, stop) -> None:
    try:
        import ray
    except ImportError:
        raise SweepError("--ray needs Ray: pip install 'pdhp-lab[cluster]'") from None
    if address:
        check_ray_address(address)
    by_index = {c.index: c for c in todo}
    started = False
    if not ray.is_initialized():
        kw = dict(include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        if address:
            try:
                ray.init(address=address, **kw)
            except (ConnectionError, ValueError, RuntimeError) as exc:   # e.g. "auto" and no cluster
                raise SweepError(f"--ray {address}: {str(exc).strip().splitlines()[0][:300]}") from None
        else:
            ray.init(num_cpus=max(1, int(workers if workers is not None else (os.cpu_count() or 1))), **kw)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=3)(_run_cell_one_thread)
        pending = {}
        docs = iter(cell_docs(spec, todo))
        window = 4 * max(1, int(ray.cluster_resources().get("CPU", 1)))

        def top_up():
            while len(pending) < window:
                d = next(docs, None)
                if d is None:
                    return
                pending[task.remote(d)] = d

        top_up()
        while pending:
            if stop is not None and stop.is_set():
                for ref in pending:
                    ray.cancel(ref, force=True)
                return
            finished, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in finished:
                d = pending.pop(ref)
                try:
                    rows = ray.get(ref)
                except Exception as exc:      # retries spent: the cell is written with its error
                    rows = [{"cell": d["cell"], "method": d["method"], **dict(d["values"]), "seed": None,
                             "error": f"Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0]}"[:500]}]
                record(by_index[d["cell"]], rows)
            top_up()
    finally:
        if started:
            ray.shutdown()
