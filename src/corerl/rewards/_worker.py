"""Sandbox worker: runs one validated reward program on batches sent over stdin/stdout.

Started by :mod:`corerl.rewards.program` as ``python -I <this file>`` with an empty environment. It imports numpy
and math, then limits itself (no new files or sockets, no file writes, address-space and CPU-time caps) before it
compiles any reward code. Reward code runs with a restricted set of builtins. Messages are a 4-byte length, a
JSON header, then raw float64 arrays; nothing from this process is ever unpickled by the parent.
"""

import json
import math
import resource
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


def _limit(memory_mb: int) -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_NOFILE, (4, 4))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if memory_mb > 0:
        limit = memory_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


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
    if total.shape != (n,):
        return f"total reward has shape {total.shape}, expected ({n},)"
    if not np.all(np.isfinite(total)):
        return "total reward is not finite (NaN or inf)"
    if np.any(np.abs(total) > 1 + 1e-6):
        return f"total reward must lie in [-1, 1], got values in [{total.min():.4g}, {total.max():.4g}]"
    for key, value in components.items():
        if not np.all(np.isfinite(value)):
            return f"component {key!r} is not finite"
    if components:
        gap = np.abs(sum(components.values()) - total).max()
        if gap > 1e-5:
            return f"components do not sum to the total reward (largest gap {gap:.3g})"
    return None


def main() -> None:
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    header, _ = _read(stdin)
    _limit(int(header.get("memory_mb", 2048)))
    sys.setrecursionlimit(200)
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
    mode = None
    _, cpu_hard = resource.getrlimit(resource.RLIMIT_CPU)
    while True:
        header, payload = _read(stdin)
        if header is None:
            return
        used = resource.getrusage(resource.RUSAGE_SELF).ru_utime + resource.getrusage(resource.RUSAGE_SELF).ru_stime
        cpu = int(math.ceil(used + header["cpu_s"]))
        if cpu_hard != resource.RLIM_INFINITY:
            cpu = min(cpu, cpu_hard)
        # Only the soft limit moves (past it SIGXCPU ends the worker): a hard limit, once lowered, cannot be raised
        # again without privileges, so lowering it per call killed every worker after its first second of CPU.
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu_hard))
        n, (d, a, t) = header["n"], header["dims"]
        flat = np.frombuffer(payload, dtype=np.float64)
        obs = flat[: n * d].reshape(n, d)
        act = flat[n * d : n * (d + a)].reshape(n, a)
        target = flat[n * (d + a) :].reshape(n, t)
        try:
            if mode is None:  # decide once per program: vectorised if it matches the loop on a probe
                probe = min(n, 64)
                ref = _loop(fn_loop, obs[:probe], act[:probe], target[:probe])
                try:
                    vec = _as_outputs(fn_vec(obs[:probe].T, act[:probe].T, target[:probe].T), probe)
                    same = list(vec[1]) == list(ref[1]) and all(
                        np.allclose(x, y, rtol=1e-9, atol=1e-12, equal_nan=True)
                        for x, y in zip([vec[0], *vec[1].values()], [ref[0], *ref[1].values()], strict=True)
                    )
                except Exception:  # noqa: BLE001  (code that cannot run on columns falls back to the loop)
                    same = False
                mode = "vector" if same else "loop"
            if mode == "vector":
                total, components = _as_outputs(fn_vec(obs.T, act.T, target.T), n)
            else:
                total, components = _loop(fn_loop, obs, act, target)
            problem = _check(total, components, n)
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
        _write(stdout, {"ok": True, "mode": mode, "components": names}, body)


if __name__ == "__main__":
    main()
