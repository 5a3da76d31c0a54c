"""Where a sweep's trials run: Ray (a local instance, or a cluster) or local worker processes.

Both engines run :func:`run_trial` in a separate process per trial, so a trial that crashes, leaks or sets its own
torch threads cannot touch the others. The sweep folder must be one that every worker can write (on a cluster: a
shared filesystem), as with Ray Tune's storage path.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import shutil
import signal
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from pathlib import Path
from typing import Any, Protocol

FAILED = "failed.json"
"""Written into a trial's folder when it raised: the error line and the traceback (``--retry-failed`` removes it)."""
LOG = "trial.log"
"""A trial's stdout and stderr (appended on every attempt)."""
_KEPT = (LOG, "query_cache.sqlite", FAILED)  # survive a restart from scratch (no checkpoint yet)


def run_trial(run_dir: str, config_json: str) -> dict:
    """Run (or continue) one trial in ``run_dir`` to its end; returns ``{"status": "done"|"failed"|"busy", ...}``.

    With a checkpoint the run resumes from it exactly; without one (killed before its first checkpoint) the folder
    is cleared, keeping the query cache and the log, and the run starts over. An exception is recorded in
    ``failed.json`` and returned, never raised. An interruption (SIGTERM, SIGINT, ``SystemExit``) is not a
    failure: it is logged and re-raised, and the next invocation resumes the trial from its last checkpoint. An
    exclusive lock on the folder keeps a second process out.
    """
    from corerl.config import from_dict
    from corerl.trainer import CHECKPOINT, Trainer

    folder = Path(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / ".lock").open("w") as lock, (folder / LOG).open("a", buffering=1) as log:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another sweep, or a worker its driver left behind: not a failure of the trial
            return {"status": "busy", "error": f"{folder} is being run by another process"}
        started = time.time()
        try:
            quiet = contextlib.redirect_stdout(log), contextlib.redirect_stderr(log)
            with interrupt_on_sigterm(TrialInterrupted), quiet[0], quiet[1]:
                config = from_dict(json.loads(config_json))
                resume = (folder / CHECKPOINT).exists()
                if not resume:
                    for path in folder.iterdir():
                        if path.name not in _KEPT and path.name != ".lock":
                            shutil.rmtree(path) if path.is_dir() else path.unlink()
                print(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {'resume' if resume else 'start'}", flush=True)
                trainer = Trainer(config, folder, resume=resume)
                summary = trainer.run()
            return {
                "status": "done",
                "seconds": time.time() - started,
                "final_eval_success": summary.get("final_eval_success"),
            }
        except (KeyboardInterrupt, SystemExit, TrialInterrupted) as err:
            log.write(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] interrupted ({type(err).__name__}); not a failure\n")
            raise
        except Exception as err:  # a trial's failure is data; the sweep goes on
            record = {
                "error": f"{type(err).__name__}: {err}".splitlines()[0][:500],
                "traceback": traceback.format_exc(),
                "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
            }
            (folder / FAILED).write_text(json.dumps(record, indent=2))
            log.write(record["traceback"])
            return {"status": "failed", "error": record["error"]}


class TrialInterrupted(BaseException):
    """Raised in a trial's process on SIGTERM (a stopped sweep, a preempted node): the trial is not failed."""


@contextlib.contextmanager
def interrupt_on_sigterm(exception: type[BaseException]):
    """Inside the block SIGTERM raises ``exception`` (only in the main thread, where Python runs handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise exception(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Engine(Protocol):
    """Runs :func:`run_trial` calls concurrently: submit, wait for some to end, shut down."""

    slots: int
    """How many trials run at once."""

    def submit(self, run_dir: str, config_json: str) -> Any: ...

    def wait(self, handles: list, timeout: float) -> list: ...

    def result(self, handle: Any) -> dict: ...

    def shutdown(self, interrupted: bool = False) -> None:
        """Release the workers; ``interrupted``: stop the running trials first (they stay resumable)."""


class LocalEngine:
    """Trials in worker processes on this machine, ``slots`` at a time (one fresh process per trial)."""

    def __init__(self, slots: int) -> None:
        import multiprocessing

        self.slots = slots
        self._pool = ProcessPoolExecutor(slots, mp_context=multiprocessing.get_context("spawn"), max_tasks_per_child=1)

    def submit(self, run_dir: str, config_json: str) -> Future:
        return self._pool.submit(run_trial, run_dir, config_json)

    def wait(self, handles: list, timeout: float) -> list:
        done, _ = wait_futures(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle: Future) -> dict:
        try:
            return handle.result()
        except Exception as err:  # the worker process died (killed, out of memory)
            return {"status": "failed", "error": f"worker process died: {type(err).__name__}: {err}"}

    def shutdown(self, interrupted: bool = False) -> None:
        if interrupted:  # a pool's shutdown leaves running workers running: stop them (SIGTERM, then wait)
            processes = list(getattr(self._pool, "_processes", {}).values())
            for process in processes:
                with contextlib.suppress(ProcessLookupError, ValueError):
                    process.terminate()
            for process in processes:
                process.join(timeout=60)
        self._pool.shutdown(wait=False, cancel_futures=True)


class RayEngine:
    """Trials as Ray tasks with ``cpus``/``gpus`` each: a local instance started here, or the cluster at ``address``.

    ``slots`` is ``max_concurrent`` if given, else as many trials as the cluster's CPUs (and GPUs) hold.
    """

    def __init__(self, address: str | None, cpus: float, gpus: float, max_concurrent: int | None) -> None:
        import ray

        self._ray = ray
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address:
            options["address"] = address
        else:  # a local instance: its servers listen on loopback only
            options["_node_ip_address"] = "127.0.0.1"
        ray.init(**options)
        total = ray.cluster_resources()
        fits = int(total.get("CPU", 1) // cpus) if cpus > 0 else 10**6
        if gpus > 0:
            fits = min(fits, int(total.get("GPU", 0) // gpus))
        if fits < 1:
            ray.shutdown()
            from corerl.errors import ConfigError

            raise ConfigError(
                f"no trial fits this Ray cluster ({total.get('CPU', 0):g} CPUs, {total.get('GPU', 0):g} GPUs) with "
                f"--cpus-per-trial {cpus:g} --gpus-per-trial {gpus:g}"
            )
        self.slots = min(fits, max_concurrent) if max_concurrent else fits
        self._remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(run_trial)

    def submit(self, run_dir: str, config_json: str):
        return self._remote.remote(run_dir, config_json)

    def wait(self, handles: list, timeout: float) -> list:
        done, _ = self._ray.wait(handles, num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> dict:
        try:
            return self._ray.get(handle)
        except Exception as err:  # the worker died (killed, out of memory), or the node was lost
            return {"status": "failed", "error": f"Ray worker failed: {type(err).__name__}: {str(err)[:300]}"}

    def shutdown(self, interrupted: bool = False) -> None:
        self._ray.shutdown()  # ends this driver's tasks (SIGTERM in their workers) on a local instance or cluster
