"""Sandbox worker: runs one validated reward program on batches sent over stdin/stdout.

Started by :mod:`corerl.rewards.program` as ``python -I <this file>`` with an empty environment. It imports numpy
and math, then limits itself (:func:`apply_limits`: no new descriptors, so no file can be opened, created or
truncated and no socket made; no file growth; an address-space cap; where the kernel has Landlock, no file-system
writes or TCP at all) before it compiles any reward code. Each call runs under a CPU budget the parent sizes to the
batch. Reward code runs with a restricted set of builtins (no ``open``). Messages are a 4-byte length, a JSON
header, then raw float64 arrays; nothing from this process is ever unpickled by the parent.
"""

import ctypes  # imported before the limits: loading it later would need a new descriptor
import json
import math
import os
import resource
import signal
import struct
import sys

import numpy as np

SAFE_BUILTINS = {
    name: getattr(__builtins__, name) if hasattr(__builtins__, name) else __builtins__[name]
    for name in (
        "abs", "all", "any", "bool", "dict", "divmod", "enumerate", "float", "int", "isinstance", "len", "list",
        "max", "min", "pow", "range", "reversed", "round", "sorted", "sum", "tuple", "zip", "ValueError",
        "ZeroDivisionError", "ArithmeticError",
    )
}  # fmt: skip


def _builtins(numpy_module) -> dict:
    """The safe builtins plus an ``__import__`` that only hands out the provided numpy and math."""

    def safe_import(name, globals=None, locals=None, fromlist=(), level=0):  # noqa: A002
        if name == "numpy":
            return numpy_module
        if name == "math":
            return math
        raise ImportError(f"import of {name!r} is not allowed")

    return {**SAFE_BUILTINS, "__import__": safe_import}


class _Linalg:
    @staticmethod
    def norm(x, ord=None, axis=None, keepdims=False):  # noqa: A002
        return np.linalg.norm(x, ord=ord, axis=0 if axis is None else axis, keepdims=keepdims)


class ColumnNumpy:
    """numpy with per-transition semantics on column batches: ``observation[i]`` is a row of B values.

    Reductions without an axis reduce over the first axis (the vector of one transition), so code written for one
    transition computes every transition at once. Results are checked against a per-transition loop.
    """

    linalg = _Linalg()
    _reduce = ("sum", "mean", "max", "min", "prod", "std", "var", "any", "all", "amax", "amin", "argmax", "argmin")

    def __getattr__(self, name):
        value = getattr(np, name)
        if name in self._reduce:

            def reduce(a, axis=None, **kwargs):
                return value(a, axis=0 if axis is None else axis, **kwargs)

            return reduce
        if name == "dot":
            return lambda a, b: np.sum(np.asarray(a) * np.asarray(b), axis=0)
        return value


def _open_descriptors() -> list[int]:
    try:
        listed = [int(fd) for fd in os.listdir("/proc/self/fd")]  # its own descriptor is closed on return
    except OSError:
        listed = range(min(resource.getrlimit(resource.RLIMIT_NOFILE)[0], 4096))
    out = []
    for fd in listed:
        try:
            os.fstat(fd)
        except OSError:
            continue
        out.append(fd)
    return sorted(out)


def _lock_descriptors() -> int:
    """Fill every free slot below the highest descriptor in use, then cap RLIMIT_NOFILE at the count in use.

    Every ``open``/``socket``/``pipe`` then fails with EMFILE: no file can be created, opened or truncated.
    ``RLIMIT_FSIZE = 0`` alone still lets ``open(path, "w")`` create or truncate a file, and a cap one above the
    descriptors in use left one free. Returns the cap.
    """
    in_use = _open_descriptors()
    top = max([2, *in_use]) + 1
    for _ in range(top - len(in_use)):  # gaps would be reused by the lowest-free rule: fill them, read-only
        os.open(os.devnull, os.O_RDONLY)
    resource.setrlimit(resource.RLIMIT_NOFILE, (top, top))
    return top


# Landlock (Linux >= 5.13): an unprivileged process can give up file-system rights for good. Best effort: where
# the kernel lacks it the descriptor lock above still stops every open.
_LANDLOCK_CREATE_RULESET, _LANDLOCK_RESTRICT_SELF = 444, 446  # the unified syscall table (x86-64, arm64, ...)
_FS_WRITE_RIGHTS = (1 << 0) | (1 << 1) | sum(1 << b for b in range(4, 13))  # execute, write, remove, make *
_FS_RIGHTS_BY_ABI = {1: _FS_WRITE_RIGHTS, 2: _FS_WRITE_RIGHTS | 1 << 13, 3: _FS_WRITE_RIGHTS | 1 << 13 | 1 << 14}
_NET_TCP = (1 << 0) | (1 << 1)  # bind, connect (ABI 4)


def _landlock() -> bool:
    """Forbid executing, writing, truncating, creating, removing and renaming files, and TCP. True if applied."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        abi = libc.syscall(_LANDLOCK_CREATE_RULESET, None, ctypes.c_size_t(0), ctypes.c_uint32(1))
        if abi < 1:
            return False
        attr = (ctypes.c_uint64 * 2)(_FS_RIGHTS_BY_ABI[min(abi, 3)], _NET_TCP if abi >= 4 else 0)
        size = 16 if abi >= 4 else 8
        ruleset = libc.syscall(_LANDLOCK_CREATE_RULESET, ctypes.byref(attr), ctypes.c_size_t(size), 0)
        if ruleset < 0:
            return False
        try:
            if libc.prctl(38, 1, 0, 0, 0) != 0:  # PR_SET_NO_NEW_PRIVS, required to restrict oneself
                return False
            return libc.syscall(_LANDLOCK_RESTRICT_SELF, ruleset, 0) == 0
        finally:
            os.close(ruleset)
    except (OSError, AttributeError):
        return False


def _warm_up() -> None:
    """Run the numpy paths that import modules on first use (``ndarray.max`` imports ``numpy._core._methods``):
    reward code can import nothing, and past the limits no module file can even be opened."""
    a = np.linspace(0.5, 1.5, 6).reshape(2, 3)
    for method in ("max", "min", "sum", "mean", "std", "var", "prod", "any", "all", "argmax", "argmin"):
        getattr(a, method)()
        getattr(a, method)(axis=0)
    a.round(), a.clip(0, 1), a.dot(a.T), abs(a), a.astype(np.float32), a.tolist(), float(a[0, 0]), a @ a.T
    for name in ("amax", "amin", "mean", "std", "var", "sum", "prod", "round", "nan_to_num", "median"):
        getattr(np, name, np.mean)(a)
    np.linalg.norm(a, axis=0), np.linalg.norm(a), np.cross(a[0], a[1]), np.concatenate([a, a]), np.stack([a, a])
    np.arctan2(a, a), np.hypot(a, a), np.where(a > 1, a, 0), np.isfinite(a).all(), np.allclose(a, a), str(a)


def apply_limits(memory_mb: int) -> dict:
    """Limit this process before it runs untrusted code (also used by the tests on a process of their own).

    Returns what was applied: ``{"nofile": cap, "landlock": bool}``.
    """
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if memory_mb > 0:
        limit = memory_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    landlock = _landlock()
    return {"nofile": _lock_descriptors(), "landlock": landlock}  # the lock last: Landlock needs a descriptor


class CpuBudgetExceeded(BaseException):
    """Raised in the reward code when a call's CPU budget is spent (a BaseException: no handler of the worker's
    ``except Exception`` mistakes it for a failing program, and reward code cannot catch anything)."""


_TIMER = {"armed": False}


def _on_cpu_budget(signum, frame):
    if _TIMER["armed"]:  # a signal handled after the call was disarmed is ignored
        raise CpuBudgetExceeded


def _synthetic_rows(obs, act, target, rows: int = 8):
    """``rows`` copies of the given rows, perturbed by a fixed pattern: a multi-row batch of the right shapes and
    scales.

    The vectorised mode is probed on these too, so a program whose ``if`` on an array only works on one row, or
    that reduces over the whole batch (``observation.max()``), is caught even when the first call has one row or
    identical rows.
    """
    pick = np.arange(rows) % len(obs)

    def perturb(x):  # a fixed pseudo-random pattern in [-1, 1] (numpy.random would need a file opened: no import)
        x = x[pick]
        noise = np.sin(np.arange(1, x.size + 1, dtype=np.float64).reshape(x.shape) * 12.9898 + 78.233)
        return x * (1 + 0.05 * noise) + 0.02 * np.roll(noise, 1)

    return perturb(obs), perturb(act), perturb(target)


def _same(vec, ref) -> bool:
    return list(vec[1]) == list(ref[1]) and all(
        np.allclose(x, y, rtol=1e-9, atol=1e-12, equal_nan=True)
        for x, y in zip([vec[0], *vec[1].values()], [ref[0], *ref[1].values()], strict=True)
    )


def _choose_mode(fn_loop, fn_vec, obs, act, target) -> str:
    """``vector`` if the column-batched function matches the per-transition loop on a probe, else ``loop``.

    The probe is the first (up to 64) rows plus 8 perturbed copies of them. The loop must succeed on the real rows
    (its error is the call's); on the perturbed ones a failure only means the vectorised mode cannot be checked.
    """
    probe = min(len(obs), 64)
    real = (obs[:probe], act[:probe], target[:probe])
    ref = _loop(fn_loop, *real)
    fake = _synthetic_rows(*real)
    try:
        ref_fake = _loop(fn_loop, *fake)
    except Exception:  # noqa: BLE001  (perturbed rows outside the program's domain: cannot check, run the loop)
        return "loop"
    rows = [np.concatenate([r, f]) for r, f in zip(real, fake, strict=True)]
    try:
        vec = _as_outputs(fn_vec(*(x.T for x in rows)), len(rows[0]))
    except Exception:  # noqa: BLE001  (code that cannot run on columns falls back to the loop)
        return "loop"
    if list(ref[1]) != list(ref_fake[1]):
        return "loop"
    both = np.concatenate([ref[0], ref_fake[0]]), {k: np.concatenate([ref[1][k], ref_fake[1][k]]) for k in ref[1]}
    return "vector" if _same(vec, both) else "loop"


def _read(stream):
    head = stream.read(4)
    if len(head) < 4:
        return None, b""
    (size,) = struct.unpack("<I", head)
    header = json.loads(stream.read(size))
    payload = stream.read(header.get("payload_bytes", 0))
    return header, payload


def _write(stream, header: dict, payload: bytes = b"") -> None:
    header["payload_bytes"] = len(payload)
    raw = json.dumps(header).encode()
    stream.write(struct.pack("<I", len(raw)) + raw + payload)
    stream.flush()


def _as_outputs(result, n: int):
    if not (isinstance(result, tuple) and len(result) == 2 and isinstance(result[1], dict)):
        raise TypeError("reward_function must return (total_reward, {component_name: value})")
    total = np.broadcast_to(np.asarray(result[0], dtype=np.float64), (n,)).copy()
    components = {}
    for key, value in result[1].items():
        if not isinstance(key, str):
            raise TypeError(f"component names must be strings, got {type(key).__name__}")
        components[key] = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    return total, components


def _loop(fn, obs, act, target):
    totals, parts = [], []
    for i in range(len(obs)):
        total, components = _as_outputs(fn(obs[i], act[i], target[i]), 1)
        totals.append(total[0])
        parts.append({k: v[0] for k, v in components.items()})
    names = list(parts[0]) if parts else []
    if any(list(p) != names for p in parts):
        raise ValueError("reward components differ between transitions")
    return np.array(totals), {k: np.array([p[k] for p in parts]) for k in names}


def _check(total, components, n: int):
    """Why the outputs are unusable (wrong shape, not finite, components not summing to the total), or None.

    The range is not checked: the method clips the total to its own clip (the paper's FRM to [-0.5, 0.5]).
    """
    if total.shape != (n,):
        return f"total reward has shape {total.shape}, expected ({n},)"
    if not np.all(np.isfinite(total)):
        return "total reward is not finite (NaN or inf)"
    for key, value in components.items():
        if not np.all(np.isfinite(value)):
            return f"component {key!r} is not finite"
    if components:
        gap = np.abs(sum(components.values()) - total).max()
        if gap > 1e-5:
            return f"components do not sum to the total reward (largest gap {gap:.3g})"
    return None


def _evaluate(state: dict, fn_loop, fn_vec, obs, act, target):
    """The call's outputs, in the mode chosen on the first call (a vectorised run that raises is redone per row)."""
    if state["mode"] is None:
        state["mode"] = _choose_mode(fn_loop, fn_vec, obs, act, target)
    if state["mode"] == "vector":
        try:
            return _as_outputs(fn_vec(obs.T, act.T, target.T), len(obs))
        except Exception:  # noqa: BLE001  (the probe missed a row-dependent branch: the loop is the reference)
            state["mode"] = "loop"
    return _loop(fn_loop, obs, act, target)


def _set_cpu_budget(seconds: float, cpu_hard) -> None:
    """Arm a CPU-time timer for this call (it raises :class:`CpuBudgetExceeded` in the reward code), with the soft
    RLIMIT_CPU half a second to a second and a half behind it for code that never returns to the interpreter (a
    long C loop): past it SIGXCPU ends the worker."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu = int(math.ceil(usage.ru_utime + usage.ru_stime + seconds + 0.5))
    if cpu_hard != resource.RLIM_INFINITY:
        cpu = min(cpu, cpu_hard)
    # Only the soft limit moves (past it SIGXCPU ends the worker): a hard limit, once lowered, cannot be raised
    # again without privileges, so lowering it per call killed every worker after its first second of CPU.
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu_hard))
    _TIMER["armed"] = True
    signal.setitimer(signal.ITIMER_PROF, max(seconds, 1e-3))


def _disarm() -> None:
    signal.setitimer(signal.ITIMER_PROF, 0)
    _TIMER["armed"] = False


def main() -> None:
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    header, _ = _read(stdin)
    _warm_up()
    apply_limits(int(header.get("memory_mb", 2048)))
    sys.setrecursionlimit(200)
    signal.signal(signal.SIGPROF, _on_cpu_budget)
    column_np = ColumnNumpy()
    try:
        code = compile(header["source"], "<reward program>", "exec")
        scope_loop = {"__builtins__": _builtins(np), "np": np, "numpy": np, "math": math}
        scope_vec = {"__builtins__": _builtins(column_np), "np": column_np, "numpy": column_np, "math": math}
        exec(code, scope_loop)
        exec(code, scope_vec)
        fn_loop, fn_vec = scope_loop["reward_function"], scope_vec["reward_function"]
        _write(stdout, {"ok": True})
    except Exception as err:  # noqa: BLE001  (any failure of hostile code is reported, not raised)
        _write(stdout, {"ok": False, "error": f"{type(err).__name__}: {err}"})
        return
    state = {"mode": None}
    _, cpu_hard = resource.getrlimit(resource.RLIMIT_CPU)
    while True:
        header, payload = _read(stdin)
        if header is None:
            return
        n, (d, a, t) = header["n"], header["dims"]
        flat = np.frombuffer(payload, dtype=np.float64)
        obs = flat[: n * d].reshape(n, d)
        act = flat[n * d : n * (d + a)].reshape(n, a)
        target = flat[n * (d + a) :].reshape(n, t)
        budget = float(header["cpu_s"])
        try:
            _set_cpu_budget(budget, cpu_hard)
            try:
                total, components = _evaluate(state, fn_loop, fn_vec, obs, act, target)
                problem = _check(total, components, n)
            finally:
                _disarm()
        except CpuBudgetExceeded:
            problem = f"CPU time limit exceeded ({budget:.3g} s for {n} rows)"
        except MemoryError:
            problem = "MemoryError: the reward program exceeded its memory limit"
        except RecursionError:
            problem = "RecursionError: recursion too deep"
        except Exception as err:  # noqa: BLE001
            problem = f"{type(err).__name__}: {err}"
        if problem:
            _write(stdout, {"ok": False, "error": problem})
            continue
        names = list(components)
        body = total.tobytes() + b"".join(components[k].tobytes() for k in names)
        _write(stdout, {"ok": True, "mode": state["mode"], "components": names}, body)


if __name__ == "__main__":
    main()
