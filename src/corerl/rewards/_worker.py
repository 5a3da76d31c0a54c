"""Sandbox worker: runs one validated reward program on batches sent over stdin/stdout.

Started by :mod:`corerl.rewards.program` as ``python -I <this file>`` with an empty environment. It imports numpy
and math, then limits itself (:func:`apply_limits`) before it compiles any reward code. Each call runs under a CPU
budget the parent sizes to the batch. Reward code runs with a restricted set of builtins (no ``open``). Messages are
a 4-byte length, a JSON header, then raw float64 arrays; nothing from this process is ever unpickled by the parent.

Besides no file growth and an address-space cap, the limits are layers, each of which stops a read or a connection
on its own, for code that got past the validator and the builtins (numpy itself reaches ``os``:
``np._pytesttester.os``):

- no free descriptor (RLIMIT_NOFILE at the count in use, every lower slot taken): ``open``/``socket`` fail with
  EMFILE. Alone it is not enough: code that can call ``close()`` frees a slot.
- Landlock (Linux >= 5.13, unprivileged): no file-system access by path at all, reads included; no TCP bind or
  connect (ABI >= 4); no abstract unix sockets or signals outside the worker (ABI >= 6). EACCES.
- a seccomp filter (x86-64 and arm64, Linux >= 3.5): no open, socket, exec, file-system change, signal to another
  process, process-memory access, io_uring, or resource limit other than its own CPU one. EPERM. On a kernel
  without Landlock this is what stops a read.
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


def _fill_descriptor_gaps() -> int:
    """Take every free slot below the highest descriptor in use (read-only ``/dev/null``); returns one past it.

    Capping RLIMIT_NOFILE at that count then makes every ``open``/``socket``/``pipe`` fail with EMFILE: the
    lowest-free rule would reuse a gap. ``RLIMIT_FSIZE = 0`` alone still lets ``open(path, "w")`` create or
    truncate a file, and a cap one above the descriptors in use left one free.
    """
    in_use = _open_descriptors()
    top = max([2, *in_use]) + 1
    for _ in range(top - len(in_use)):
        os.open(os.devnull, os.O_RDONLY)
    return top


_LIBC = ctypes.CDLL(None, use_errno=True)
_PR_SET_NO_NEW_PRIVS, _PR_SET_SECCOMP, _SECCOMP_MODE_FILTER = 38, 22, 2

# Landlock (Linux >= 5.13): an unprivileged process can give up file-system and network rights for good.
_LANDLOCK_CREATE_RULESET, _LANDLOCK_RESTRICT_SELF = 444, 446  # the unified syscall table (x86-64, arm64, ...)
_FS_RIGHTS_BY_ABI = {1: (1 << 13) - 1, 2: (1 << 14) - 1, 3: (1 << 15) - 1, 5: (1 << 16) - 1}
"""Every file-system right each ABI knows (execute, write and read files, read directories, remove, make ...;
refer from 2, truncate from 3, device ioctl from 5): with no rule granting any back, no path can be opened."""
_NET_TCP = (1 << 0) | (1 << 1)  # bind, connect (ABI 4)
_SCOPES = (1 << 0) | (1 << 1)  # abstract unix sockets, signals (ABI 6)


def landlock_abi() -> int:
    """The Landlock ABI version of this kernel (0 where it has none)."""
    try:
        abi = _LIBC.syscall(_LANDLOCK_CREATE_RULESET, None, ctypes.c_size_t(0), ctypes.c_uint32(1))
    except (OSError, AttributeError):
        return 0
    return max(int(abi), 0)


def _landlock() -> bool:
    """Forbid all file-system access by path (reads included), TCP, and (ABI >= 6) abstract unix sockets and
    signals beyond this process. True if applied."""
    abi = landlock_abi()
    if abi < 1:
        return False
    fs = _FS_RIGHTS_BY_ABI[max(k for k in _FS_RIGHTS_BY_ABI if k <= abi)]
    attr = (ctypes.c_uint64 * 3)(fs, _NET_TCP if abi >= 4 else 0, _SCOPES if abi >= 6 else 0)
    size = 24 if abi >= 6 else 16 if abi >= 4 else 8
    ruleset = _LIBC.syscall(_LANDLOCK_CREATE_RULESET, ctypes.byref(attr), ctypes.c_size_t(size), 0)
    if ruleset < 0:
        return False
    try:
        if _LIBC.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:  # required to restrict oneself
            return False
        return _LIBC.syscall(_LANDLOCK_RESTRICT_SELF, ruleset, 0) == 0
    finally:
        os.close(ruleset)


# seccomp: a classic-BPF filter on system-call numbers. After its limits the worker only reads and writes its pipes,
# moves its CPU limit and its timer, and allocates memory; each call below fails with EPERM.
_AUDIT_ARCH = {"x86_64": 0xC000003E, "aarch64": 0xC00000B7}
_DENIED_SYSCALLS = {
    "x86_64": {
        "open": 2, "creat": 85, "openat": 257, "openat2": 437, "open_by_handle_at": 304, "memfd_create": 319,
        "socket": 41, "socketpair": 53, "connect": 42, "bind": 49, "listen": 50, "accept": 43, "accept4": 288,
        "execve": 59, "execveat": 322, "io_uring_setup": 425,
        "truncate": 76, "rename": 82, "mkdir": 83, "rmdir": 84, "link": 86, "unlink": 87, "symlink": 88,
        "chmod": 90, "chown": 92, "lchown": 94, "mknod": 133, "mkdirat": 258, "mknodat": 259, "fchownat": 260,
        "unlinkat": 263, "renameat": 264, "linkat": 265, "symlinkat": 266, "fchmodat": 268, "renameat2": 316,
        "fchmodat2": 452, "mount": 165, "umount2": 166, "chroot": 161, "pivot_root": 155, "unshare": 272,
        "setns": 308, "ptrace": 101, "process_vm_readv": 310, "process_vm_writev": 311, "pidfd_open": 434,
        "pidfd_getfd": 438, "pidfd_send_signal": 424, "kill": 62, "tkill": 200, "tgkill": 234,
        "rt_sigqueueinfo": 129, "rt_tgsigqueueinfo": 297, "setrlimit": 160,
    },
    "aarch64": {
        "openat": 56, "openat2": 437, "open_by_handle_at": 265, "memfd_create": 279,
        "socket": 198, "socketpair": 199, "bind": 200, "listen": 201, "accept": 202, "connect": 203, "accept4": 242,
        "execve": 221, "execveat": 281, "io_uring_setup": 425,
        "truncate": 45, "mknodat": 33, "mkdirat": 34, "unlinkat": 35, "symlinkat": 36, "linkat": 37,
        "renameat": 38, "renameat2": 276, "fchmodat": 53, "fchmodat2": 452, "fchownat": 54, "mount": 40,
        "umount2": 39, "chroot": 51, "pivot_root": 41, "unshare": 97, "setns": 268, "ptrace": 117,
        "process_vm_readv": 270, "process_vm_writev": 271, "pidfd_open": 434, "pidfd_getfd": 438,
        "pidfd_send_signal": 424, "kill": 129, "tkill": 130, "tgkill": 131, "rt_sigqueueinfo": 138,
        "rt_tgsigqueueinfo": 240, "setrlimit": 164,
    },
}  # fmt: skip
_PRLIMIT64 = {"x86_64": 302, "aarch64": 261}
_RET_ALLOW, _RET_EPERM = 0x7FFF0000, 0x00050000 | 1  # SECCOMP_RET_ALLOW, SECCOMP_RET_ERRNO | EPERM


class _SockFilter(ctypes.Structure):
    _fields_ = [("code", ctypes.c_uint16), ("jt", ctypes.c_uint8), ("jf", ctypes.c_uint8), ("k", ctypes.c_uint32)]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_uint16), ("filter", ctypes.POINTER(_SockFilter))]


def seccomp_program(machine: str) -> list[tuple[int, int, int, int]]:
    """The filter for ``machine`` (``os.uname().machine``) as classic-BPF ``(code, jt, jf, k)`` instructions.

    A call through another ABI than the native one (x86-64's i386 and x32 entries) is denied outright.
    ``prlimit64`` may read any limit but set only this process's RLIMIT_CPU (the per-call budget). Arguments are
    read as their low and high 32-bit words (both architectures are little-endian).
    """
    ld, jeq, jge, ret = 0x20, 0x15, 0x35, 0x06  # BPF_LD|W|ABS, BPF_JMP|JEQ|K, BPF_JMP|JGE|K, BPF_RET|K

    def arg(i: int, high: bool = False) -> int:  # offset of syscall argument i in struct seccomp_data
        return 16 + 8 * i + (4 if high else 0)

    code: list[tuple] = [(ld, 0, 0, 4), (jeq, 0, "deny", _AUDIT_ARCH[machine]), (ld, 0, 0, 0)]
    if machine == "x86_64":
        code.append((jge, "deny", 0, 0x40000000))  # x32
    code.append((jeq, "prlimit", 0, _PRLIMIT64[machine]))
    code += [(jeq, "deny", 0, nr) for nr in sorted(_DENIED_SYSCALLS[machine].values())]
    code.append((ret, 0, 0, _RET_ALLOW))
    code.append(("prlimit",))  # new limit NULL: a read
    code += [(ld, 0, 0, arg(2)), (jeq, 0, "set", 0), (ld, 0, 0, arg(2, True)), (jeq, "allow", 0, 0)]
    code.append(("set",))  # pid 0 (itself) and RLIMIT_CPU only
    code += [(ld, 0, 0, arg(0)), (jeq, 0, "deny", 0), (ld, 0, 0, arg(0, True)), (jeq, 0, "deny", 0)]
    code += [(ld, 0, 0, arg(1)), (jeq, "allow", "deny", resource.RLIMIT_CPU)]
    code += [("allow",), (ret, 0, 0, _RET_ALLOW), ("deny",), (ret, 0, 0, _RET_EPERM)]
    labels: dict[str, int] = {}
    body = []
    for item in code:
        if len(item) == 1:
            labels[item[0]] = len(body)
        else:
            body.append(item)
    out = []
    for i, (op, jt, jf, k) in enumerate(body):
        jt, jf = (labels[j] - i - 1 if isinstance(j, str) else j for j in (jt, jf))
        if not (0 <= jt < 256 and 0 <= jf < 256):
            raise ValueError("seccomp filter jump out of range")
        out.append((op, jt, jf, k))
    return out


def _seccomp() -> bool:
    """Install the seccomp filter (:func:`seccomp_program`). True if applied (x86-64 and arm64 only)."""
    machine = os.uname().machine
    if machine not in _AUDIT_ARCH:
        return False
    program = seccomp_program(machine)
    filters = (_SockFilter * len(program))(*[_SockFilter(*insn) for insn in program])
    fprog = _SockFprog(len(program), filters)
    if _LIBC.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
        return False
    return _LIBC.prctl(_PR_SET_SECCOMP, _SECCOMP_MODE_FILTER, ctypes.byref(fprog), 0, 0) == 0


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


def apply_limits(memory_mb: int, landlock: bool = True, seccomp: bool = True) -> dict:
    """Limit this process before it runs untrusted code (also used by the tests on a process of their own).

    ``landlock`` and ``seccomp`` may be turned off only to test the layers one at a time (a kernel without
    Landlock, say). Returns what was applied: ``{"nofile": cap, "landlock": bool, "seccomp": bool}``.
    """
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if memory_mb > 0:
        limit = memory_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    top = _fill_descriptor_gaps()  # before Landlock: past it not even /dev/null can be opened
    applied_landlock = _landlock() if landlock else False  # its ruleset descriptor, at ``top``, is closed again
    resource.setrlimit(resource.RLIMIT_NOFILE, (top, top))
    applied_seccomp = _seccomp() if seccomp else False  # last: it forbids what the steps above do
    return {"nofile": top, "landlock": applied_landlock, "seccomp": applied_seccomp}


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

    The range is not checked: the method clips the total to its own clip (CoRe's formal reward: ``frm.clip``, [-1, 1]).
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
