"""Where a sweep's trials run: Ray (a local instance, or a cluster) or local worker processes.

Both engines run :func:`run_trial` in a separate process per trial, so a trial that crashes, leaks or sets its own
torch threads cannot touch the others. The sweep folder must be one that every worker can write (on a cluster: a
shared filesystem), as with Ray Tune's storage path.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import shutil
import signal
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Protocol

FAILED = "failed.json"
"""Written into a trial's folder when it raised: the error line and the traceback (``--retry-failed`` removes it)."""
LOG = "trial.log"
"""A trial's stdout and stderr (appended on every attempt)."""
_KEPT = (LOG, "query_cache.sqlite", FAILED)  # survive a restart from scratch (no checkpoint yet)


def run_trial(run_dir: str, config_json: str, command: str = "") -> dict:
    """Run (or continue) one trial in ``run_dir`` to its end; returns ``{"status": ..., ...}``, never raises.

    ``status``: ``done``; ``failed`` (the error is also recorded in ``failed.json``); ``interrupted`` (SIGTERM, Ctrl-C
    or a Ray cancel stopped it: not a failure, the next invocation resumes it); ``busy`` (another process holds the
    folder's lock). With a checkpoint the run resumes from it exactly, with the config it was started with; without
    one (killed before its first checkpoint) the folder is cleared, keeping the query cache and the log, and the run
    starts over. ``command`` (the sweep's command line) goes into the run's provenance record.
    """
    from corerl.config import from_dict
    from corerl.trainer import CHECKPOINT, Trainer, load_run_config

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
                resume = (folder / CHECKPOINT).exists()
                config = load_run_config(folder) if resume else from_dict(json.loads(config_json))
                if not resume:
                    for path in folder.iterdir():
                        if path.name not in _KEPT and path.name != ".lock":
                            shutil.rmtree(path) if path.is_dir() else path.unlink()
                print(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {'resume' if resume else 'start'}", flush=True)
                trainer = Trainer(config, folder, resume=resume, command=command or None)
                summary = trainer.run()
                print(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] done: {_outcome(summary)}", flush=True)
            return {
                "status": "done",
                "seconds": time.time() - started,
                "final_eval_success": summary.get("final_eval_success"),
            }
        except (KeyboardInterrupt, TrialInterrupted) as err:
            log.write(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] interrupted ({type(err).__name__}); not a failure\n")
            return {"status": "interrupted", "error": f"interrupted ({type(err).__name__})"}
        except BaseException as err:  # a trial's failure is data (sys.exit in a library included); the sweep goes on
            record = {
                "error": f"{type(err).__name__}: {err}".splitlines()[0][:500],
                "traceback": traceback.format_exc(),
                "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
            }
            (folder / FAILED).write_text(json.dumps(record, indent=2))
            log.write(record["traceback"])
            return {"status": "failed", "error": record["error"]}


def _outcome(summary: dict) -> str:
    """The trial log's last line: the final evaluation and the run's hours."""
    success, ret = summary.get("final_eval_success"), summary.get("final_eval_return")
    if summary.get("metric") == "success" and _number(success):
        final = f"final evaluation success {success:.0%}"
    elif _number(ret):
        final = f"final evaluation return {ret:.4g}"
    else:
        final = "no evaluation"
    hours = summary.get("wall_hours")
    return final + ("" if hours is None else f", {hours:.2f} h in all")


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not math.isnan(value)


class TrialInterrupted(BaseException):
    """Raised in a trial's process on SIGTERM (a stopped sweep, a preempted node): the trial is not failed."""


@contextlib.contextmanager
def interrupt_on_sigterm(exception: type[BaseException]):
    """Inside the block SIGTERM raises ``exception`` (only in the main thread, where Python runs handlers)."""
    previous = _sigterm_handler()
    if previous is None:
        yield
        return

    def handler(signum, frame):
        raise exception(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Engine(Protocol):
    """Runs :func:`run_trial` calls concurrently: submit, wait for some to end, shut down."""

    slots: int
    """How many trials run at once."""

    def submit(self, run_dir: str, config_json: str, command: str = "") -> Any: ...

    def wait(self, handles: list, timeout: float) -> list: ...

    def result(self, handle: Any) -> dict: ...

    def shutdown(self, interrupted: bool = False) -> None:
        """Release the workers; ``interrupted``: stop the running trials first (they stay resumable)."""


STOP_GRACE_S = 60.0
"""How long stopped trials get to unwind (they need no checkpoint: they resume from their last one)."""


def _trial_process(run_dir: str, config_json: str, command: str, conn) -> None:
    conn.send(run_trial(run_dir, config_json, command))
    conn.close()


class LocalEngine:
    """Trials on this machine, ``slots`` at a time, each in a fresh spawned process of its own: one that dies
    (killed, out of memory) fails that trial alone."""

    def __init__(self, slots: int) -> None:
        import multiprocessing

        self.slots = slots
        self._context = multiprocessing.get_context("spawn")
        self._running: dict[Any, Any] = {}  # process -> the parent's end of its pipe

    def submit(self, run_dir: str, config_json: str, command: str = ""):
        parent, child = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=_trial_process, args=(run_dir, config_json, command, child), daemon=False
        )
        process.start()
        child.close()
        self._running[process] = parent
        return process

    def wait(self, handles: list, timeout: float) -> list:
        from multiprocessing.connection import wait

        ready = set(wait([p.sentinel for p in handles], timeout=timeout))
        return [p for p in handles if p.sentinel in ready]

    def result(self, handle) -> dict:
        conn = self._running.pop(handle)
        try:
            result = conn.recv() if conn.poll() else None
        except (EOFError, OSError):
            result = None
        handle.join()
        conn.close()
        if result is None:
            return {"status": "failed", "error": f"worker process died (exit code {handle.exitcode})"}
        return result

    def shutdown(self, interrupted: bool = False) -> None:
        processes = [p for p in self._running if p.is_alive()]
        if interrupted:
            for process in processes:
                with contextlib.suppress(ProcessLookupError):
                    process.terminate()  # SIGTERM: the trial unwinds (TrialInterrupted) and releases its lock
        deadline = time.monotonic() + STOP_GRACE_S
        for process in processes:
            process.join(timeout=max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join()
        for conn in self._running.values():
            conn.close()
        self._running.clear()


class RayEngine:
    """Trials as Ray tasks with ``cpus``/``gpus`` each: a local instance started here, or the cluster at ``address``.

    ``slots`` is ``max_concurrent`` if given, else as many trials as the cluster's CPUs (and GPUs) hold.
    """

    def __init__(self, address: str | None, cpus: float, gpus: float, max_concurrent: int | None) -> None:
        import ray

        self._ray = ray
        self._sigterm = _sigterm_handler()  # ray.init replaces it in the driver (with sys.exit); shutdown restores it
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address:
            options["address"] = address
        else:  # a local instance: its servers listen on loopback only
            options["_node_ip_address"] = "127.0.0.1"
        try:
            ray.init(**options)
        except BaseException:
            self._restore_sigterm()
            raise
        total = ray.cluster_resources()
        fits = int(total.get("CPU", 1) // cpus) if cpus > 0 else 10**6
        if gpus > 0:
            fits = min(fits, int(total.get("GPU", 0) // gpus))
        if fits < 1:
            self._shutdown_ray()
            from corerl.errors import ConfigError

            raise ConfigError(
                f"no trial fits this Ray cluster ({total.get('CPU', 0):g} CPUs, {total.get('GPU', 0):g} GPUs) with "
                f"--cpus-per-trial {cpus:g} --gpus-per-trial {gpus:g}"
            )
        self.slots = min(fits, max_concurrent) if max_concurrent else fits
        self._remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(run_trial)
        self._running: dict = {}  # handle -> its trial's folder

    def submit(self, run_dir: str, config_json: str, command: str = ""):
        handle = self._remote.remote(run_dir, config_json, command)
        self._running[handle] = run_dir
        return handle

    def wait(self, handles: list, timeout: float) -> list:
        done, _ = self._ray.wait(handles, num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> dict:
        self._running.pop(handle, None)
        try:
            return self._ray.get(handle)
        except Exception as err:  # the worker died (killed, out of memory), or the node was lost
            return {"status": "failed", "error": f"Ray worker failed: {type(err).__name__}: {str(err)[:300]}"}

    def shutdown(self, interrupted: bool = False) -> None:
        running = list(self._running)
        if interrupted and running:  # KeyboardInterrupt in each running task: it unwinds and releases its lock
            for handle in running:
                self._ray.cancel(handle)
            # a cancelled task counts as finished at once, while its worker may still be unwinding: wait for the
            # trial's lock instead, so that shutting Ray down cannot cut a trial's last writes
            deadline = time.monotonic() + STOP_GRACE_S
            for folder in self._running.values():
                while not _lock_free(Path(folder)) and time.monotonic() < deadline:
                    time.sleep(0.1)
        self._running.clear()
        self._shutdown_ray()

    def _shutdown_ray(self) -> None:
        self._ray.shutdown()
        self._restore_sigterm()

    def _restore_sigterm(self) -> None:
        if self._sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._sigterm)


def _sigterm_handler():
    """This process's SIGTERM handler (``SIG_DFL`` if it was set from C), or None off the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return None
    handler = signal.getsignal(signal.SIGTERM)
    return signal.SIG_DFL if handler is None else handler


def _lock_free(folder: Path) -> bool:
    """True when no process holds the trial lock of ``folder`` (a trial that never started has none)."""
    try:
        with (folder / ".lock").open("a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(lock, fcntl.LOCK_UN)
    except FileNotFoundError:
        return True
    except BlockingIOError:
        return False
    return True
