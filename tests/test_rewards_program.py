"""Reward programs: extraction, the allow-list, the sandbox, batch = loop, output checks, hostile code."""

import os
import time

import numpy as np
import pytest

from corerl.bench import TYPICAL_PROGRAM
from corerl.errors import RewardProgramError
from corerl.rewards import SandboxLimits, compile_reward_program
from corerl.rewards.program import extract_code

GOOD = TYPICAL_PROGRAM  # the benchmark's 3-component program

# needs the per-transition loop: python `if` on a value and builtin max/min of scalars
BRANCHY = """
import math
def helper(d):
    return math.exp(-d / 0.1)
def reward_function(observation, action, target_pos):
    d = float(((observation[4] - target_pos[0]) ** 2 + (observation[5] - target_pos[1]) ** 2) ** 0.5)
    if d < 0.05:
        bonus = 0.5
    else:
        bonus = 0.0
    shaped = 0.5 * helper(d)
    total = max(-1.0, min(1.0, shaped + bonus))
    return total, {"shaped": total - bonus, "bonus": bonus}
"""


def batch(n=257, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(0, 0.3, (n, 39))
    return obs, rng.uniform(-1, 1, (n, 4)), obs[:, 36:39]


def loop_reference(source, obs, act, target):
    scope = {"np": np, "math": __import__("math")}
    exec(source, scope)
    out = [scope["reward_function"](o, a, t) for o, a, t in zip(obs, act, target, strict=True)]
    return np.array([float(r) for r, _ in out]), {k: np.array([float(c[k]) for _, c in out]) for k in out[0][1]}


@pytest.mark.parametrize(("source", "mode"), [(GOOD, "vector"), (BRANCHY, "loop")])
def test_batch_equals_per_transition_loop(source, mode):
    program = compile_reward_program(source)
    obs, act, target = batch()
    total, components = program(obs, act, target)
    ref_total, ref_components = loop_reference(source, obs, act, target)
    assert program.mode == mode
    np.testing.assert_allclose(total, ref_total, rtol=1e-9, atol=1e-12)
    assert list(components) == list(ref_components)
    for key in components:
        np.testing.assert_allclose(components[key], ref_components[key], rtol=1e-9, atol=1e-12)
    program.close()


def test_large_batches_are_chunked():
    program = compile_reward_program(GOOD, SandboxLimits(chunk=1000))
    sizes, call = [], program._call
    program._call = lambda o, a, t: (sizes.append(len(o)), call(o, a, t))[1]
    obs, act, target = batch(2500)
    total, _ = program(obs, act, target)
    ref, _ = loop_reference(GOOD, obs, act, target)
    np.testing.assert_allclose(total, ref, rtol=1e-9)
    assert sizes == [1000, 1000, 500]  # three calls to the sandbox, in order
    program.close()


def test_extraction_takes_last_python_block_defining_the_function():
    answer = (
        "Here is my analysis.\n```python\ndef helper(x):\n    return x\n```\nFirst try:\n```python\n"
        "def reward_function(observation, action, target_pos):\n    return 0.1, {}\n```\nImproved:\n```python\n"
        "def reward_function(observation, action, target_pos):\n    return 0.2, {}\n```\nDone."
    )
    assert "0.2" in extract_code(answer)
    program = compile_reward_program(answer)
    total, components = program(*batch(3))
    assert total == pytest.approx([0.2, 0.2, 0.2]) and components == {}


def code(body: str) -> str:
    return "def reward_function(observation, action, target_pos):\n" + "\n".join(
        "    " + line for line in body.strip().splitlines()
    )


HOSTILE = {
    "import os": "import os\n" + code("return 0.0, {}"),
    "import subprocess in body": code("import subprocess\nreturn 0.0, {}"),
    "from import": "from os import system\n" + code("return 0.0, {}"),
    "__import__": code("m = __import__('os')\nreturn 0.0, {}"),
    "subclasses walk": code("x = ().__class__.__bases__[0].__subclasses__()\nreturn 0.0, {}"),
    "dunder globals": code("g = reward_function.__globals__\nreturn 0.0, {}"),
    "open": code("open('/etc/passwd').read()\nreturn 0.0, {}"),
    "eval": code("eval('1+1')\nreturn 0.0, {}"),
    "exec": code("exec('x=1')\nreturn 0.0, {}"),
    "getattr": code("getattr(observation, 'shape')\nreturn 0.0, {}"),
    "globals()": code("globals()\nreturn 0.0, {}"),
    "compile": code("compile('1', 'x', 'eval')\nreturn 0.0, {}"),
    "class": "class A:\n    pass\n" + code("return 0.0, {}"),
    "while": code("while True:\n    pass\nreturn 0.0, {}"),
    "global": code("global x\nreturn 0.0, {}"),
    "lambda": code("f = lambda: 1\nreturn 0.0, {}"),
    "numpy file io": code("np.save('/tmp/x', observation)\nreturn 0.0, {}"),
    "numpy load": code("np.load('/etc/passwd')\nreturn 0.0, {}"),
    "numpy alias": code("m = np\nreturn 0.0, {}"),
    "generator frame": code("g = (i for i in range(3))\nf = g.gi_frame\nreturn 0.0, {}"),
    "private attribute": code("x = observation._data\nreturn 0.0, {}"),
    "string format escape": code("s = '{0.__class__}'.format(observation)\nreturn 0.0, {}"),
    "try except": code("try:\n    x = 1\nexcept Exception:\n    x = 2\nreturn 0.0, {}"),
    "with": code("with open('x') as f:\n    pass\nreturn 0.0, {}"),
    "decorator": "def deco(f):\n    return f\n@deco\n" + code("return 0.0, {}"),
    "wrong signature": "def reward_function(obs, act):\n    return 0.0, {}",
    "prose instead of code": "I would reward the agent for moving the hand close to the drawer handle.",
    "syntax error": "```python\ndef reward_function(observation, action, target_pos)\n    return 0\n```",
    "no reward_function": "```python\ndef reward(observation, action, target_pos):\n    return 0.0, {}\n```",
    "unknown name": code("return undefined_variable, {}"),
    "tofile": code("observation.tofile('/tmp/x')\nreturn 0.0, {}"),
}

RUNTIME = {
    "infinite loop": (code("s = 0\nfor i in range(10 ** 12):\n    s += i\nreturn 0.0, {}"), "timed out|killed|CPU"),
    "giant allocation": (code("x = np.ones((200000, 200000))\nreturn 0.0, {}"), "MemoryError|memory"),
    "recursion": (
        "def f(n):\n    return f(n + 1)\n" + code("return f(0), {}"),
        "RecursionError|killed",
    ),
    "nan": (code("return float('nan'), {}"), "not finite"),
    "inf component": (code("return 0.0, {'a': np.inf}"), "not finite"),
    "components do not sum": (code("return 0.5, {'a': 0.1, 'b': 0.1}"), "do not sum"),
    "wrong return type": (code("return 0.5"), "must return"),
    "exception": (code("x = observation[0] / 0 if False else observation[100000]\nreturn 0.0, {}"), "IndexError"),
    "zero division": (code("return 1 / 0, {}"), "ZeroDivisionError"),
    "wrong shape": (code("return np.ones(7), {}"), "shape|broadcast"),
    "string reward": (code("return 'high', {}"), "ValueError|could not convert"),
    "huge power": (code("x = 10 ** (10 ** 8)\nreturn 0.0, {}"), "timed out|killed|CPU"),
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_code_is_rejected_before_it_runs(name):
    with pytest.raises(RewardProgramError) as err:
        compile_reward_program(HOSTILE[name])
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name", list(RUNTIME))
def test_broken_code_is_killed_or_rejected_with_a_reason(name):
    source, reason = RUNTIME[name]
    limits = SandboxLimits(cpu_s=2, wall_s=4, memory_mb=1024)
    start = time.monotonic()
    program = compile_reward_program(source, limits)
    with pytest.raises(RewardProgramError, match=reason):
        program(*batch(8))
    assert time.monotonic() - start < 10
    program.close()


@pytest.mark.parametrize(
    ("body", "total", "components"),
    [("return 3.0, {'a': 2.0, 'b': 1.0}", 3.0, {"a": 2.0, "b": 1.0}), ("return -3.0, {}", -3.0, {})],
)
def test_a_total_outside_any_clip_is_accepted_and_returned_unclipped(body, total, components):
    # the sandbox never rejects a program for its range: the clip belongs to the method (frm.clip, codegen.clip)
    program = compile_reward_program(code(body), SandboxLimits(cpu_s=2, wall_s=4, memory_mb=1024))
    out, parts = program(*batch(8))
    np.testing.assert_array_equal(out, [total] * 8)
    assert {k: v.tolist() for k, v in parts.items()} == {k: [v] * 8 for k, v in components.items()}
    program.close()


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ("return float('nan'), {}", "total reward is not finite"),
        ("return 3.0, {'a': float('nan')}", "component 'a' is not finite"),
        ("return 3.0, {'a': 1.0, 'b': 1.0}", "components do not sum to the total"),
        ("return np.ones(7) * 3.0, {}", "shape|broadcast"),
    ],
)
def test_non_finite_misshapen_or_unsummed_outputs_are_still_rejected(body, reason):
    program = compile_reward_program(code(body), SandboxLimits(cpu_s=2, wall_s=4, memory_mb=1024))
    with pytest.raises(RewardProgramError, match=reason):
        program(*batch(8))
    program.close()


def test_a_killed_worker_is_replaced():
    # one long BLAS call never returns to the interpreter, so only RLIMIT_CPU (SIGXCPU) can end it
    source = code(
        "if observation[0] > 100:\n    x = np.zeros((6000, 6000)) @ np.zeros((6000, 6000))\nreturn 0.5, {'a': 0.5}"
    )
    program = compile_reward_program(source, SandboxLimits(cpu_s=1, wall_s=6))
    obs, act, target = batch(4)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)
    first = program._worker.proc.pid
    obs_bad = obs.copy()
    obs_bad[0, 0] = 1000.0
    with pytest.raises(RewardProgramError, match="killed its worker"):
        program(obs_bad, act, target)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)  # a fresh worker answers
    assert program._worker.proc.pid != first
    program.close()


def test_a_python_loop_past_its_cpu_budget_keeps_the_worker():
    source = code("if observation[0] > 100:\n    for i in range(10 ** 12):\n        pass\nreturn 0.5, {'a': 0.5}")
    program = compile_reward_program(source, SandboxLimits(cpu_s=1, wall_s=6))
    obs, act, target = batch(4)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)
    first = program._worker.proc.pid
    obs_bad = obs.copy()
    obs_bad[0, 0] = 1000.0
    with pytest.raises(RewardProgramError, match="CPU time limit exceeded"):
        program(obs_bad, act, target)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)
    assert program._worker.proc.pid == first  # stopped by its CPU timer, not killed
    program.close()


def test_a_worker_lives_past_many_short_calls():
    # Each call is far under the per-call CPU limit; together they pass it several times over. The worker used to
    # lower its hard CPU limit per call and died (exit status 1) once it had used its first second.
    # the first call (which also probes the batched mode on extra rows) is cheap; the later ones loop 10**6 times
    source = code("s = 0\nfor i in range(int(observation[0])):\n    s += i\nreturn 0.5, {'a': 0.5}")
    program = compile_reward_program(source, SandboxLimits(cpu_s=1, wall_s=5))
    obs, act, target = batch(1)
    obs[0, 0] = 0.0
    assert program(obs, act, target)[0] == pytest.approx([0.5])
    obs[0, 0] = 1e6
    worker_cpu = 0.0
    for _ in range(200):
        assert program(obs, act, target)[0] == pytest.approx([0.5])
        with open(f"/proc/{program._worker.proc.pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        worker_cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        if worker_cpu > 2.5:
            break
    assert worker_cpu > 2.5, worker_cpu  # one worker, more than twice its per-call limit in total
    program.close()


def test_a_timeout_is_reported_as_one():
    source = code("if observation[0] > 100:\n    for i in range(10 ** 12):\n        pass\nreturn 0.5, {'a': 0.5}")
    program = compile_reward_program(source, SandboxLimits(cpu_s=30, cpu_base_s=30, wall_s=3))  # CPU outlasts wall
    obs, act, target = batch(4)
    obs[0, 0] = 1000.0
    with pytest.raises(RewardProgramError, match="timed out"):
        program(obs, act, target)
    program.close()


def test_worker_sees_no_environment_and_has_no_descriptor_to_spare(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-should-not-leak")
    program = compile_reward_program(GOOD)
    program(*batch(2))
    pid = program._worker.proc.pid
    with open(f"/proc/{pid}/environ", "rb") as f:
        environ = f.read()
    assert b"sk-should-not-leak" not in environ
    with open(f"/proc/{pid}/limits") as f:
        limits = {line[:26].strip(): line[26:].split() for line in f.read().splitlines()[1:]}
    fds = sorted(int(fd) for fd in os.listdir(f"/proc/{pid}/fd"))
    soft, hard = (int(v) for v in limits["Max open files"][:2])
    # every descriptor slot below the cap is taken: the worker cannot open, create or truncate any file
    assert soft == hard == len(fds) and fds == list(range(soft))
    assert limits["Max file size"][:2] == ["0", "0"]
    with open(f"/proc/{pid}/status") as f:
        status = dict(line.split(":\t", 1) for line in f.read().splitlines() if ":\t" in line)
    assert status["Seccomp"].strip() == ("2" if _seccomp_here() else "0")  # 2: a filter is installed
    assert status["NoNewPrivs"].strip() == "1"
    program.close()


# -- A3: the worker's own limits, applied to a process of the test's, which then tries to reach the file system and
# a listening loopback port. Each layer is checked alone (``apply_limits(landlock=..., seccomp=...)``), then all.
LIMITED_CHILD = """
import importlib.util, json, os, socket, sys
spec = importlib.util.spec_from_file_location("reward_worker", sys.argv[1])
worker = importlib.util.module_from_spec(spec)
spec.loader.exec_module(worker)
new, existing, port, layers = sys.argv[2], sys.argv[3], int(sys.argv[4]), json.loads(sys.argv[5])
applied = worker.apply_limits(1024, landlock=layers["landlock"], seccomp=layers["seccomp"])
if layers["escape"]:
    os.close(2)  # what code past the validator can do (numpy reaches os): the descriptor lock leaves a slot free


def read():
    with open(existing) as f:
        return f.read()


def connect():
    with socket.socket() as s:
        s.connect(("127.0.0.1", port))
    return "connected"


attempts = {
    "read": read,
    "connect": connect,
    "create": lambda: os.close(os.open(new, os.O_CREAT | os.O_WRONLY, 0o644)),
    "open_w": lambda: open(existing, "w").close(),
    "truncate_fd": lambda: os.close(os.open(existing, os.O_WRONLY | os.O_TRUNC)),
    "truncate_path": lambda: os.truncate(existing, 0),
    "mkdir": lambda: os.mkdir(new + ".d"),
}
out = {"applied": applied}
for name, attempt in attempts.items():
    try:
        out[name] = attempt() or "ok"
    except OSError as err:
        out[name] = err.errno
print(json.dumps(out), flush=True)
"""


@pytest.fixture
def listening():
    """A TCP server on a loopback port; ``connections()`` says how many connections reached it."""
    import socket

    server = socket.create_server(("127.0.0.1", 0))
    server.setblocking(False)

    def connections() -> int:
        count = 0
        while True:
            try:
                server.accept()[0].close()
            except BlockingIOError:
                return count
            count += 1

    yield server.getsockname()[1], connections
    server.close()


def _run_limited_child(tmp_path, port, landlock=True, seccomp=True, escape=True):
    import json
    import subprocess
    import sys

    from corerl.rewards import _worker

    tmp_path.mkdir(exist_ok=True)
    new, existing = tmp_path / "created.txt", tmp_path / "existing.txt"
    existing.write_text("keep me")
    layers = json.dumps({"landlock": landlock, "seccomp": seccomp, "escape": escape})
    done = subprocess.run(
        [sys.executable, "-I", "-c", LIMITED_CHILD, _worker.__file__, str(new), str(existing), str(port), layers],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["applied"]["landlock"] == landlock or not landlock_abi()  # the layer asked for was applied
    return out, new, existing


def landlock_abi() -> int:
    from corerl.rewards import _worker

    return _worker.landlock_abi()


def _seccomp_here() -> bool:
    return os.uname().machine in ("x86_64", "aarch64")


def _untouched(tmp_path, new, existing):
    assert existing.read_text() == "keep me" and not new.exists() and not (tmp_path / "created.txt.d").exists()


def test_the_descriptor_lock_alone_stops_opening_until_a_descriptor_is_closed(tmp_path, listening):
    """Only RLIMIT_NOFILE at the count in use: every open and socket fails with EMFILE, but code that closes a
    descriptor first reads the file and connects (why Landlock and seccomp are there; it also shows the attempts
    below are real)."""
    import errno

    port, connections = listening
    out, new, _ = _run_limited_child(tmp_path, port, landlock=False, seccomp=False, escape=False)
    for name in ("read", "connect", "create", "open_w", "truncate_fd"):
        assert out[name] == errno.EMFILE, (name, out)
    assert connections() == 0 and not new.exists()
    assert (out["truncate_path"], out["mkdir"]) == ("ok", "ok")  # by path, no descriptor needed: not its job
    out, _, _ = _run_limited_child(tmp_path / "escape", port, landlock=False, seccomp=False, escape=True)
    assert (out["read"], out["connect"], connections()) == ("keep me", "connected", 1)


def test_on_a_kernel_without_landlock_seccomp_stops_reads_and_connects(tmp_path, listening):
    """Landlock off (as on a kernel without it), a descriptor freed: the seccomp filter refuses ``openat``,
    ``socket``, ``truncate`` and ``mkdir`` with EPERM before the kernel looks at the path or the port."""
    import errno

    if not _seccomp_here():
        pytest.skip(f"the seccomp filter covers x86_64 and aarch64, not {os.uname().machine}")
    port, connections = listening
    out, new, existing = _run_limited_child(tmp_path, port, landlock=False, seccomp=True)
    assert out["applied"] == {"nofile": out["applied"]["nofile"], "landlock": False, "seccomp": True}
    for name in ("read", "connect", "create", "open_w", "truncate_fd", "truncate_path", "mkdir"):
        assert out[name] == errno.EPERM, (name, out)
    assert connections() == 0
    _untouched(tmp_path, new, existing)


def test_landlock_alone_stops_reads_writes_and_tcp_by_path_and_port(tmp_path, listening):
    """seccomp off, a descriptor freed: Landlock refuses every path (reads too: EACCES) and, from ABI 4, TCP
    connect. This kernel's ABI is reported by ``landlock_abi()`` (7 on the 6.18 kernel this was written on)."""
    import errno

    abi = landlock_abi()
    if abi < 1:
        pytest.skip("this kernel has no Landlock")
    port, connections = listening
    out, new, existing = _run_limited_child(tmp_path, port, landlock=True, seccomp=False)
    for name in ("read", "create", "open_w", "truncate_fd", "truncate_path", "mkdir"):
        assert out[name] == errno.EACCES, (name, out)
    if abi >= 4:
        assert out["connect"] == errno.EACCES and connections() == 0, out
    _untouched(tmp_path, new, existing)


def test_all_layers_together_stop_reads_writes_and_connects(tmp_path, listening):
    import errno

    port, connections = listening
    out, new, existing = _run_limited_child(tmp_path, port)
    expected = errno.EPERM if _seccomp_here() else errno.EACCES if landlock_abi() >= 4 else None
    if expected is None:
        pytest.skip("neither the seccomp filter nor Landlock's TCP rules apply on this machine")
    for name in ("read", "connect", "create", "open_w", "truncate_fd", "truncate_path", "mkdir"):
        assert out[name] == expected, (name, out)
    assert connections() == 0
    _untouched(tmp_path, new, existing)


# -- A4: the real worker, loading code that read or connect ------------------------------------------------------
ESCAPE = """
def reward_function(observation, action, target_pos):
    ct = np._core._internal.ctypes
    libc = ct.CDLL(None, use_errno=True)
    libc.close(2)
    fd = libc.open(PATH, 0)
    read = -float(ct.get_errno())
    if fd >= 0:
        buffer = ct.create_string_buffer(100)
        count = libc.read(fd, buffer, 100)
        read = float(sum(buffer.raw[:count]))
        libc.close(fd)
    sock = libc.socket(2, 1, 0)
    connect = 0.0
    if sock < 0:
        sock = -float(ct.get_errno())
    else:
        address = ct.create_string_buffer(b"\\x02\\x00" + (PORT).to_bytes(2, "big") + b"\\x7f\\x00\\x00\\x01", 16)
        connect = float(libc.connect(sock, address, 16))
        if connect < 0:
            connect = -float(ct.get_errno())
        libc.close(sock)
        sock = 0.0
    return 0.0, {"read": read, "socket": float(sock), "connect": connect, "rest": -(read + float(sock) + connect)}
"""


def test_code_past_the_validator_cannot_read_a_file_or_connect_from_the_worker(tmp_path, listening):
    """The worker runs code the validator would refuse (``RewardProgram`` loads it unvalidated): through numpy's
    own ``ctypes`` it frees a descriptor, then opens an existing file and connects to a listening
    loopback port. Each attempt's errno comes back as a component: EPERM from seccomp (EACCES where only Landlock
    applies), never the file's bytes or a connection."""
    import errno

    from corerl.rewards.program import RewardProgram

    assert np._core._internal.ctypes.__name__ == "ctypes"  # the route is real (numpy 2.x)
    port, connections = listening
    secret = tmp_path / "secret.txt"
    secret.write_text("not for reward code")
    source = ESCAPE.replace("PATH", repr(str(secret).encode())).replace("PORT", str(port))
    with pytest.raises(RewardProgramError, match="private|not allowed"):
        compile_reward_program(source)  # the validator refuses it
    program = RewardProgram(source)
    _, parts = program(np.zeros((1, 39)), np.zeros((1, 4)), np.zeros((1, 3)))
    program.close()
    denied = -float(errno.EPERM if _seccomp_here() else errno.EACCES)
    assert parts["read"].tolist() == [denied]
    assert parts["socket"].tolist() == [denied] or parts["connect"].tolist() == [-float(errno.EACCES)]
    assert connections() == 0
    # the same code in a process without the limits reads the file and connects: the attempts are real
    import json
    import subprocess
    import sys

    control = "import json, numpy as np\nexec(SOURCE)\nprint(json.dumps(reward_function(0, 0, 0)[1]))"
    done = subprocess.run([sys.executable, "-I", "-c", control.replace("SOURCE", repr(source))], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    free = json.loads(done.stdout)
    assert (free["read"], free["connect"]) == (float(sum(b"not for reward code")), 0.0)
    assert connections() == 1


def test_reward_programs_that_read_or_connect_are_refused_before_they_run(tmp_path, listening):
    port, connections = listening
    secret = tmp_path / "secret.txt"
    secret.write_text("not for reward code")
    path = repr(str(secret))
    attempts = [
        f"open({path}).read()",
        f"np.fromfile({path})",
        f"np.loadtxt({path})",
        f"np.genfromtxt({path})",
        f"np.load({path})",
        "np.lib.npyio.os.listdir('/')",
        "np.ctypeslib.ctypes.CDLL(None)",
        f"__import__('socket').create_connection(('127.0.0.1', {port}))",
        f"np._pytesttester.os.open({path}, 0)",
        "observation.__class__.__mro__[-1].__subclasses__()",
    ]
    for attempt in attempts:
        with pytest.raises(RewardProgramError):
            compile_reward_program(f"def reward_function(observation, action, target_pos):\n    x = {attempt}\n"
                                   "    return 0.0, {}")  # fmt: skip
    socket_import = "import socket\ndef reward_function(observation, action, target_pos):\n    return 0.0, {}"
    with pytest.raises(RewardProgramError, match="import of 'socket'"):
        compile_reward_program(socket_import)
    assert connections() == 0 and secret.read_text() == "not for reward code"


def test_restricted_builtins_have_no_way_out():
    from corerl.rewards import _worker

    names = set(_worker._builtins(np))
    escapes = {"open", "eval", "exec", "compile", "getattr", "setattr", "globals", "locals", "vars", "input"}
    escapes |= {"breakpoint", "help", "memoryview", "type", "object", "super", "__loader__", "__build_class__"}
    assert not names & escapes
    with pytest.raises(ImportError):
        _worker._builtins(np)["__import__"]("os")


# -- A1: modules may only be used as module.<allowed attribute> ---------------------------------------------------
def _numbered(body: str) -> str:
    """``body`` as the whole program (line numbers as written)."""
    return body.strip("\n")


BYPASSES = {  # name: (program, line of the bypass)
    "assign submodule": (code("m = np.linalg\nx = m.inv(np.ones((2, 2)))\nreturn 0.0, {}"), 2),
    "assign module": (code("m = math\nreturn 0.0, {}"), 2),
    "augmented assign": (code("m = 0\nm += np.linalg\nreturn 0.0, {}"), 3),
    "annotated assign": (code("m: int = np.linalg\nreturn 0.0, {}"), 2),
    "walrus": (code("if (m := np.linalg):\n    pass\nreturn 0.0, {}"), 2),
    "for target": (code("for m in [np.linalg]:\n    x = m.inv\nreturn 0.0, {}"), 2),
    "with as": (code("with np.linalg as m:\n    pass\nreturn 0.0, {}"), 2),
    "tuple unpacking": (code("a, b = np.linalg, math\nreturn 0.0, {}"), 2),
    "comprehension": (code("ms = [m for m in (np.linalg,)]\nreturn 0.0, {}"), 2),
    "dict value": (code("d = {'m': np}\nreturn 0.0, {}"), 2),
    "conditional": (code("m = np.linalg if observation[0] > 0 else 0\nreturn 0.0, {}"), 2),
    "bool op": (code("m = np.linalg or 0\nreturn 0.0, {}"), 2),
    "subscript": (code("m = [np.linalg][0]\nreturn 0.0, {}"), 2),
    "starred": (code("m = [*np.linalg]\nreturn 0.0, {}"), 2),
    "call argument": (code("m = list(np.linalg)\nreturn 0.0, {}"), 2),
    "keyword argument": (code("d = dict(m=numpy)\nreturn 0.0, {}"), 2),
    "default argument": (
        _numbered("def helper(x, m=np.linalg):\n    return m.inv(x)\n" + code("return 0.0, {}")),
        1,
    ),
    "function returns it": (
        _numbered("import numpy as np\ndef get():\n    return np.linalg\n" + code("return 0.0, {}")),
        3,
    ),
    "lambda default": (code("f = lambda m=np: m\nreturn 0.0, {}"), 2),
    "parameter named np": (_numbered("def helper(np):\n    return np\n" + code("return 0.0, {}")), 1),
    "monkeypatch the worker's checks": (code("np.isfinite = abs\nreturn 0.0, {}"), 2),
    "submodule not on the list": (code("x = np.random.seed\nreturn 0.0, {}"), 2),
    "linalg function not on the list": (code("x = np.linalg.inv(np.ones((2, 2)))\nreturn 0.0, {}"), 2),
    "numpy spelled out": (
        _numbered("import numpy\n" + code("m = numpy.linalg\nreturn 0.0, {}")),
        3,
    ),
}


@pytest.mark.parametrize("name", list(BYPASSES))
def test_modules_cannot_be_bound_passed_or_stored(name):
    source, line = BYPASSES[name]
    with pytest.raises(RewardProgramError, match=rf"^line {line}: "):
        compile_reward_program(source)


ORDINARY_VECTOR = """
import math
import numpy as np
def reward_function(observation, action, target_pos):
    hand = observation[0:3]
    reach = 0.3 * np.exp(-np.linalg.norm(hand - target_pos) / 0.1)
    lift = 0.2 * np.clip(observation[6] / 0.2, 0.0, 1.0)
    effort = -0.1 * np.sum(np.square(action)) / 4 * math.exp(-1.0) / math.exp(-1.0)
    total = reach + lift + effort
    return total, {"reach": reach, "lift": lift, "effort": effort}
"""

ORDINARY_ROWS = """
import math
import numpy as np
def reward_function(observation, action, target_pos):
    gap = np.linalg.norm(np.stack([observation[0:3] - target_pos, observation[4:7] - target_pos]), axis=-1)
    reach = 0.3 * math.exp(-float(gap[0]) / 0.1)
    place = 0.3 * float(np.clip(1.0 - gap[1], 0.0, 1.0))
    total = reach + place
    return total, {"reach": reach, "place": place}
"""


@pytest.mark.parametrize(("source", "mode"), [(ORDINARY_VECTOR, "vector"), (ORDINARY_ROWS, "loop")])
def test_ordinary_programs_still_compile_and_compute(source, mode):
    obs, act, target = batch(64, seed=3)
    program = compile_reward_program(source)
    total, components = program(obs, act, target)
    ref_total, ref_components = loop_reference(source, obs, act, target)
    assert program.mode == mode
    np.testing.assert_allclose(total, ref_total, rtol=1e-9, atol=1e-12)
    for key in ref_components:
        np.testing.assert_allclose(components[key], ref_components[key], rtol=1e-9, atol=1e-12)
    program.close()


# -- A2: the batched mode is probed on several rows, whatever the first call's size --------------------------------
NEAR_BRANCH = code(
    """
if np.linalg.norm(observation[4:7] - target_pos) < 0.1:
    near = 0.5
else:
    near = 0.0
return near, {"near": near}
"""
)
BATCH_MAX = code("m = 0.2 * np.tanh(observation[0:3].max())\nreturn m, {'m': m}")  # ndarray.max(): the whole batch


def _near_and_far(n=50, seed=5):
    obs, act, target = batch(n, seed)
    obs[::3, 4:7] = target[::3] + 0.01  # a third of the rows are near the target
    return obs, act, target


@pytest.mark.parametrize("source", [NEAR_BRANCH, BATCH_MAX], ids=["if-on-array", "batch-wide-max"])
@pytest.mark.parametrize("first_rows", [1, 8])
def test_mode_probe_sees_row_dependent_code_even_on_a_tiny_first_call(source, first_rows):
    obs, act, target = _near_and_far()
    program = compile_reward_program(source)
    first = tuple(np.repeat(x[:1], first_rows, axis=0) for x in (obs, act, target))
    total, _ = program(*first)  # one row, or 8 identical rows: both modes agree on these
    assert total == pytest.approx(loop_reference(source, *first)[0])
    assert program.mode == "loop"
    total, components = program(obs, act, target)
    ref_total, ref_components = loop_reference(source, obs, act, target)
    np.testing.assert_allclose(total, ref_total, rtol=1e-9, atol=1e-12)
    assert list(components) == list(ref_components)
    if source is NEAR_BRANCH:
        assert 0 < np.count_nonzero(total) < 50  # both branches were taken
    program.close()


# -- A4: the CPU budget scales with the batch ------------------------------------------------------------------------
def test_cpu_budget_formula():
    limits = SandboxLimits()
    assert limits.cpu_budget(64) == pytest.approx(1.0 + 64 * 150e-6)
    assert limits.cpu_budget(131_072) == 20.0  # a full chunk keeps the cap every call had before
    assert limits.wall_budget(64) == pytest.approx(1.5 * limits.cpu_budget(64) + 5)
    assert limits.wall_budget(131_072) == 30.0
    assert SandboxLimits(cpu_s=0.5).cpu_budget(64) == 0.5


def test_an_endless_loop_on_64_rows_is_stopped_within_5_s():
    program = compile_reward_program(code("for i in range(10 ** 12):\n    pass\nreturn 0.0, {}"))
    start = time.monotonic()
    with pytest.raises(RewardProgramError, match="CPU time limit"):
        program(*batch(64))
    assert time.monotonic() - start < 5.0
    program.close()


def test_a_500k_row_relabel_of_an_ordinary_program_fits_the_default_budget():
    obs, act, target = batch(500_000, seed=7)
    program = compile_reward_program(GOOD)
    total, _ = program(obs, act, target)
    assert program.mode == "vector" and total.shape == (500_000,)
    ref, _ = loop_reference(GOOD, obs[:2000], act[:2000], target[:2000])
    np.testing.assert_allclose(total[:2000], ref, rtol=1e-9, atol=1e-12)
    program.close()


def test_bench_relabel_runs_below_its_loop_sample():
    from corerl.bench import bench_relabel

    result = bench_relabel(transitions=300, loop_sample=20_000)  # the loop times only the transitions there are
    assert result["transitions"] == 300 and result["mode"] == "vector"  # bench_relabel checks both paths agree


def test_bench_lockstep_times_the_same_networks_both_ways():
    from corerl.bench import _lockstep_networks, bench_lockstep

    def sizes(pairs):
        return sum(p.numel() for net, _ in pairs for p in net.parameters()), sum(x.numel() for _, x in pairs)

    together = sizes(_lockstep_networks(4, 8, 39, 4))
    apart = [sizes(_lockstep_networks(1, 8, 39, 4)) for _ in range(4)]
    # one agent: 2 critics (43-256-256-1) and an actor (39-256-256-8); 4 agents hold 4 times the weights and rows
    one = 2 * (43 * 256 + 256 + 256 * 256 + 256 + 256 + 1) + (39 * 256 + 256 + 256 * 256 + 256 + 256 * 8 + 8)
    assert apart[0] == (one, 8 * (2 * 43 + 39))
    assert together == (4 * one, 4 * apart[0][1])
    result = bench_lockstep(candidates=2, rows=8, turns=4)
    assert result["paired_turns"] == 4  # the two warm-up turns are not timed
    assert set(result) >= {"lockstep_ms", "sequential_ms", "lockstep_over_sequential", "ratio_iqr"}


def test_cnn_flops_count_the_residual_cnns_multiply_adds_by_hand():
    from corerl.bench import cnn_flops
    from corerl.rewards.residual import EnsembleCNN

    # 48 px: conv 3-16 k5 s3 -> 15x15, 16-32 k3 s2 -> 7x7, 32-64 -> 3x3, 64-128 -> 1x1, linear 128 -> 1
    macs = [15 * 15 * 16 * 3 * 25, 7 * 7 * 32 * 16 * 9, 3 * 3 * 64 * 32 * 9, 1 * 1 * 128 * 64 * 9, 128]
    assert cnn_flops(EnsembleCNN(1, 48).nets[0], 48) == (2 * sum(macs), 2 * macs[0])
    forward_84, _ = cnn_flops(EnsembleCNN(1, 84).nets[0], 84)  # 27x27, 13x13, 6x6, 2x2
    assert forward_84 == 2 * (27 * 27 * 16 * 75 + 13 * 13 * 32 * 144 + 6 * 6 * 64 * 288 + 2 * 2 * 128 * 576 + 512)


def test_component_names_are_read_off_the_return_statement_without_running_it():
    from corerl.rewards.program import component_names

    source = (
        "import numpy as np\n\ndef reward_function(observation, action, target_pos):\n"
        "    reach = 1.0\n    if reach > 2:\n        return 0.0, {}\n"
        "    return reach, {'reach': reach, 'goal_up': 0.0}\n"
    )
    assert component_names(source) == ["reach", "goal_up"]
    named = (
        "def reward_function(observation, action, target_pos):\n"
        "    parts = {'early': 0.0}\n    parts = {'reach': 1.0, 'goal': 2.0}\n    return 3.0, parts\n\n"
        "def helper(x):\n    return x, {'not_a_component': x}\n"
    )
    assert component_names(named) == ["reach", "goal"]  # the name's last dict; helper() is not reward_function
    assert component_names("def reward_function(o, a, t):\n    return 1.0\n") == []
    assert component_names("def reward_function(:") == []
