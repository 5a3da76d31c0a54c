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
    obs, act, target = batch(2500)
    total, _ = program(obs, act, target)
    ref, _ = loop_reference(GOOD, obs, act, target)
    np.testing.assert_allclose(total, ref, rtol=1e-9)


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


def test_at_least_thirty_hostile_or_broken_programs():
    assert len(HOSTILE) + len(RUNTIME) >= 30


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
    program.close()


# -- A3: the worker's own limits, applied to a process of the test's, which then tries to reach the file system --
LIMITED_CHILD = """
import importlib.util, json, os, socket, sys
spec = importlib.util.spec_from_file_location("reward_worker", sys.argv[1])
worker = importlib.util.module_from_spec(spec)
spec.loader.exec_module(worker)
applied = worker.apply_limits(1024)
new, existing = sys.argv[2], sys.argv[3]
attempts = {
    "create": lambda: os.open(new, os.O_CREAT | os.O_WRONLY, 0o644),
    "open_w": lambda: open(existing, "w"),
    "truncate_fd": lambda: os.open(existing, os.O_WRONLY | os.O_TRUNC),
    "append": lambda: open(existing, "a").write("x"),
    "socket": lambda: socket.socket(),
    "truncate_path": lambda: os.truncate(existing, 0),
    "mkdir": lambda: os.mkdir(new + ".d"),
}
out = {"applied": applied}
for name, attempt in attempts.items():
    try:
        attempt()
        out[name] = "ok"
    except OSError as err:
        out[name] = err.errno
print(json.dumps(out), flush=True)
"""


def _run_limited_child(tmp_path):
    import json
    import subprocess
    import sys

    from corerl.rewards import _worker

    new, existing = tmp_path / "created.txt", tmp_path / "existing.txt"
    existing.write_text("keep me")
    done = subprocess.run(
        [sys.executable, "-I", "-c", LIMITED_CHILD, _worker.__file__, str(new), str(existing)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), new, existing


def test_worker_limits_stop_creating_and_truncating_files(tmp_path):
    import errno

    out, new, existing = _run_limited_child(tmp_path)
    for name in ("create", "open_w", "truncate_fd", "append", "socket"):
        assert out[name] == errno.EMFILE, (name, out)  # no descriptor is left to open
    assert not new.exists()
    assert existing.read_text() == "keep me"


def test_landlock_also_stops_path_writes_where_the_kernel_has_it(tmp_path):
    import errno

    out, new, existing = _run_limited_child(tmp_path)
    if not out["applied"]["landlock"]:
        pytest.skip("this kernel has no Landlock")
    assert out["truncate_path"] == errno.EACCES and out["mkdir"] == errno.EACCES, out
    assert existing.read_text() == "keep me" and not (tmp_path / "created.txt.d").exists()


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
    assert result["transitions"] == 300 and result["mode"] == "vector" and result["speedup"] > 0
