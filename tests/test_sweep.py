"""``corerl sweep``: the grid, local Ray, resume after kill -9, failed trials; ``corerl report`` on a sweep."""

import contextlib
import csv
import json
import os
import shlex
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from corerl.cli import main
from corerl.config import to_json
from corerl.errors import ConfigError
from corerl.sweep import Grid, Resources, parse_set, plan_sweep, trials

pytestmark = pytest.mark.xdist_group("sweep")  # one worker runs this module, its module fixture once

TASKS = "metaworld/drawer-open,metaworld/button-press"
GRID = ["--tasks", TASKS, "--methods", "rrm", "--seeds", "0,1", "--preset", "smoke"]
NAMES = [
    f"metaworld-{task}_rrm_s{seed}" for seed in (0, 1) for task in ("drawer-open", "button-press")
]  # seed-major order
WALL = {"steps_per_s", "wall_s"}
SUBGRID = [*GRID[:4], "--seeds", "0", *GRID[6:]]  # seed 0 of GRID: its trials are the reference's first two
SUBNAMES = NAMES[:2]


def _metrics(folder: Path) -> list[dict]:
    with (folder / "metrics.csv").open(newline="") as f:
        return [{k: v for k, v in row.items() if k not in WALL} for row in csv.DictReader(f)]


def _labels(folder: Path) -> list[tuple]:
    with sqlite3.connect(folder / "preferences.sqlite") as db:
        return db.execute("SELECT query_id, y, step FROM labels ORDER BY rowid").fetchall()


def test_the_grid_is_seed_major_typed_and_named_by_its_coordinates():
    overrides = parse_set(["rrm.kl-weight=0,5", "steps=700", "video=false"])
    assert overrides == {"rrm.kl_weight": (0.0, 5.0), "steps": (700,), "video": (False,)}
    grid = Grid(("metaworld/drawer-open", "metaworld/soccer"), ("core",), (0, 1), "smoke", overrides)
    plan = trials(grid)
    assert len(plan) == 2 * 2 * 2
    assert [t.name for t in plan[:4]] == [
        "metaworld-drawer-open_core_rrm.kl_weight=0_s0",
        "metaworld-drawer-open_core_rrm.kl_weight=5_s0",
        "metaworld-soccer_core_rrm.kl_weight=0_s0",
        "metaworld-soccer_core_rrm.kl_weight=5_s0",
    ]
    assert [t.config.seed for t in plan] == [0] * 4 + [1] * 4
    assert {t.config.rrm.kl_weight for t in plan} == {0.0, 5.0}
    assert all(t.config.steps == 700 and t.config.video is False for t in plan)


@pytest.mark.parametrize(
    "items, message",
    [
        (["rrm.nope=1"], "no setting 'nope' in rrm"),
        (["rrm=1"], "is a section"),
        (["sac.lr=fast"], "'fast' is not a number"),
        (["steps"], "FIELD=VALUE"),
        (["task=metaworld/soccer"], "--tasks"),
    ],
)
def test_a_bad_set_is_one_line(items, message):
    with pytest.raises(ConfigError, match=message):
        parse_set(items)


def test_a_bad_value_names_its_trial_before_any_work(tmp_path, capsys):
    argv = ["sweep", *GRID, "--set", "rrm.segment=900", "--out", str(tmp_path / "s"), "--engine", "local"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "trial metaworld-drawer-open_rrm_s0" in err and "--rrm.segment" in err
    assert not (tmp_path / "s").exists()


def test_without_ray_the_sweep_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    assert main(["sweep", *GRID, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'corerl[sweep]'" in err and "--engine local" in err


def _ray_sweep(out: Path, *flags: str, grid: list[str] = GRID) -> subprocess.CompletedProcess:
    """``corerl sweep`` of ``grid`` under local Ray, in a child process: Ray's driver (its threads, signal and exit
    handlers) never lives in the test worker."""
    command = [sys.executable, "-m", "corerl", "sweep", *grid, "--out", str(out), *flags]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory):
    """The smoke sweep under local Ray, uninterrupted: 2 tasks x rrm x 2 seeds."""
    out = tmp_path_factory.mktemp("sweep") / "ref"
    _ray_sweep(out, "--status-every", "5")
    return out


def test_ray_leaves_the_drivers_sigterm_handler_as_it_found_it():
    script = (
        "import signal\n"
        "from corerl.sweep.engines import RayEngine\n"
        "def mine(signum, frame): pass\n"
        "signal.signal(signal.SIGTERM, mine)\n"
        "engine = RayEngine(None, 1.0, 0.0, 1)\n"
        "replaced = signal.getsignal(signal.SIGTERM) is not mine\n"
        "engine.shutdown()\n"
        "print(replaced, signal.getsignal(signal.SIGTERM) is mine)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.stdout.split() == ["True", "True"], done.stderr[-3000:]  # ray.init replaced it; shutdown restored it


def test_a_smoke_sweep_under_local_ray_finishes_and_a_rerun_does_no_work(reference_sweep):
    manifest = json.loads((reference_sweep / "sweep.json").read_text())
    assert [t["name"] for t in manifest["trials"]] == NAMES
    assert manifest["invocations"][0]["engine"]["engine"] == "ray" and manifest["invocations"][0]["corerl_version"]
    machine = manifest["invocations"][0]["machine"]
    assert isinstance(machine["amx"], bool) and machine["cpus"] == os.cpu_count()
    for name in NAMES:
        config = json.loads((reference_sweep / name / "config.json").read_text())
        assert config["torch_threads"] == 1 and config["progress_bar"] is False
        assert json.loads((reference_sweep / name / "summary.json").read_text())["steps"] == 1000
    stamps = {n: (reference_sweep / n / "summary.json").stat().st_mtime_ns for n in NAMES}
    started = time.perf_counter()
    rerun = _ray_sweep(reference_sweep)
    assert time.perf_counter() - started < 20  # no Ray started, no trial run
    assert "nothing to run" in rerun.stderr
    assert json.loads(rerun.stdout.strip().splitlines()[-1]) == {
        "done": 4,
        "failed": 0,
        "ran": 0,
        "trials": 4,
    }
    assert stamps == {n: (reference_sweep / n / "summary.json").stat().st_mtime_ns for n in NAMES}


def test_kill_9_mid_sweep_then_the_same_command_loses_no_label_and_no_step(reference_sweep, tmp_path):
    out = tmp_path / "killed"  # one trial at a time: the first finishes while the second is still mid-run
    flags = ["--out", str(out), "--status-every", "2", "--max-concurrent", "1"]
    command = [sys.executable, "-m", "corerl", "sweep", *SUBGRID, *flags]
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    try:
        while time.time() < deadline:  # one trial finished, another past its mid-run checkpoint (step 500)
            done = [n for n in SUBNAMES if (out / n / "summary.json").exists()]
            mid = [n for n in SUBNAMES if n not in done and _last_evaluated_step(out / n) == 500]  # not at step 1000
            if done and mid:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the sweep reached no mid-run state in time")
    finally:
        # Ray's workers live in the raylet's process group and outlive the driver for a moment: kill the processes
        # holding a trial's lock first, so that the trial caught mid-run cannot finish after the check. The driver is
        # frozen meanwhile, so that it cannot record the workers' deaths as failed trials: it dies as kill -9 leaves it
        os.kill(proc.pid, signal.SIGSTOP)
        _kill_lock_holders(out)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    killed_in = mid[0]
    assert not (out / killed_in / "summary.json").exists()
    finished_first = {n: (out / n / "summary.json").stat().st_mtime_ns for n in done}
    _ray_sweep(out, "--status-every", "5", grid=SUBGRID)
    for name in SUBNAMES:
        assert _metrics(out / name) == _metrics(reference_sweep / name), name
        assert _labels(out / name) == _labels(reference_sweep / name), name
        assert len(_labels(out / name)) == 12
    assert finished_first == {n: (out / n / "summary.json").stat().st_mtime_ns for n in done}  # not redone
    assert len(json.loads((out / "sweep.json").read_text())["invocations"]) == 2


def test_sigterm_stops_the_sweep_failing_no_trial_and_the_same_command_resumes_exactly(reference_sweep, tmp_path):
    out = tmp_path / "stopped"
    command = [sys.executable, "-m", "corerl", "sweep", *SUBGRID, "--out", str(out), "--status-every", "2"]
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240
    try:
        while time.time() < deadline:  # a trial past its mid-run checkpoint (step 500), not finished
            mid = [
                n
                for n in SUBNAMES
                if not (out / n / "summary.json").exists() and (out / n / "metrics.csv").exists() and _metrics(out / n)
            ]
            if mid:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the sweep reached no mid-run state in time")
        proc.send_signal(signal.SIGTERM)  # the driver only, as a scheduler or `kill` would
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130
    assert "interrupted; rerun the same command" in err.decode()
    assert not list(out.glob("*/failed.json"))
    # ray.cancel raises KeyboardInterrupt in the trial, which then logs "interrupted"; on a loaded machine that does
    # not always arrive within the grace (seen twice under CI load, cause not found), and Ray's shutdown ends the
    # worker instead. Either way the trial is not failed and resumes exactly from its checkpoint, as checked below.
    log = (out / mid[0] / "trial.log").read_text()
    assert "failed" not in log.lower() and "Traceback" not in log
    _ray_sweep(out, "--status-every", "5", grid=SUBGRID)
    for name in SUBNAMES:
        assert _metrics(out / name) == _metrics(reference_sweep / name), name
        assert _labels(out / name) == _labels(reference_sweep / name), name


def _last_evaluated_step(folder: Path) -> int | None:
    """The step of the trial's last metrics row; None before its first. The row at the last step (1000) comes just
    before summary.json, so a trial whose last row is 1000 is finishing, not mid-run."""
    if not (folder / "metrics.csv").exists():
        return None
    rows = _metrics(folder)
    return int(rows[-1]["step"]) if rows else None


def _kill_lock_holders(out: Path) -> None:
    pids = [int(pid) for pid in os.listdir("/proc") if pid.isdigit()]
    for lock in out.glob("*/.lock"):
        while (pid := _holder_of(lock, pids)) is not None:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            pids.remove(pid)


def _holder_of(lock: Path, pids: list[int]) -> int | None:
    for pid in pids:
        with contextlib.suppress(OSError):
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") == str(lock) for fd in os.listdir(f"/proc/{pid}/fd")):
                return pid
    return None


def test_local_engine_a_killed_worker_fails_its_trial_alone_and_sigterm_stops_the_rest(tmp_path):
    out = tmp_path / "s"
    argv = ["sweep", "--tasks", "metaworld/drawer-open", "--methods", "env-dense", "--seeds", "0,1", "--preset"]
    argv += ["smoke", "--steps", "2000", "--out", str(out), "--engine", "local", "--max-concurrent", "2"]
    command = [sys.executable, "-m", "corerl", *argv, "--status-every", "1"]
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first, second = (out / f"metaworld-drawer-open_env-dense_s{seed}" for seed in (0, 1))
    try:
        deadline = time.time() + 240
        victim = None
        while victim is None and time.time() < deadline:  # the process that holds the second trial's lock
            children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout
            victim = _holder_of(second / ".lock", [int(p) for p in children.split()])
            time.sleep(0.2)
        assert victim, "the second trial never started"
        os.kill(victim, signal.SIGKILL)
        while not (second / "failed.json").exists() and time.time() < deadline:
            time.sleep(0.2)
        while not (first / "metrics.csv").exists() or not _metrics(first):  # past its first checkpoint
            assert time.time() < deadline, "the first trial reached no checkpoint in time"
            time.sleep(0.2)
        assert proc.poll() is None  # the sweep goes on after a worker died
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err.decode()
    assert "worker process died (exit code -9)" in json.loads((second / "failed.json").read_text())["error"]
    assert not (first / "failed.json").exists() and not (first / "summary.json").exists()
    assert "interrupted (TrialInterrupted)" in (first / "trial.log").read_text()
    assert main([*argv, "--retry-failed"]) == 0  # nothing holds a lock: both continue and finish
    for folder in (first, second):
        assert json.loads((folder / "summary.json").read_text())["steps"] == 2000


def test_a_failing_trial_is_recorded_while_the_others_finish(tmp_path, capsys):
    grid = Grid(("metaworld/drawer-open",), ("env-dense",), (0, 1), "smoke", {"steps": (600,)})
    out = tmp_path / "s"
    broken = plan_sweep(grid, out, Resources("local"))[1]
    folder = out / broken.name
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.json").write_text(to_json(broken.config))
    (folder / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    argv = ["sweep", "--tasks", "metaworld/drawer-open", "--methods", "env-dense", "--seeds", "0,1"]
    argv += ["--preset", "smoke", "--steps", "600", "--out", str(out), "--engine", "local"]
    kept = ["--archive", str(tmp_path / "kept")]
    assert main([*argv, *kept]) == 1
    assert json.loads(capsys.readouterr().out.strip())["failed"] == 1
    assert "CheckpointError" in json.loads((folder / "failed.json").read_text())["error"]
    assert (out / "metaworld-drawer-open_env-dense_s0" / "summary.json").exists()
    assert (tmp_path / "kept" / broken.name / "failed.json").exists()  # archived as corerl archive keeps it
    assert (tmp_path / "kept" / "metaworld-drawer-open_env-dense_s0" / "summary.json").exists()
    assert main(argv) == 1  # a failed trial stays failed until --retry-failed
    (folder / "checkpoints" / "latest.pt").unlink()
    assert main([*argv, "--retry-failed"]) == 0
    assert json.loads((folder / "summary.json").read_text())["steps"] == 600
    assert not (folder / "failed.json").exists()
    commands = ["corerl " + shlex.join(a) for a in ([*argv, *kept], argv, [*argv, "--retry-failed"])]
    invocations = json.loads((out / "sweep.json").read_text())["invocations"]
    assert [i["command"] for i in invocations] == commands  # each with its provenance record
    first = json.loads((out / "metaworld-drawer-open_env-dense_s0" / "summary.json").read_text())["provenance"]
    retried = json.loads((folder / "summary.json").read_text())["provenance"]
    assert (first["command"], retried["command"]) == (commands[0], commands[2])  # the trial's sweep command
    assert all(i[k] == first[k] for i in invocations for k in ("corerl_version", "git_commit", "versions", "machine"))


def test_each_trial_is_archived_as_it_finishes_and_a_rerun_archives_what_is_missing(tmp_path, capsys):
    out, kept = tmp_path / "s", tmp_path / "kept"
    argv = ["sweep", "--tasks", "metaworld/drawer-open", "--methods", "env-dense", "--seeds", "0"]
    argv += ["--preset", "smoke", "--steps", "600", "--out", str(out), "--engine", "local"]
    assert main([*argv, "--archive", str(out / "inside")]) == 2  # refused before any work
    assert "must not lie inside one another" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--archive-videos"]) == 2
    assert "--archive-videos needs --archive DIR" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--archive", str(kept)]) == 0
    name = "metaworld-drawer-open_env-dense_s0"
    assert "archived in" in capsys.readouterr().err
    summary = json.loads((kept / name / "summary.json").read_text())
    assert summary == json.loads((out / name / "summary.json").read_text())
    assert (out / name / "checkpoints").is_dir() and not (kept / name / "checkpoints").exists()
    log = (kept / name / "trial.log").read_text().splitlines()  # the copy holds the log's last line, written first
    success = f"{summary['final_eval_success']:.0%}"
    assert log[0].endswith("] start") and log[-1].endswith(f"] done: final evaluation success {success}, "
                                                           f"{summary['wall_hours']:.2f} h in all")  # fmt: skip
    assert (
        json.loads((kept / "sweep.json").read_text())["trials"]
        == json.loads((out / "sweep.json").read_text())["trials"]
    )
    shutil.rmtree(kept / name)
    assert main([*argv, "--archive", str(kept)]) == 0  # nothing to run, the missing copy made again
    assert (kept / name / "summary.json").exists()


def test_a_trial_run_by_another_process_is_left_alone_and_not_failed(tmp_path, capsys):
    import fcntl

    argv = ["sweep", "--tasks", "metaworld/drawer-open", "--methods", "env-dense", "--seeds", "0"]
    argv += ["--preset", "smoke", "--steps", "600", "--out", str(tmp_path), "--engine", "local"]
    folder = tmp_path / "metaworld-drawer-open_env-dense_s0"
    folder.mkdir()
    with (folder / ".lock").open("w") as lock:  # as a second sweep on the same folder, or a leftover worker, holds it
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(argv) == 1  # not every trial is done
    captured = capsys.readouterr()
    assert json.loads(captured.out.strip()) == {"done": 0, "failed": 0, "ran": 1, "trials": 1}
    assert "is being run by another process (not recorded as failed)" in captured.err
    assert not (folder / "failed.json").exists() and not (folder / "config.json").exists()


def test_a_rerun_with_other_settings_is_refused(reference_sweep, capsys):
    assert main(["sweep", *GRID, "--steps", "1200", "--out", str(reference_sweep), "--engine", "local"]) == 2
    assert "holds a run with other settings (--steps differ)" in capsys.readouterr().err


def test_a_setting_added_since_a_trial_started_takes_its_default(tmp_path):
    grid = Grid(("metaworld/drawer-open",), ("env-dense",), (0,), "smoke")
    (trial,) = plan_sweep(grid, tmp_path, Resources("local"))
    stored = json.loads(to_json(trial.config))
    del stored["scene"]["disturbance"], stored["sac"]["update"]  # a run folder written before these settings existed
    del stored["teacher"]["image_noise_scale"], stored["teacher"]["image_threshold_scale"]
    (tmp_path / trial.name).mkdir()
    (tmp_path / trial.name / "config.json").write_text(json.dumps(stored))
    plan_sweep(grid, tmp_path, Resources("local"))  # the same sweep: accepted
    from corerl.trainer import load_run_config

    config = load_run_config(tmp_path / trial.name)  # what a resumed trial runs with
    assert config.scene.disturbance is False and config.sac.update == "autograd"  # the only update path back then
    assert trial.config.sac.update == "fused"
    assert config.teacher.image_noise_scale == 1.0 and trial.config.teacher.image_noise_scale == 2.0  # the 0.1 level
    # a setting of a section the method never reads (env-dense: no teacher) does not stop the trial continuing ...
    stored["teacher"]["noise_scale"] = 3.0
    (tmp_path / trial.name / "config.json").write_text(json.dumps(stored))
    plan_sweep(grid, tmp_path, Resources("local"))
    # ... one that it reads does
    core = Grid(("metaworld/drawer-open",), ("core",), (0,), "smoke")
    (trial,) = plan_sweep(core, tmp_path / "core", Resources("local"))
    stored = json.loads(to_json(trial.config))
    stored["teacher"]["noise_scale"] = 3.0
    (tmp_path / "core" / trial.name).mkdir(parents=True)
    (tmp_path / "core" / trial.name / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match="--teacher.noise-scale differ"):
        plan_sweep(core, tmp_path / "core", Resources("local"))


def test_report_of_a_sweep_gives_n_2_per_cell_with_a_ci(reference_sweep, tmp_path, capsys):
    assert main(["report", str(reference_sweep), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| RRM |")]
    assert rows and rows[0].count("(n=2)") == 2 and "IQM" in rows[0] and "[" in rows[0]
    for task in ("drawer-open", "button-press"):  # each cell: mean ± population std of the trials' summaries
        finals = [
            100
            * json.loads((reference_sweep / f"metaworld-{task}_rrm_s{seed}" / "summary.json").read_text())[
                "final_eval_success"
            ]
            for seed in (0, 1)
        ]
        assert f"| {sum(finals) / 2:.1f} ± {abs(finals[0] - finals[1]) / 2:.1f} (n=2); IQM " in rows[0]
    assert "| RRM | 4 | 12 |" in out  # Table 3: 4 runs, 12 labels each
    with (tmp_path / "r" / "report.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert sorted((r["task"], r["n"], r["seeds"]) for r in table) == [
        ("metaworld/button-press", "2", "0 1"),
        ("metaworld/drawer-open", "2", "0 1"),
    ]
    assert (tmp_path / "r" / "report.png").stat().st_size > 10_000
    assert (tmp_path / "r" / "report.md").read_text().startswith("# corerl report")


def test_an_archive_reports_the_same_holds_every_label_and_the_sweep_rerun_on_it_does_no_work(
    reference_sweep, tmp_path, capsys
):
    archived = tmp_path / "archive"
    assert main(["archive", str(reference_sweep), "--out", str(archived), "--labels"]) == 0
    assert capsys.readouterr().out.startswith("archived 4 finished runs")
    kept = [p.relative_to(archived).parts for p in archived.rglob("*") if p.is_file()]
    assert not [parts for parts in kept if {"checkpoints", "tb", ".lock"} & set(parts)]
    assert sum(p.stat().st_size for p in archived.rglob("*")) < sum(
        p.stat().st_size for p in reference_sweep.rglob("*")
    )
    for name in NAMES:
        assert _labels(archived / name) == _labels(reference_sweep / name) != []
        assert _metrics(archived / name) == _metrics(reference_sweep / name)
    for source, out in ((reference_sweep, "from-sweep"), (archived, "from-archive")):
        assert main(["report", str(source), "--out", str(tmp_path / out)]) == 0
    csvs = [(tmp_path / out / "report.csv").read_text() for out in ("from-sweep", "from-archive")]
    assert csvs[0] == csvs[1] and "drawer-open" in csvs[0]
    capsys.readouterr()
    assert main(["sweep", *GRID, "--out", str(archived), "--engine", "local"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["ran"] == 0


def test_an_archive_keeps_failed_trials_as_failed_leaves_out_unfinished_ones_and_videos_on_request(tmp_path, capsys):
    runs = tmp_path / "runs"
    _fake_run(runs / "done", 0, 1.0)
    for name, data in (("videos/final.mp4", b"v"), ("eval/t/eval.json", b"{}"), ("eval/t/video.mp4", b"v")):
        (runs / "done" / name).parent.mkdir(parents=True, exist_ok=True)
        (runs / "done" / name).write_bytes(data)
    (runs / "done" / "checkpoints").mkdir()
    (runs / "done" / "checkpoints" / "latest.pt").write_bytes(b"x" * 100)
    (runs / "done" / "formal" / "fc" / "1_ab").mkdir(parents=True)  # an F_c training: part of its run
    (runs / "done" / "formal" / "fc" / "1_ab" / "config.json").write_text("{}")
    (runs / "done" / "formal" / "fc" / "1_ab" / "summary.json").write_text("{}")
    with sqlite3.connect(runs / "done" / "preferences.sqlite") as db:
        db.execute("CREATE TABLE labels (seq INTEGER)")
    _fake_run(runs / "broken", 1, 0.0)
    (runs / "broken" / "summary.json").unlink()
    (runs / "broken" / "failed.json").write_text('{"error": "ValueError: x"}')
    (runs / "broken" / "checkpoints").mkdir()
    (runs / "broken" / "checkpoints" / "latest.pt").write_bytes(b"x")
    (runs / "started").mkdir()
    (runs / "started" / "config.json").write_text("{}")
    assert main(["archive", str(runs), "--out", str(tmp_path / "a"), "--no-videos"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("archived 1 finished runs and 1 failed") and lines[1] == "left out 1 unfinished: started"
    kept = sorted(p.relative_to(tmp_path / "a").as_posix() for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert kept == [
        "broken/config.json",
        "broken/failed.json",
        "broken/metrics.csv",
        "done/config.json",
        "done/eval/t/eval.json",
        "done/formal/fc/1_ab/config.json",
        "done/formal/fc/1_ab/summary.json",
        "done/metrics.csv",
        "done/summary.json",
    ]  # no checkpoints, label database or videos; the failed trial's error and curve
    assert main(["archive", str(runs / "done"), "--out", str(tmp_path / "b"), "--labels"]) == 0
    assert (tmp_path / "b" / "done" / "videos" / "final.mp4").exists()
    with sqlite3.connect(tmp_path / "b" / "done" / "preferences.sqlite") as db:
        assert db.execute("SELECT name FROM sqlite_master").fetchall() == [("labels",)]


def test_an_archive_copies_every_sweeps_manifest_and_replaces_a_run_archived_before(tmp_path, capsys):
    for sweep in ("s1", "s2"):
        _fake_run(tmp_path / "runs" / sweep / "t", 0, 1.0)
        (tmp_path / "runs" / sweep / "sweep.json").write_text(json.dumps({"trials": [{"name": "t"}], "of": sweep}))
    assert main(["archive", str(tmp_path / "runs"), "--out", str(tmp_path / "a")]) == 0
    for sweep in ("s1", "s2"):
        assert json.loads((tmp_path / "a" / sweep / "sweep.json").read_text())["of"] == sweep
    (tmp_path / "runs" / "s1" / "t" / "summary.json").write_text("{}")  # the run changed: archived again, replaced
    assert main(["archive", str(tmp_path / "runs" / "s1"), "--out", str(tmp_path / "a" / "s1")]) == 0
    assert (tmp_path / "a" / "s1" / "t" / "summary.json").read_text() == "{}"
    assert not [p for p in (tmp_path / "a").rglob("*archiving*")]


def test_a_bad_archive_request_is_one_line_before_anything_is_copied_or_deleted(tmp_path, capsys):
    runs = tmp_path / "runs"
    for name in ("r1", "r2"):
        _fake_run(runs / name, 0, 1.0)
    _fake_run(tmp_path / "other" / "r1", 1, 1.0)
    (tmp_path / "file").write_text("x")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    bad = [
        (["archive", str(runs / "r1"), "--out", str(runs)], "must not lie inside one another"),  # would delete r1
        (["archive", str(runs), "--out", str(runs / "inside")], "must not lie inside one another"),
        (["archive", str(runs), str(runs / "r2"), "--out", str(tmp_path / "a")], "lies inside the source"),
        (["archive", str(runs), str(tmp_path / "other"), "--out", str(tmp_path / "a")], "would both be archived"),
        (["archive", str(runs), str(tmp_path / "missing"), "--out", str(tmp_path / "a")], "is not a folder"),
        (["archive", str(runs), "--out", str(tmp_path / "file")], "is a file"),
        (["archive", str(tmp_path / "other" / "r1" / "nothing"), "--out", str(tmp_path / "a")], "is not a folder"),
    ]
    for argv, message in bad:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, (argv, err)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing copied or deleted
    (tmp_path / "empty").mkdir()
    assert main(["archive", str(tmp_path / "empty"), "--out", str(tmp_path / "a")]) == 2
    assert "no finished run" in capsys.readouterr().err


def _fake_run(
    folder: Path, seed: int, success: float, kl_weight: float = 5.0, threads: int = 1, progress: float = 0.5
) -> None:
    from corerl.config import apply_overrides, preset

    config = apply_overrides(
        preset("smoke"),
        {"method": "rrm", "seed": seed, "torch_threads": threads, "rrm": {"kl_weight": kl_weight}},
    )
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(to_json(config))
    (folder / "metrics.csv").write_text("step,episode\n500,1\n")
    curve = [{"step": 500, "success": success, "return": 1.0, "progress": progress}]
    summary = {"task": config.task, "method": "rrm", "paper_row": "RRM", "seed": seed, "metric": "success"}
    summary |= {"steps": 500, "final_eval_success": success, "final_eval_return": 1.0, "eval_curve": curve}
    summary |= {"steps_to_80pct_success": 500 if success >= 0.8 else None, "labels": 10}
    (folder / "summary.json").write_text(json.dumps(summary))


def test_report_never_pools_runs_whose_settings_differ(tmp_path, capsys):
    for seed, success in enumerate((0.0, 1.0, 1.0, 1.0)):  # IQM of 0, 100, 100, 100 = 100; mean 75
        _fake_run(tmp_path / f"a{seed}", seed, success, threads=1 + seed % 2)  # threads are bookkeeping: pooled
    _fake_run(tmp_path / "b0", 0, 0.2, kl_weight=0.0)
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    pooled = next(line for line in out.splitlines() if line.startswith("| RRM (rrm.kl_weight=5.0) |"))
    assert "75.0 ± 43.3 (n=4); IQM 100.0 [" in pooled
    alone = next(line for line in out.splitlines() if line.startswith("| RRM (rrm.kl_weight=0.0) |"))
    assert "20.0 ± 0.0 (n=1); IQM 20.0 [20.0, 20.0]" in alone
    assert "runs of one task differ in rrm.kl_weight (0.0, 5.0)" in out
    assert "500 (3/4)" in out  # steps to 80 %: the three runs that reached it


def test_report_pools_the_update_paths_and_fills_settings_added_since_a_run_unless_told_to_split(tmp_path, capsys):
    _fake_run(tmp_path / "new", 0, 1.0, progress=0.9)  # sac.update fused (today's default), no disturbance
    _fake_run(tmp_path / "old", 1, 0.0, progress=0.3)
    old = json.loads((tmp_path / "old" / "config.json").read_text())
    del old["sac"]["update"], old["scene"]["disturbance"]  # written before either setting existed
    (tmp_path / "old" / "config.json").write_text(json.dumps(old))
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "| RRM | 50.0 ± 50.0 (n=2)" in out and "differ" not in out
    assert "| RRM | 0.60 ± 0.30 (n=2) |" in out  # final task progress (ground truth), population std
    with (tmp_path / "r" / "report.csv").open(newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["final_progress_mean"], row["final_progress_std"], row["final_return_mean"]) == (
        "0.6000",
        "0.3000",
        "1.0000",
    )
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r"), "--by", "sac.update"]) == 0
    out = capsys.readouterr().out
    assert '| RRM (sac.update="autograd") | 0.0 ± 0.0 (n=1)' in out  # a run from before the fused path
    assert '| RRM (sac.update="fused") | 100.0 ± 0.0 (n=1)' in out
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r"), "--by", "sac.updat"]) == 2
    assert "report --by sac.updat: no run has this setting" in capsys.readouterr().err


def test_report_lists_every_run_with_its_whole_curve_in_task_row_and_seed_order(tmp_path, capsys):
    _fake_run(tmp_path / "s1", 1, 1.0, progress=0.93)
    _fake_run(tmp_path / "s0", 0, 0.3, progress=0.25)
    summary = json.loads((tmp_path / "s1" / "summary.json").read_text())
    summary["eval_curve"] = [
        {"step": step, "success": success, "return": 1.0, "progress": 0.93}
        for step, success in ((500, 0.0), (1000, 0.4), (1500, 1.0))
    ]
    summary["wall_hours"] = 1.234
    (tmp_path / "s1" / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out.split("**Per run**")[1].splitlines()
    rows = [line for line in out if line.startswith("| ") and "RRM" in line]
    task = summary["task"].split("/")[-1]
    assert rows == [
        f"| {task} | RRM | 0 | 500 | 30 | 30 | 0.25 | 10 | 0.00 |",
        f"| {task} | RRM | 1 | 500 to 1,500 every 500 | 0/40/100 | 100 | 0.93 | 10 | 1.23 |",
    ]


def test_iqm_and_its_stratified_bootstrap_interval():
    from scipy.stats import trim_mean

    from corerl.analysis.stats import _iqm_rows, iqm, stratified_bootstrap_ci

    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)  # middle half of 1..8: 3, 4, 5, 6
    assert iqm([1.0, 2.0, 9.0]) == pytest.approx(4.0)  # fewer than 4 runs: nothing trimmed
    assert stratified_bootstrap_ci([[3.0], [7.0]]) == (5.0, 5.0)  # one run per task: no spread to resample
    low, high = stratified_bootstrap_ci([np.arange(20.0)])
    assert low < iqm(np.arange(20.0)) < high and 4 < low < 9.5 < high < 15
    rng = np.random.default_rng(1)
    wide = stratified_bootstrap_ci([rng.normal(0, 10, 10)])
    narrow = stratified_bootstrap_ci([rng.normal(0, 1, 10)])
    assert wide[1] - wide[0] > 5 * (narrow[1] - narrow[0])
    for n in range(1, 13):  # the vectorised IQM of the bootstrap is scipy's trimmed mean, row by row
        rows = rng.normal(size=(5, n))
        assert _iqm_rows(rows) == pytest.approx([trim_mean(r, 0.25) for r in rows])


def test_the_manifest_names_the_cpu_model_from_cpuinfo_or_platform(tmp_path, monkeypatch):
    from corerl import machine as runner

    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Test CPU @ 9.99GHz\nflags\t: fpu\n")
    real_open = open

    def fake_open(path, *args, **kwargs):
        return real_open(info if path == "/proc/cpuinfo" else path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", fake_open)
    assert runner.cpu_model() == "Test CPU @ 9.99GHz"
    monkeypatch.setattr("builtins.open", lambda *a, **k: (_ for _ in ()).throw(OSError("no cpuinfo")))
    monkeypatch.setattr(runner.platform, "processor", lambda: "")
    assert runner.cpu_model() == "unknown"


def test_bench_sac_names_the_machine_it_measured_on():
    from corerl.bench_sac import format_sac
    from corerl.machine import machine_info

    machine = machine_info()
    result = {"task": "metaworld/drawer-open", "timed_steps": 10, "random_steps": 1, "warmup_steps": 1, "rows": []}
    text = format_sac({**result, "differences": [], "machine": machine | {"cpu": "Test CPU", "amx": False}})
    assert text.splitlines()[-1] == f"machine: Test CPU, {os.cpu_count()} cores, AMX no, torch {machine['torch']}"


def _plotted_run(folder: Path, task: str, method: str, parts: bool) -> None:
    """A finished run folder of ``method`` on ``task``; ``parts``: its rows hold formal and residual returns."""
    from corerl.config import apply_overrides, preset

    config = apply_overrides(preset("smoke"), {"task": task, "method": method})
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(to_json(config))
    extra = ",1.5,-0.5" if parts else ",,"
    (folder / "metrics.csv").write_text(
        "step,episode,formal_return,residual_return\n" + "".join(f"{s},{s // 500}{extra}\n" for s in (500, 1000))
    )
    curve = [{"step": s, "success": 0.5, "return": 1.0, "progress": 0.5} for s in (500, 1000)]
    summary = {"task": task, "method": method, "paper_row": method, "seed": 0, "metric": "success"}
    summary |= {"steps": 1000, "final_eval_success": 0.5, "final_eval_return": 1.0, "eval_curve": curve}
    (folder / "summary.json").write_text(json.dumps(summary))


@pytest.mark.parametrize(
    "runs, panels",  # each panel: its title and its curves (per method: success and true progress above; formal,
    [  # residual and their sum below)
        ([("metaworld/drawer-open", "env-dense", False)], [("metaworld/drawer-open", 2)]),
        (
            [("metaworld/drawer-open", "env-dense", False), ("metaworld/hammer", "core", True)],
            [("metaworld/drawer-open", 2), ("metaworld/hammer", 2), ("", 3)],
        ),
        (
            [("metaworld/hammer", "env-dense", False), ("metaworld/hammer", "core", True)],
            [("metaworld/hammer", 4), ("", 3)],
        ),
    ],
)
def test_the_curves_have_no_empty_panel(runs, panels, tmp_path, monkeypatch):
    import matplotlib.figure

    from corerl.analysis.report import load_runs, plot

    for i, (task, method, parts) in enumerate(runs):
        _plotted_run(tmp_path / f"r{i}", task, method, parts)
    saved = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: saved.append(fig))
    plot(load_runs([tmp_path]), tmp_path / "curves.png")
    (fig,) = saved
    assert [(axis.get_title(), len(axis.lines)) for axis in fig.axes] == panels


def test_the_status_line_shows_a_trial_in_its_reward_search_by_its_candidates_steps(tmp_path):
    from corerl.sweep.runner import _Progress

    plan = trials(Grid(("metaworld/drawer-open",), ("core", "env-dense"), (0,), "smoke", {"steps": (1000,)}))
    core, dense = (tmp_path / t.name for t in plan)
    progress = _Progress(tmp_path, plan)
    for i, step in ((1, 200), (2, 150)):  # two F_c candidates under way, the trial's own training not begun
        (core / "formal" / "fc" / f"{i}_abc").mkdir(parents=True)
        (core / "formal" / "fc" / f"{i}_abc" / "metrics.csv").write_text(f"step,episode\n100,1\n{step},2\n")
    (core / "metrics.csv").write_text("step,episode\n")
    dense.mkdir()
    (dense / "metrics.csv").write_text("step,episode\n500,1\n")
    line = progress.line({t.name for t in plan})
    assert "1 running" not in line and "2 running" in line
    assert f"{plan[0].name} 0/1,000 (reward search: its candidates trained 350 env steps)" in line
    assert line.endswith(f"{plan[1].name} 500/1,000")  # training under way: no search shown


def test_the_eta_counts_reward_searches_by_the_trials_past_theirs_and_reads_the_last_hour(tmp_path):
    import corerl.sweep.runner as runner

    plan = trials(Grid(("metaworld/drawer-open",), ("core", "env-dense"), (0, 1), "smoke", {"steps": (1000,)}))
    folders = {(t.config.method, t.config.seed): tmp_path / t.name for t in plan}
    clock = [0.0]

    def at(folder, step, search=()):
        folder.mkdir(exist_ok=True)
        (folder / "metrics.csv").write_text("step,episode\n" + (f"{step},1\n" if step else ""))
        for i, steps in enumerate(search):
            (folder / "formal" / "fc" / f"{i}_abc").mkdir(parents=True, exist_ok=True)
            (folder / "formal" / "fc" / f"{i}_abc" / "metrics.csv").write_text(f"step,episode\n{steps},1\n")

    def eta():
        return progress.line(set()).split("\n")[0].rsplit("ETA ", 1)[1]

    at(folders["env-dense", 0], 500)
    progress = runner._Progress(tmp_path, plan, clock=lambda: clock[0])
    clock[0] = 100.0
    at(folders["env-dense", 0], 700)  # 200 steps in 100 s
    at(folders["core", 0], 0, search=(300,))  # and 300 of the core trial's search: 5 env steps a second
    # left: 300 + 1000 + 1000 + 1000 steps of training, and the core trials' searches, of a length not known yet
    assert eta() == "≥ 11 min"  # 3,300 / 5 = 660 s
    at(folders["core", 0], 200, search=(300, 100))  # core s0's search took 400 env steps: so will core s1's
    clock[0] = 200.0
    # done: 700 - 500 + 200 + 400 = 800 in 200 s; left: 300 + 800 + 1000 + 1000 + core s1's 400
    assert eta() == "15 min"  # 3,500 / 4 = 875 s
    clock[0] = 200.0 + runner.RATE_WINDOW_S / 2  # nothing moved for half an hour: the rate since the start
    assert eta() == f"{3500 / (800 / clock[0]) / 3600:.1f} h"
    clock[0] = 200.0 + runner.RATE_WINDOW_S  # an hour of nothing: no rate, no ETA (not an old hour's)
    assert eta() == "-"
    at(folders["env-dense", 1], 500)
    clock[0] = 200.0 + runner.RATE_WINDOW_S + 100
    assert eta() == f"{3000 / (500 / (runner.RATE_WINDOW_S + 100)) / 3600:.1f} h"
    # a resumed trial goes back to its checkpoint: the steps it redoes are work done, not negative work
    at(folders["env-dense", 1], 300)
    at(folders["core", 1], 0, search=(50,))
    clock[0] = 200.0 + runner.RATE_WINDOW_S + 200
    # moved forward since the hour's first line: 500 + 50; left: 300 + 800 + 1000 + 350 + 700
    assert eta() == f"{3150 / (550 / (runner.RATE_WINDOW_S + 200)) / 3600:.1f} h"


def test_the_eta_takes_a_search_to_come_from_trials_of_the_same_steps(tmp_path):
    import corerl.sweep.runner as runner

    plan = trials(Grid(("metaworld/drawer-open",), ("core",), (0,), "smoke", {"steps": (1000, 4000)}))
    short, long = (tmp_path / t.name for t in sorted(plan, key=lambda t: t.config.steps))
    clock = [0.0]
    progress = runner._Progress(tmp_path, plan, clock=lambda: clock[0])
    for folder, step in ((short, 100), (long, 0)):
        folder.mkdir()
        (folder / "metrics.csv").write_text("step,episode\n" + (f"{step},1\n" if step else ""))
    (short / "formal" / "fc" / "0_abc").mkdir(parents=True)
    (short / "formal" / "fc" / "0_abc" / "metrics.csv").write_text("step,episode\n400,1\n")
    clock[0] = 100.0  # 500 env steps in 100 s; left 900 + 4000 and the long trial's search, not known
    assert progress.line(set()).split("\n")[0].endswith("ETA ≥ 16 min")  # 4,900 / 5 = 980 s, not 1,060 s
