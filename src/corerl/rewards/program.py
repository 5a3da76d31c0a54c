"""Reward programs: LLM-written ``reward_function(observation, action, target_pos)`` made safe and batched.

Pipeline: extract the code from the answer by AST (the last fenced python block that defines the function),
validate it against an allow-list of syntax, names and attributes, then run it in a sandbox worker process
(:mod:`corerl.rewards._worker`) with CPU-time, memory and wall-clock limits. The worker evaluates whole batches
at once when the code's per-transition semantics survive column batching (checked against a loop on a probe),
else it loops. Every failure is a :class:`~corerl.errors.RewardProgramError` with a one-line reason.
"""

from __future__ import annotations

import ast
import atexit
import contextlib
import hashlib
import json
import re
import select
import struct
import subprocess
import sys
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from corerl.errors import RewardProgramError

ENTRY = "reward_function"
SIGNATURE = ("observation", "action", "target_pos")

_ALLOWED_NODES = (
    ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Return, ast.Assign, ast.AugAssign, ast.AnnAssign,
    ast.Expr, ast.If, ast.For, ast.IfExp, ast.BoolOp, ast.BinOp, ast.UnaryOp, ast.Compare, ast.Call, ast.Name,
    ast.Load, ast.Store, ast.Attribute, ast.Subscript, ast.Slice, ast.Tuple, ast.List, ast.Dict, ast.Constant,
    ast.keyword, ast.ListComp, ast.GeneratorExp, ast.DictComp, ast.comprehension, ast.Pass, ast.Break,
    ast.Continue, ast.Import, ast.alias, ast.Starred,
    ast.And, ast.Or, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow, ast.USub, ast.UAdd,
    ast.Not, ast.Eq, ast.NotEq, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.MatMult, ast.In, ast.NotIn, ast.Is, ast.IsNot,
)  # fmt: skip
_MODULES = {"numpy", "math"}
_NUMPY_ATTRS = {
    "abs", "absolute", "all", "any", "arccos", "arcsin", "arctan", "arctan2", "arange", "array", "asarray", "ceil",
    "clip", "concatenate", "cos", "cosh", "cross", "dot", "e", "exp", "exp2", "expm1", "float32", "float64", "floor",
    "full", "hypot", "inf", "isfinite", "linalg", "linspace", "log", "log10", "log1p", "log2", "max", "maximum",
    "mean", "min", "minimum", "nan_to_num", "norm", "ones", "ones_like", "pi", "power", "prod", "round", "sign",
    "sin", "sinh", "sqrt", "square", "stack", "std", "sum", "tan", "tanh", "var", "where", "zeros", "zeros_like",
    "amax", "amin", "argmax", "argmin", "radians", "degrees",
}  # fmt: skip
_MATH_ATTRS = {
    "acos", "asin", "atan", "atan2", "ceil", "cos", "cosh", "e", "exp", "fabs", "floor", "hypot", "inf", "isfinite",
    "log", "log10", "log1p", "pi", "pow", "sin", "sinh", "sqrt", "tan", "tanh", "tau", "radians", "degrees",
}  # fmt: skip
_BUILTINS = {
    "abs", "all", "any", "bool", "dict", "divmod", "enumerate", "float", "int", "isinstance", "len", "list", "max",
    "min", "pow", "range", "reversed", "round", "sorted", "sum", "tuple", "zip", "True", "False", "None",
}  # fmt: skip
_BANNED_ATTRS = {"format", "format_map", "tofile", "dump", "dumps", "ctypes", "mro", "load", "save", "fromfile"}
_BANNED_ATTR_PREFIXES = ("_", "gi_", "f_", "co_", "cr_", "ag_", "tb_", "func_")
_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+-]*)[ \t]*\n(.*?)```", re.DOTALL)


def extract_code(answer: str) -> str:
    """The last fenced code block (python or unlabeled) that parses and defines ``reward_function``.

    Raises:
        RewardProgramError: No such block (prose is never taken for code).
    """
    candidates = []
    broken = None  # the syntax error of the last block that tries to define reward_function
    for lang, body in _FENCE.findall(answer):
        if lang.lower() not in ("", "python", "py", "python3"):
            continue
        try:
            tree = ast.parse(body)
        except SyntaxError as err:
            if f"def {ENTRY}" in body:
                broken = f"syntax error in the code block, line {err.lineno}: {err.msg}"
            continue
        if any(isinstance(n, ast.FunctionDef) and n.name == ENTRY for n in tree.body):
            candidates.append(body)
    if not candidates and broken:
        raise RewardProgramError(broken)
    if not candidates:
        if "```" not in answer:
            try:  # a bare program (e.g. the offline proposer's output) is accepted as is
                tree = ast.parse(answer)
                if any(isinstance(n, ast.FunctionDef) and n.name == ENTRY for n in tree.body):
                    return answer
            except SyntaxError:
                pass
        raise RewardProgramError(f"no python code block defining {ENTRY}(observation, action, target_pos) found")
    return candidates[-1]


_MODULE_NAMES = {"np": "numpy", "numpy": "numpy", "math": "math"}
# What each provided module (or submodule) lets reward code reach: ``module.attr`` for these names only.
_MODULE_ATTRS = {"numpy": _NUMPY_ATTRS, "math": _MATH_ATTRS, "numpy.linalg": {"norm"}}
_SUBMODULES = {"numpy.linalg"}  # attributes of the provided modules that are modules themselves


def component_names(source: str) -> list[str]:
    """The component names a program's ``reward_function`` returns, read off its source without running it: the
    string keys of the dict in its last ``return total, {...}`` (a dict literal, or a name last bound to one in the
    function before that return), else ``[]``."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return []
    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "reward_function"]
    if not functions:
        return []
    nodes = sorted(ast.walk(functions[-1]), key=lambda n: (getattr(n, "lineno", 0), getattr(n, "col_offset", 0)))
    dicts: dict[str, ast.Dict] = {}  # name -> the dict literal last bound to it so far
    names: list[str] = []
    for node in nodes:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict):
            dicts.update({t.id: node.value for t in node.targets if isinstance(t, ast.Name)})
        elif isinstance(node, ast.Return) and isinstance(node.value, ast.Tuple) and len(node.value.elts) == 2:
            parts = node.value.elts[1]
            parts = dicts.get(parts.id) if isinstance(parts, ast.Name) else parts
            if isinstance(parts, ast.Dict):
                names = [k.value for k in parts.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)]
    return names


def _module_path(node: ast.AST) -> str | None:
    """The module an expression evaluates to (``numpy``, ``math``, ``numpy.linalg``), or None for any other value."""
    if isinstance(node, ast.Name):
        return _MODULE_NAMES.get(node.id)
    if isinstance(node, ast.Attribute):
        base = _module_path(node.value)
        if base is not None and f"{base}.{node.attr}" in _SUBMODULES:
            return f"{base}.{node.attr}"
    return None


def validate(source: str) -> ast.Module:
    """Check ``source`` against the allow-list; returns its AST or raises with the first violation.

    A module (``np``, ``math``, ``np.linalg``) may only be the base of an attribute on its allow-list
    (``np.linalg.norm(...)``): never bound to a name, passed, returned, stored in a container or used as a default,
    since ``m = np.linalg`` followed by ``m.<anything>`` would get past the attribute allow-list.
    """
    try:
        tree = ast.parse(source)
    except SyntaxError as err:
        raise RewardProgramError(f"syntax error line {err.lineno}: {err.msg}") from None
    defined = {ENTRY}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            defined.add(node.name)
    assigned = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    assigned |= {a.arg for n in ast.walk(tree) if isinstance(n, ast.arguments) for a in n.args + n.kwonlyargs}
    bases = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    for node in ast.walk(tree):
        line = getattr(node, "lineno", "?")
        if not isinstance(node, _ALLOWED_NODES):
            raise RewardProgramError(f"line {line}: {type(node).__name__} is not allowed in reward code")
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name not in _MODULES or (alias.asname and alias.asname not in ("np", alias.name)):
                    raise RewardProgramError(f"line {line}: import of {alias.name!r} (numpy and math are provided)")
        if isinstance(node, ast.FunctionDef):
            if node.decorator_list:
                raise RewardProgramError(f"line {line}: decorators are not allowed")
            if node.args.vararg or node.args.kwarg:
                raise RewardProgramError(f"line {line}: *args/**kwargs are not allowed")
        if isinstance(node, ast.arg) and (node.arg.startswith("_") or node.arg in _MODULE_NAMES):
            raise RewardProgramError(f"line {line}: {node.arg!r} cannot be a parameter name")
        module = _module_path(node)
        if module is not None and id(node) not in bases:
            shown = module.replace("numpy", "np")
            raise RewardProgramError(
                f"line {line}: the module {shown} may only be used as {shown}.<function> (not bound, passed or stored)"
            )
        if isinstance(node, ast.Attribute):
            _check_attribute(node, line)
        if isinstance(node, ast.Name):
            name = node.id
            if name.startswith("_"):
                raise RewardProgramError(f"line {line}: name {name!r} is not allowed (no private or dunder names)")
            if name in _MODULE_NAMES and isinstance(node.ctx, ast.Load):
                continue  # checked where used as an attribute base
            if isinstance(node.ctx, ast.Load) and name not in _BUILTINS | assigned | defined:
                raise RewardProgramError(f"line {line}: unknown name {name!r} (only numpy, math and safe builtins)")
            if isinstance(node.ctx, ast.Store) and name in (*_MODULE_NAMES, *_BUILTINS):
                raise RewardProgramError(f"line {line}: cannot rebind {name!r}")
    entry = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == ENTRY]
    if not entry:
        raise RewardProgramError(f"no function {ENTRY} defined")
    args = tuple(a.arg for a in entry[-1].args.args)
    if args != SIGNATURE:
        raise RewardProgramError(f"{ENTRY} must take {SIGNATURE}, got {args}")
    return tree


def _check_attribute(node: ast.Attribute, line) -> None:
    attr = node.attr
    if attr.startswith(_BANNED_ATTR_PREFIXES) or attr in _BANNED_ATTRS:
        raise RewardProgramError(f"line {line}: attribute {attr!r} is not allowed")
    module = _module_path(node.value)
    if module is None:
        return
    if attr not in _MODULE_ATTRS[module]:
        raise RewardProgramError(f"line {line}: {module}.{attr} is not on the allow-list")
    if not isinstance(node.ctx, ast.Load):
        raise RewardProgramError(f"line {line}: cannot assign to {module}.{attr}")


@dataclass(frozen=True)
class SandboxLimits:
    """Limits of one reward-program worker.

    A call on ``n`` rows may use ``cpu_budget(n) = min(cpu_s, cpu_base_s + cpu_per_row_s * n)`` CPU seconds and
    ``wall_budget(n) = min(wall_s, 1.5 * cpu_budget(n) + 5)`` wall-clock seconds.

    The defaults, measured on a 2-core x86 CPU: an ordinary vectorised program (``corerl.bench.TYPICAL_PROGRAM``,
    39-d observations) costs 0.9-1.8 us of worker CPU per row, a branchy one run per row 46 us. At 150 us per row
    the vectorised one has over 80x headroom, the per-row one 3x, and a full chunk (131,072 rows, 4 of them for a
    500,000-row relabel) gets 20.7 s, capped at ``cpu_s`` = 20 s, what every call had before; a program that loops
    forever on 64 rows is stopped after 1.01 s of CPU instead of 20.

    Attributes:
        cpu_s: Most CPU seconds of one call, whatever its size.
        wall_s: Most wall-clock seconds of one call, and of the worker's startup.
        memory_mb: Address-space cap of the worker.
        chunk: Transitions per call when evaluating a large batch.
        cpu_base_s: CPU seconds of every call, whatever its size.
        cpu_per_row_s: CPU seconds added per row of the call.
    """

    cpu_s: float = 20.0
    wall_s: float = 30.0
    memory_mb: int = 2048
    chunk: int = 131_072
    cpu_base_s: float = 1.0
    cpu_per_row_s: float = 150e-6

    def cpu_budget(self, rows: int) -> float:
        """CPU seconds a call on ``rows`` rows may use."""
        return min(self.cpu_s, self.cpu_base_s + self.cpu_per_row_s * rows)

    def wall_budget(self, rows: int) -> float:
        """Wall-clock seconds a call on ``rows`` rows may take (1.5x its CPU budget plus 5 s for a loaded host)."""
        return min(self.wall_s, 1.5 * self.cpu_budget(rows) + 5.0)


_WORKER_FILE = str(Path(__file__).with_name("_worker.py"))
_LIVE: weakref.WeakSet = weakref.WeakSet()


class _Worker:
    def __init__(self, source: str, limits: SandboxLimits) -> None:
        env = {"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-I", _WORKER_FILE],  # -I: no PYTHON* variables, no user site, no cwd on the path
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            cwd="/",
            close_fds=True,
        )
        self.limits = limits
        _LIVE.add(self)
        reply, _ = self.call({"source": source, "memory_mb": limits.memory_mb}, b"")
        if not reply["ok"]:
            self.kill()
            raise RewardProgramError(f"reward code failed to load: {reply['error']}")

    def call(self, header: dict, payload: bytes, wall_s: float | None = None) -> tuple[dict, bytes]:
        header = {**header, "payload_bytes": len(payload)}
        raw = json.dumps(header).encode()
        wall_s = self.limits.wall_s if wall_s is None else wall_s
        try:
            self.proc.stdin.write(struct.pack("<I", len(raw)) + raw + payload)
            self.proc.stdin.flush()
            deadline = time.monotonic() + wall_s
            head = self._read(4, deadline)
            (size,) = struct.unpack("<I", head)
            reply = json.loads(self._read(size, deadline))
            body = self._read(int(reply.get("payload_bytes", 0)), deadline)
        except TimeoutError:  # before OSError, its base class
            self.kill()
            raise RewardProgramError(f"reward program timed out (wall-clock limit {wall_s:.3g} s)") from None
        except (BrokenPipeError, EOFError, struct.error, json.JSONDecodeError, OSError, ValueError):
            self.kill()
            code = self.proc.poll()
            why = "CPU time limit" if code == -24 else f"exit status {code}"
            raise RewardProgramError(f"reward program killed its worker ({why})") from None
        return reply, body

    def _read(self, n: int, deadline: float) -> bytes:
        out = bytearray()
        fd = self.proc.stdout.fileno()
        while len(out) < n:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise TimeoutError
            chunk = self.proc.stdout.read1(n - len(out))
            if not chunk:
                raise EOFError
            out += chunk
        return bytes(out)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                stream.close()


@atexit.register
def _kill_workers() -> None:
    for worker in list(_LIVE):
        worker.kill()


class RewardProgram:
    """A validated reward program, evaluated in a sandbox worker over whole batches.

    Call it as ``program(obs[B, D], act[B, A], target[B, 3]) -> (reward[B], {component: [B]})``.
    """

    def __init__(self, source: str, limits: SandboxLimits | None = None) -> None:
        self.source = source
        self.limits = limits or SandboxLimits()
        self.id = hashlib.sha256(source.encode()).hexdigest()[:12]
        self.mode: str | None = None
        self.components: tuple[str, ...] | None = None
        self._worker: _Worker | None = None

    def _ensure_worker(self) -> _Worker:
        if self._worker is None or self._worker.proc.poll() is not None:
            self._worker = _Worker(self.source, self.limits)
        return self._worker

    def __call__(
        self, obs: np.ndarray, act: np.ndarray, target: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        obs, act, target = (np.ascontiguousarray(x, dtype=np.float64) for x in (obs, act, target))
        n = len(obs)
        if not (len(act) == n == len(target)) or obs.ndim != 2 or act.ndim != 2 or target.ndim != 2:
            raise ValueError("obs, act and target must be 2-d arrays with one row per transition")
        totals, parts = [], []
        for start in range(0, max(n, 1), self.limits.chunk):
            stop = min(n, start + self.limits.chunk)
            total, components = self._call(obs[start:stop], act[start:stop], target[start:stop])
            totals.append(total)
            parts.append(components)
        names = list(parts[0])
        return np.concatenate(totals), {k: np.concatenate([p[k] for p in parts]) for k in names}

    def _call(self, obs, act, target):
        n = len(obs)
        worker = self._ensure_worker()
        header = {"n": n, "dims": [obs.shape[1], act.shape[1], target.shape[1]], "cpu_s": self.limits.cpu_budget(n)}
        payload = obs.tobytes() + act.tobytes() + target.tobytes()
        try:
            reply, body = worker.call(header, payload, self.limits.wall_budget(n))
        except RewardProgramError:
            self._worker = None  # replaced on the next call, never waited on
            raise
        if not reply["ok"]:
            raise RewardProgramError(f"reward program {self.id}: {reply['error']}")
        names = tuple(reply["components"])
        if self.components is not None and names != self.components:
            raise RewardProgramError(f"reward program {self.id}: components changed between calls")
        self.mode, self.components = reply["mode"], names
        values = np.frombuffer(body, dtype=np.float64).reshape(1 + len(names), n)
        return values[0].copy(), {k: values[1 + i].copy() for i, k in enumerate(names)}

    def close(self) -> None:
        """Stop the worker."""
        if self._worker is not None:
            self._worker.kill()
            self._worker = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()


def compile_reward_program(source: str, limits: SandboxLimits | None = None) -> RewardProgram:
    """Extract, validate and load reward code (an LLM answer or bare source) into a sandboxed program.

    Raises:
        RewardProgramError: With a one-line reason, for code that cannot be extracted, is not allowed, or fails
            to load in the worker.
    """
    code = extract_code(source)
    validate(code)
    program = RewardProgram(code, limits)
    program._ensure_worker()
    return program
