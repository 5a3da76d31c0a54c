"""Every bad value of ``corerl train`` / ``eval`` is refused before any work: one line, exit code 2, no traceback."""

import dataclasses
import json
import os
import socket
import threading
import time
import typing
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
import torch

from corerl import config as config_module
from corerl.cli import main
from corerl.config import apply_overrides, from_dict, preset, to_json
from corerl.errors import ConfigError, ProviderError
from corerl.feedback import cache, client, teachers
from corerl.feedback.client import check_reachable
from corerl.methods import method_names
from corerl.modules import formal
from corerl.run_checks import check_run
from tests.fake_openai import FakeOpenAI

SMOKE = ["--preset", "smoke", "--task", "metaworld/drawer-open"]  # a fresh run names its task and its method


def _main(argv):
    try:
        return main(argv)
    except SystemExit as done:  # argparse's errors exit from inside the parser
        return done.code


def _refused(argv, capsys, *needles):
    """Run ``argv`` in-process: exit code 2, one stderr line holding every needle, no traceback, under 10 s."""
    start = time.perf_counter()
    code = _main(argv)
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("corerl: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert elapsed < 10, elapsed
    return lines[0]


def _unused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--rrm.query-every", "0"], "--rrm.query-every must be >= 1"),
        (["--frm.candidates", "0"], "--frm.candidates must be >= 1"),
        (["--seed", "-1"], "--seed must be in [0, "),
        (["--rrm.segment", "100000"], "--rrm.segment 100000 is longer than an episode"),
        (["--method", "rrm", "--task", "deformable/pass-water", "--rrm.segment", "76"], "(75 steps)"),
        (["--rrm.max-epochs", "-3"], "--rrm.max-epochs must be >= 1"),
        (["--rrm.max-feedback", "-1"], "--rrm.max-feedback must be >= 0"),
        (["--prefvlm.max-feedback", "-1"], "--prefvlm.max-feedback must be >= 0"),
        (["--sac.lr", "nan"], "--sac.lr must be a finite number"),
        (["--sac.gamma", "1.5"], "--sac.gamma must be in (0, 1]"),
        (["--teacher.depth-weight", "1.5"], "--teacher.depth-weight must be in [0, 1]"),
        (["--teacher.provider.base-url", "ftp://example.org"], "--teacher.provider.base-url must be"),
        (["--rating.classes", "4"], "--rating.classes: unknown value 4; valid: 2, 3"),
        (["--rrm.architecture", "vit"], "valid: cnn, resnet18, mlp"),
        (["--device", "tpu"], "--device must be cpu, cuda or cuda:N"),
        (["--steps", "1.5"], "argument --steps: invalid int value"),
        (["--frm-iterations", "-1"], "argument --frm-iterations: must be >= 0"),
        (["--method", "core", "--frame-size", "32"], "--frame-size 32 is too small for the CNN"),
        (["--task", "metaworld/window-open"], "--task.description: metaworld/window-open is not one of the paper's"),
        (["--task", "metaworld/window-opening"], "corerl tasks --all"),
        (["--task.description", "to open it", "--method", "core", "--teacher", "vlm"], "--teacher vlm: its prompts"),
        (["--task-description", "to open it", "--method", "rrm", "--teacher", "human"], "--teacher human"),
        (["--task.description", "x", "--method", "prefvlm", "--similarity.scorer", "checkpoint",
          "--similarity.checkpoint", "/nowhere"], "--similarity.scorer checkpoint: it embeds"),
    ],
)  # fmt: skip
def test_bad_train_values_are_refused_before_any_work(flags, needle, tmp_path, capsys):
    out = tmp_path / "run"
    _refused(["train", *flags, "--out", str(out)], capsys, needle)
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda(tmp_path, capsys):
    _refused(["train", "--device", "cuda", "--out", str(tmp_path / "run")], capsys, "--device cuda", "no CUDA")
    assert not (tmp_path / "run").exists()


def test_out_that_is_a_file(tmp_path, capsys):
    path = tmp_path / "taken"
    path.write_text("x")
    _refused(["train", *SMOKE, "--method", "env-dense", "--out", str(path)], capsys, f"--out {path} is a file")
    _refused(["train", *SMOKE, "--method", "env-dense", "--out", str(path / "run")], capsys, "is a file, not a folder")
    assert path.read_text() == "x"


def test_out_that_is_read_only(tmp_path, capsys):
    if os.geteuid() == 0:  # root writes through permission bits; /sys is read-only for root too
        target = "/sys/corerl-run"
        try:
            open("/sys/corerl-probe", "w").close()
            pytest.skip("no read-only folder here")
        except OSError:
            pass
    else:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        target = str(folder / "run")
    _refused(["train", *SMOKE, "--method", "env-dense", "--out", target], capsys, f"--out {target} is not writable")
    assert not os.path.exists(target)


def test_eval_needs_at_least_one_episode(tmp_path, capsys):
    _refused(["eval", str(tmp_path), "--episodes", "0"], capsys, "--episodes", ">= 1")


def _fake_run(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(to_json(preset("smoke")))
    return run


@pytest.mark.parametrize(
    "flags",
    [["--steps", "5000"], ["--preset", "quick"], ["--seed", "3"], ["--no-video"], ["--out", "elsewhere"]],
)
def test_resume_refuses_flags_that_would_change_the_run(flags, tmp_path, capsys):
    run = _fake_run(tmp_path)
    before = (run / "config.json").read_text()
    line = _refused(["train", "--resume", str(run), *flags], capsys, flags[0], "--resume")
    assert "takes no other flags" in line
    assert (run / "config.json").read_text() == before and sorted(p.name for p in run.iterdir()) == ["config.json"]


def test_resume_of_a_folder_that_holds_no_run(tmp_path, capsys):
    _refused(["train", "--resume", str(tmp_path / "nothing")], capsys, "is not a run folder")
    run = _fake_run(tmp_path)
    _refused(["train", "--resume", str(run)], capsys, "no checkpoint to resume")


def test_resume_checks_the_recorded_config(tmp_path, capsys):
    run = _fake_run(tmp_path)
    data = json.loads((run / "config.json").read_text())
    data["rrm"]["query_every"] = "often"
    (run / "config.json").write_text(json.dumps(data))
    _refused(["train", "--resume", str(run)], capsys, "--rrm.query-every must be an integer, got 'often'")


# -- endpoints -----------------------------------------------------------------------------------------------------
def test_unreachable_vlm_endpoint_is_named_before_any_work(tmp_path, capsys):
    url = f"http://127.0.0.1:{_unused_port()}/v1"
    flags = [*SMOKE, "--method", "core", "--teacher", "vlm", "--vlm-provider", "vllm"]
    out = tmp_path / "run"
    _refused(
        ["train", *flags, "--teacher.provider.base-url", url, "--out", str(out)],
        capsys,
        f"cannot reach the vllm endpoint {url}/models",
        "--teacher.provider.base-url",
    )
    assert not out.exists()


def test_unreachable_llm_endpoint_of_the_proposer(tmp_path, capsys):
    url = f"http://127.0.0.1:{_unused_port()}/v1"
    flags = [*SMOKE, "--method", "eureka", "--proposer", "llm", "--llm-provider", "vllm"]
    _refused(["train", *flags, "--frm.provider.base-url", url, "--out", str(tmp_path / "r")], capsys, url)
    assert not (tmp_path / "r").exists()


class _Refusing(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    def do_GET(self):  # noqa: N802
        self.send_response(401)
        self.send_header("Content-Length", "0")
        self.end_headers()


def test_a_refused_key_is_one_line_without_the_key(monkeypatch, tmp_path, capsys):
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Refusing)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        monkeypatch.setenv("CORERL_TEST_KEY", "sk-secret-123")
        url = f"http://127.0.0.1:{server.server_address[1]}/v1"
        line = _refused(
            [
                "train",
                *SMOKE,
                *("--method", "core", "--teacher", "vlm", "--vlm-provider", "vllm"),
                *("--teacher.provider.base-url", url, "--teacher.provider.api-key-env", "CORERL_TEST_KEY"),
                *("--out", str(tmp_path / "run")),
            ],
            capsys,
            "refused the API key from CORERL_TEST_KEY",
            url,
        )
        assert "sk-secret" not in line
    finally:
        server.shutdown()
        server.server_close()


def test_a_live_endpoint_passes_the_check_with_one_request():
    server = FakeOpenAI()
    try:
        provider = apply_overrides(config_module.ProviderConfig(), {"provider": "vllm", "base_url": server.url})
        check_reachable(provider)  # the fake serves POST only: its 501 to the GET is an answer
        assert server.requests == []  # no chat request was sent
    finally:
        server.close()


def test_a_silent_endpoint_times_out_quickly():
    with socket.socket() as listener:  # accepts the connection, never answers
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        provider = config_module.ProviderConfig(
            provider="vllm", base_url=f"http://127.0.0.1:{listener.getsockname()[1]}/v1"
        )
        start = time.perf_counter()
        with pytest.raises(ProviderError, match="timeout 0.5 s"):
            check_reachable(provider, "teacher.provider", timeout_s=0.5)
        assert time.perf_counter() - start < 5


def test_replay_mode_needs_no_endpoint(monkeypatch, tmp_path):
    from corerl.cli_checks import check_endpoints

    provider = {"provider": "vllm", "base_url": f"http://127.0.0.1:{_unused_port()}/v1", "cache": "replay"}
    config = apply_overrides(preset("smoke"), {"method": "core", "teacher": {"teacher": "vlm", "provider": provider}})
    check_endpoints(config)  # nothing is sent in replay mode, so nothing is checked
    with pytest.raises(ProviderError):
        check_endpoints(apply_overrides(config, {"teacher": {"provider": {"cache": "use"}}}))
    check_endpoints(apply_overrides(config, {"method": "env-dense", "teacher": {"provider": {"cache": "use"}}}))


# -- from_dict / apply_overrides -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "data, needle",
    [
        ({"steps": "1000"}, "--steps must be an integer, got '1000'"),
        ({"steps": 1000.0}, "--steps must be an integer"),
        ({"steps": True}, "--steps must be an integer"),
        ({"video": 1}, "--video must be true or false"),
        ({"sac": {"lr": "fast"}}, "--sac.lr must be a number"),
        ({"task": 3}, "--task must be a string"),
        ({"rrm": 5}, "--rrm is a section"),
        ({"rrm": {"nope": 1}}, "unknown setting --rrm.nope"),
        ({"nope": 1}, "unknown setting --nope"),
        ({"teacher": {"provider": {"cache": "sometimes"}}}, "--teacher.provider.cache: unknown value 'sometimes'"),
        ({"frm": {"proposer": "gpt"}}, "--frm.proposer: unknown value 'gpt'; valid: offline, offline-generic, llm"),
        ({"task_description": "two\nlines"}, "--task-description must be one line"),
    ],
)
def test_from_dict_checks_types_sections_and_keys(data, needle):
    with pytest.raises(ConfigError) as err:
        from_dict(data)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_from_dict_round_trips_every_preset_and_takes_ints_for_floats():
    for name in config_module.PRESETS:
        config = preset(name)
        assert from_dict(json.loads(to_json(config))) == config
    assert from_dict({"sac": {"lr": 1}}).sac.lr == 1.0 and isinstance(from_dict({"sac": {"lr": 1}}).sac.lr, float)


def test_validate_checks_a_config_built_without_overrides():
    import dataclasses

    bad = dataclasses.replace(preset("smoke"), rrm=dataclasses.replace(preset("smoke").rrm, query_every=0))
    with pytest.raises(ConfigError, match="--rrm.query-every"):
        config_module.validate(bad)


def test_section_checks_use_the_methods_sections():
    cloth = apply_overrides(preset("metaworld"), {"task": "deformable/fold-cloth", "method": "env-dense"})
    check_run(cloth)  # rrm.segment 20 > 3 steps, but env-dense reads no residual section
    with pytest.raises(ConfigError, match="--rrm.segment 20"):
        check_run(apply_overrides(cloth, {"method": "core"}))
    with pytest.raises(ConfigError, match="--rrm.segment 20"):
        check_run(cloth, given=["rrm.segment"])  # set on the command line: checked even if unused
    check_run(apply_overrides(preset("cloth"), {"task": "deformable/fold-cloth", "method": "core"}))


# -- one source of truth for the choices ---------------------------------------------------------------------------
def test_choices_come_from_the_config_types():
    assert teachers.TEACHERS is config_module.TEACHERS
    assert formal.PROPOSERS is config_module.PROPOSERS
    assert typing.get_args(config_module.TeacherName) == config_module.TEACHERS
    assert set(client.PROVIDERS) == set(config_module.PROVIDER_NAMES)  # one preset per valid name
    assert tuple(cache.CACHE_MODES) == config_module.CACHE_MODES
    specs = config_module.field_specs(config_module.ResidualConfig)
    assert specs["architecture"].choices == ("cnn", "resnet18", "mlp")


def test_every_method_says_which_sections_it_reads():
    sections = {f.name for f in dataclasses.fields(config_module.TrainConfig)}
    assert set(config_module.METHOD_SECTIONS) == set(method_names())
    assert all(set(used) <= sections for used in config_module.METHOD_SECTIONS.values())
