"""Do two corerl source trees train `env-dense` identically? The check behind reusing the depth sweep's `env-dense`
trials (code c4501a8) as the ablation sweep's (code 1645942; first 414169d): both trees train the same short run
in fresh processes, then every logged metric but the clocks and every value of the final checkpoint (networks, optimiser
state, replay buffer, random-generator and simulator states, counters; not its clocks, provenance or config, which
the sweep compares itself) are compared for equality, bit for bit.

    python docs/evidence/env-dense-identical.py SRC_A SRC_B [--task T] [--steps N] [--hidden-layers L]

SRC_A, SRC_B: the `src` folders of two checkouts (e.g. `git worktree add /tmp/a c4501a8`, then /tmp/a/src).
Prints one line per difference and exits 1 if there is any, 0 if the runs are identical.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CLOCKS = {"steps_per_s", "wall_s"}
NOT_COMPARED = {"wall_s", "timing", "provenance", "config"}  # top-level checkpoint keys: clocks and records


def imported_from(src: str) -> Path:
    """The corerl package a process with ``PYTHONPATH=src`` imports (it must be ``src``'s)."""
    code = "import corerl; print(corerl.__file__)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": src}, capture_output=True)
    return Path(out.stdout.decode().strip()).resolve()


def train(src: str, out: Path, args) -> None:
    command = [
        sys.executable, "-m", "corerl", "train", "--task", args.task, "--method", "env-dense", "--seed", "0",
        "--steps", str(args.steps), "--sac.hidden-layers", str(args.hidden_layers),
        "--eval-every", str(args.steps // 2), "--eval-episodes", "2", "--torch-threads", "1",
        "--no-progress-bar", "--checkpoint-every", str(args.steps), "--out", str(out),
    ]  # fmt: skip
    subprocess.run(command, env={**os.environ, "PYTHONPATH": src}, check=True, stdout=subprocess.DEVNULL)


def metrics(run: Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in row.items() if k not in CLOCKS} for row in csv.DictReader(f)]


def leaves(obj, prefix: str = "") -> dict:
    """Every leaf of a checkpoint (tensors, arrays, numbers, strings) by its path."""
    if isinstance(obj, dict):
        return {k: v for key, value in obj.items() for k, v in leaves(value, f"{prefix}{key}.").items()}
    if isinstance(obj, list | tuple):
        return {k: v for i, value in enumerate(obj) for k, v in leaves(value, f"{prefix}{i}.").items()}
    return {prefix: obj}


def same(x, y) -> bool:
    import numpy as np
    import torch

    if type(x) is not type(y):
        return False
    if isinstance(x, torch.Tensor | np.ndarray):
        return x.shape == y.shape and x.dtype == y.dtype and np.array_equal(np.asarray(x), np.asarray(y))
    return x == y


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("src_a")
    parser.add_argument("src_b")
    parser.add_argument("--task", default="metaworld/drawer-open")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--hidden-layers", type=int, default=2)
    args = parser.parse_args()
    import torch

    for src in (args.src_a, args.src_b):
        if not imported_from(src).is_relative_to(Path(src).resolve()):
            print(f"PYTHONPATH={src} imports corerl from {imported_from(src)}, not from {src}")
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        runs = [Path(tmp) / "a", Path(tmp) / "b"]
        for src, run in zip((args.src_a, args.src_b), runs, strict=True):
            train(src, run, args)
        differences = []
        if metrics(runs[0]) != metrics(runs[1]):
            differences.append("metrics.csv differs")
        a, b = (
            leaves({k: v for k, v in torch.load(r / "checkpoints" / "latest.pt", weights_only=False).items()
                    if k not in NOT_COMPARED})
            for r in runs
        )  # fmt: skip
        differences += [f"only in one checkpoint: {k}" for k in sorted(set(a) ^ set(b))]
        differences += [f"differs: {k}" for k in sorted(set(a) & set(b)) if not same(a[k], b[k])]
        for line in differences:
            print(line)
        print(f"{len(metrics(runs[0]))} metric rows, {len(a)} checkpoint values: "
              + ("identical" if not differences else f"{len(differences)} differences"))  # fmt: skip
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
