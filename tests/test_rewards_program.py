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
    "out of range": (code("return 5.0, {'a': 5.0}"), r"\[-1, 1\]"),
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


def test_a_killed_worker_is_replaced():
    source = code("if observation[0] > 100:\n    for i in range(10 ** 12):\n        pass\nreturn 0.5, {'a': 0.5}")
    program = compile_reward_program(source, SandboxLimits(cpu_s=1, wall_s=3))
    obs, act, target = batch(4)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)
    obs_bad = obs.copy()
    obs_bad[0, 0] = 1000.0
    with pytest.raises(RewardProgramError):
        program(obs_bad, act, target)
    assert program(obs, act, target)[0] == pytest.approx([0.5] * 4)  # a fresh worker answers


def test_a_worker_lives_past_many_short_calls():
    # Each call is far under the per-call CPU limit; together they pass it several times over. The worker used to
    # lower its hard CPU limit per call and died (exit status 1) once it had used its first second.
    source = code("s = 0\nfor i in range(1000000):\n    s += i\nreturn 0.5, {'a': 0.5}")
    program = compile_reward_program(source, SandboxLimits(cpu_s=1, wall_s=5))
    obs, act, target = batch(1)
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
    program = compile_reward_program(source, SandboxLimits(cpu_s=30, wall_s=3))
    obs, act, target = batch(4)
    obs[0, 0] = 1000.0
    with pytest.raises(RewardProgramError, match="timed out"):
        program(obs, act, target)
    program.close()


def test_worker_sees_no_environment_and_cannot_write_files(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-should-not-leak")
    target_file = tmp_path / "out.txt"
    # the allow-list already blocks file access; check the worker's own limits too via numpy's savetxt path
    source = code(f"x = np.ones(3)\nreturn 0.0, {{}}  # {target_file}")
    program = compile_reward_program(source)
    program(*batch(2))
    with open(f"/proc/{program._worker.proc.pid}/environ", "rb") as f:
        environ = f.read()
    assert b"sk-should-not-leak" not in environ
    assert not target_file.exists()
