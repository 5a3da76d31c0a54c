"""A person as the teacher: the labeling page's protocol, and smoke runs answered over HTTP and in Chromium."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from corerl.feedback.human import HumanAnswers, Item, LabelingPage
from corerl.preferences import PreferenceStore
from corerl.types import importance_weights

SLIDERS = ([0.0, 0.3, 1.0], [0.6, 0.2, 0.0])


def _get(url: str) -> tuple[int, dict]:
    try:
        with urllib.request.urlopen(url, timeout=10) as reply:
            return reply.status, json.load(reply)
    except urllib.error.HTTPError as err:
        return err.code, json.load(err)


def _post(url: str, body: dict) -> tuple[int, dict]:
    request = urllib.request.Request(url, json.dumps(body).encode(), {"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status, json.load(reply)
    except urllib.error.HTTPError as err:
        return err.code, json.load(err)


@pytest.fixture
def page(tmp_path):
    (tmp_path / "media").mkdir()
    (tmp_path / "media" / "start.png").write_bytes(b"png")
    answers = HumanAnswers(tmp_path / "preferences.sqlite")
    info = {"task": "t", "title": "T", "description": "d", "frames_per_clip": 3, "ratings": []}
    served = LabelingPage("127.0.0.1", 0, answers, tmp_path / "media", info)
    yield served
    served.shutdown()


def test_page_refuses_requests_without_the_token(page):
    base = f"http://127.0.0.1:{page.port}"
    for path in ("/", "/api/state", "/media/start.png", "/static/app.js"):
        assert _get(base + path)[0] == 403
        assert _get(f"{base}{path}?token=wrong{page.token}")[0] == 403
    assert _post(base + "/api/answer", {"id": "q", "choice": "left"})[0] == 403
    assert _get(f"{base}/api/state?token={page.token}")[0] == 200
    assert _get(f"{base}/media/..?token={page.token}")[0] == 404
    assert _get(f"{base}/media/%2e%2e%2fpreferences.sqlite?token={page.token}")[0] == 404


def test_page_validates_commits_and_resumes_answers(page, tmp_path):
    url = f"http://127.0.0.1:{page.port}/api/%s?token={page.token}"
    page.open_session(1, [Item("q1", "pair", {"a": "a.mp4", "b": "b.mp4"}), Item("q2", "pair", {})])
    status, state = _get(url % "state")
    assert (status, state["status"], state["total"], state["left"], state["item"]["id"]) == (200, "open", 2, 2, "q1")
    bad = [
        {"id": "q9", "choice": "left"},
        {"id": "q1", "choice": "up"},
        {"id": "q1", "choice": "left", "scores": [[0.1, 0.2], [0.1, 0.2, 0.3]]},
        {"id": "q1", "choice": "left", "scores": [[0.1, 0.2, 1.5], [0.1, 0.2, 0.3]]},
    ]
    for body in bad:
        status, reply = _post(url % "answer", body)
        assert status == 400 and reply["error"]
    assert len(page.answers) == 0  # nothing stored from a refused answer
    status, state = _post(url % "answer", {"id": "q1", "choice": "right", "scores": [SLIDERS[0], SLIDERS[1]]})
    assert (status, state["answered"], state["left"], state["item"]["id"]) == (200, 1, 1, "q2")
    assert _post(url % "answer", {"id": "q1", "choice": "left"})[0] == 400  # answered once only
    # committed before the reply: another connection to the file sees it (a killed run keeps it)
    assert HumanAnswers(tmp_path / "preferences.sqlite").get("q1") == {"choice": "right", "scores": list(SLIDERS)}
    assert not page.wait(timeout=0.2)
    assert _post(url % "answer", {"id": "q2", "choice": "skip"})[0] == 200
    assert page.wait(timeout=1.0)
    page.close_session("paused")
    assert _get(url % "state")[1]["status"] == "paused"


def _corerl(*args: str) -> subprocess.Popen:
    """``corerl ARGS`` in a child process whose output (both streams) is read line by line."""
    return subprocess.Popen(
        [sys.executable, "-m", "corerl", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1"),
    )


def _train(tmp_path: Path, name: str, *extra: str) -> subprocess.Popen:
    smoke = ("--preset", "smoke", "--task", "metaworld/drawer-open", "--teacher", "human")
    return _corerl("train", *smoke, "--out", str(tmp_path / name), *extra)


def _sessions(proc: subprocess.Popen):
    """Yield the page address of each query session the run prints (the run's other output is collected)."""
    output = []
    for line in proc.stdout:
        output.append(line)
        found = re.search(r"session \d+: (\d+) to answer at (http://\S+)", line)
        if found:
            yield int(found.group(1)), found.group(2)
    proc.output = "".join(output)


def _answer_over_http(url: str, limit: int | None = None) -> list[dict]:
    base, token = url.split("/?token=")
    given = []
    while limit is None or len(given) < limit:
        state = _get(f"{base}/api/state?token={token}")[1]
        if state["item"] is None:
            break
        body = {"id": state["item"]["id"], "choice": ("left", "right", "equal")[len(given) % 3]}
        if len(given) % 2 == 0:
            body["scores"] = [list(s) for s in SLIDERS]
        assert _post(f"{base}/api/answer?token={token}", body)[0] == 200
        given.append(body)
    return given


def _check_store(run: Path, given: list[dict]) -> None:
    store = PreferenceStore(run / "preferences.sqlite")
    labels = {pair.query_id: (pair, pref) for pair, pref in store.items()}
    assert len(labels) == len(store) == len(given)  # every answer became a label, none twice
    y = {"left": 0.0, "right": 1.0, "equal": 0.5}
    for body in given:
        pair, pref = labels[body["id"]]
        assert pref.source == "human" and pref.y == y[body["choice"]]
        if "scores" in body:
            np.testing.assert_allclose(pref.w0, importance_weights(SLIDERS[0], len(pair.first)))
            np.testing.assert_allclose(pref.w1, importance_weights(SLIDERS[1], len(pair.second)))
        else:
            assert pref.w0 is None and pref.w1 is None


def test_a_killed_run_resumes_asking_only_the_unanswered_pairs(tmp_path):
    proc = _train(tmp_path, "run", "--method", "rrm")
    count, url = next(_sessions(proc))
    given = _answer_over_http(url, limit=2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert count == 4 and len(given) == 2

    resumed = _corerl("train", "--resume", str(tmp_path / "run"))
    counts = []
    for count, url in _sessions(resumed):
        counts.append(count)
        given += _answer_over_http(url)
    assert resumed.wait() == 0, resumed.output
    assert counts == [2, 4, 4]  # session 1 shows only its 2 unanswered pairs; 12 labels in all
    _check_store(tmp_path / "run", given)


def test_a_session_that_times_out_pauses_the_run(tmp_path):
    proc = _train(tmp_path, "run", "--method", "rrm", "--human.timeout", "1")
    assert proc.wait(timeout=300) == 3
    assert "corerl: paused: the labeling session timed out after 1 s with 4 of 4 unanswered" in proc.stdout.read()


def _poll_status(url: str, statuses: list[str]) -> None:
    base, token = url.split("/?token=")
    while True:
        try:
            statuses.append(_get(f"{base}/api/state?token={token}")[1]["status"])
        except OSError:
            return
        time.sleep(0.5)


def _answer_any(url: str) -> list[dict]:
    """Answer every question of a session whatever its kind (image pairs: left; ratings: the best class)."""
    base, token = url.split("/?token=")
    given = []
    while (state := _get(f"{base}/api/state?token={token}")[1])["item"] is not None:
        item = state["item"]
        if item["kind"] == "rating":
            body = {"id": item["id"], "choice": "rating", "rating": len(state["info"]["ratings"]) - 1}
        else:
            assert item["kind"] == "image" and not item["frames"]  # single frames, no sliders
            body = {"id": item["id"], "choice": "left"}
        assert _post(f"{base}/api/answer?token={token}", body)[0] == 200
        given.append(body)
    return given


@pytest.mark.parametrize("method, labels", [("rl-vlm-f", 12), ("erl-vlm", 18)])
def test_image_pairs_and_ratings_are_asked_on_their_own_views(tmp_path, method, labels):
    proc = _train(tmp_path, "run", "--method", method)
    given, statuses, poller = [], [], None
    for _, url in _sessions(proc):
        if poller is None:  # the page's own polling, until the run stops serving it
            poller = threading.Thread(target=_poll_status, args=(url, statuses), daemon=True)
            poller.start()
        given += _answer_any(url)
    assert proc.wait() == 0, proc.output
    poller.join(timeout=30)
    assert statuses[-1] == "done"  # told before the page went away
    assert len(given) == labels
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["labels"] == labels and "teacher" not in summary["offline_stand_ins"]


# -- in a real browser (make test-browser) --------------------------------------------------------------------------
CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")


def _browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (make test-browser)")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"):
        options.add_argument(arg)
    for arg in ("--disable-background-networking", "--disable-component-update", "--disable-sync"):
        options.add_argument(arg)
    options.add_argument("--window-size=1000,1100")
    options.add_argument("--autoplay-policy=no-user-gesture-required")
    return webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=CHROMEDRIVER))


def _answer_in_browser(driver, url: str, screenshot: Path | None, reload: bool = False) -> list[dict]:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(url)
    wait = WebDriverWait(driver, 30)
    question = driver.find_element(By.ID, "question")
    wait.until(lambda d: question.get_attribute("hidden") is None)  # the session's first question
    given: list[dict] = []
    while True:
        if question.get_attribute("hidden") is not None:
            return given
        if reload and len(given) == 2:  # a reload shows the session where it stopped
            driver.refresh()
            question = driver.find_element(By.ID, "question")
            wait.until(lambda d, q=question: q.get_attribute("hidden") is None)
            assert driver.find_element(By.ID, "queue").text.endswith("question 3 of 4, 2 left")
        qid = question.get_attribute("data-id")
        for side in "ab":  # both clips load and play
            wait.until(lambda d, s=side: d.execute_script(f"const v = $('video-{s}'); return v.currentTime > 0"))
        body = {"id": qid, "choice": ("left", "right", "equal")[len(given) % 3]}
        if len(given) % 2 == 0:
            for side, values in zip("ab", SLIDERS, strict=True):
                for k, value in enumerate(values):
                    driver.find_element(By.ID, f"score-{side}-{k}").send_keys(*[Keys.ARROW_RIGHT] * round(value * 10))
            body["scores"] = [list(s) for s in SLIDERS]
        if screenshot is not None and not screenshot.exists():
            driver.save_screenshot(str(screenshot))
        driver.find_element(By.ID, f"answer-{body['choice']}").click()
        wait.until(
            lambda d, q=qid, e=question: e.get_attribute("data-id") != q or e.get_attribute("hidden") is not None
        )
        given.append(body)


@pytest.mark.browser
@pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER), reason="Chromium and ChromeDriver are absent (make test-browser)")
def test_a_core_run_labelled_in_chromium(tmp_path):
    driver = _browser()
    screenshot = Path(os.environ.get("CORERL_SCREENSHOT", tmp_path / "page.png"))
    proc = _train(tmp_path, "run", "--method", "core")
    given: list[dict] = []
    try:
        for _, url in _sessions(proc):
            given += _answer_in_browser(driver, url, screenshot, reload=not given)
    finally:
        driver.quit()
    assert proc.wait() == 0, proc.output
    assert len(given) == 12 and screenshot.exists()
    _check_store(tmp_path / "run", given)


def test_teacher_stats_with_a_person_then_agreement_with_the_simulated_vlm(tmp_path):
    out = tmp_path / "stats"
    stats = ("teacher-stats", "--teacher", "human", "--task", "metaworld/drawer-open", "--pairs", "4", "--batch", "4")
    proc = _corerl(*stats, "--episodes", "2", "--out", str(out))
    given = []
    for _, url in _sessions(proc):
        given += _answer_over_http(url)
    assert proc.wait() == 0, proc.output
    assert len(given) == 4
    assert re.search(r"teacher human\s+video level, 20-step segments\s+pairs 4\s+failed 0", proc.output)
    store = PreferenceStore(out / "preferences.sqlite")
    assert len(store) == 4 and {p.source for _, p in store.items()} == {"human"}

    reply = subprocess.run(
        [sys.executable, "-m", "corerl", "agreement", str(out), "--task", "metaworld/drawer-open", "--json"],
        capture_output=True,
        text=True,
    )
    result = json.loads(reply.stdout)
    assert (result["pairs"], result["source_a"], result["source_b"]) == (4, "human", "simulated-vlm-video")
    assert np.asarray(result["confusion"]).sum() == 4 and np.asarray(result["confusion"])[0].sum() == 2


def _raw(url: str, headers: dict) -> tuple[int, dict, bytes]:
    request = urllib.request.Request(url, headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status, dict(reply.headers), reply.read()
    except urllib.error.HTTPError as err:
        return err.code, dict(err.headers), err.read()


def test_videos_are_served_in_byte_ranges(page, tmp_path):
    video = bytes(range(256)) * 40  # 10,240 bytes
    (tmp_path / "media" / "a.mp4").write_bytes(video)
    url = f"http://127.0.0.1:{page.port}/media/a.mp4?token={page.token}"
    status, headers, body = _raw(url, {})
    assert (status, body, headers["Accept-Ranges"], headers["Content-Type"]) == (200, video, "bytes", "video/mp4")
    for asked, (first, last) in (("bytes=100-199", (100, 199)), ("bytes=10000-", (10000, 10239)),
                                 ("bytes=-40", (10200, 10239)), ("bytes=10200-99999", (10200, 10239))):  # fmt: skip
        status, headers, body = _raw(url, {"Range": asked})
        assert (status, body) == (206, video[first : last + 1]), asked
        assert headers["Content-Range"] == f"bytes {first}-{last}/10240"
        assert headers["Content-Length"] == str(last - first + 1)
    status, headers, body = _raw(url, {"Range": "bytes=10240-"})
    assert (status, headers["Content-Range"], body) == (416, "bytes */10240", b"")
    for ignored in ("bytes=0-1,5-9", "items=0-3", "bytes=9-2"):  # answered with the whole file
        assert _raw(url, {"Range": ignored})[::2] == (200, video), ignored
    assert _raw(url.replace(page.token, "wrong"), {"Range": "bytes=0-9"})[0] == 403
