"""`vlmplan serve`: the web viewer over a real built dataset and real eval runs, through real HTTP
(a server on 127.0.0.1) — filters recounted from the records, annotations written atomically and
imported by the dataset builder, bad input refused without touching files — and in a real browser:
headless Chromium from Debian's packages (``apt-get install chromium chromium-driver``, which
``.ci/run`` does), driven by Selenium, against ``vlmplan serve`` started as a command.

Without Chromium the browser test is skipped, unless ``VLMPLAN_REQUIRE_BROWSER=1`` (set by
``.ci/run``) makes it fail instead."""

from __future__ import annotations

import json
import shutil
import socket
import threading
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from vlmplan.dataset import build, load_manifest
from vlmplan.evaluate import evaluate
from vlmplan.viewer import ViewerError, ViewerServer, make_server

#: Both tasks, both preference types, the single and multi layouts, small images (≈ 4 problems).
SMALL = {
    "name": "viewer",
    "seed": 5,
    "n_candidates": 16,
    "k": 4,
    "quotas": {"navigation": {"proximity": 3, "style": 2}, "manipulation": {"proximity": 1, "style": 1}},
    "max_items_per_problem": 2,
    "layouts": ["single", "multi"],
    "width": 96,
    "height": 72,
    "gallery_width": 128,
    "gallery_frames": 2,
    # thumbnails this small cannot show every trail clearly; the visibility gate is tested at
    # full size (tests/test_showing.py)
    "min_visible": {"truth": 0.0, "rival": 0.0},
}


@pytest.fixture(scope="session")
def viewer_dataset(tmp_path_factory) -> Path:
    """A small built dataset with two offline eval runs under runs/ (do not modify: copy it)."""
    out = tmp_path_factory.mktemp("viewer_ds")
    build(SMALL, out, executor="serial", progress=False)
    evaluate(out, out / "runs" / "geometric.jsonl", scorer="geometric", progress=False)
    evaluate(out, out / "runs" / "random.jsonl", scorer="random", seed=1, progress=False)
    return out


@pytest.fixture
def dataset_copy(viewer_dataset, tmp_path) -> Path:
    dst = tmp_path / "ds"
    shutil.copytree(viewer_dataset, dst)
    return dst


class Served:
    def __init__(self, server: ViewerServer) -> None:
        self.server = server
        self.url = server.url.rstrip("/")
        self.thread = threading.Thread(target=server.serve_forever, daemon=True)
        self.thread.start()

    def get(self, path: str, headers: dict | None = None) -> tuple[int, str]:
        req = urllib.request.Request(self.url + path, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, r.read().decode("utf-8", "replace")
        except urllib.error.HTTPError as e:
            return e.code, e.read().decode()

    def raw(self, path: str) -> bytes:
        with urllib.request.urlopen(self.url + path, timeout=10) as r:
            return r.read()

    def json(self, path: str):
        status, body = self.get(path)
        assert status == 200, body
        return json.loads(body)

    def post(self, form: dict, headers: dict | None = None) -> tuple[int, str, str | None]:
        data = urllib.parse.urlencode(form).encode()
        req = urllib.request.Request(self.url + "/annotate", data=data, headers=headers or {}, method="POST")

        class NoRedirect(urllib.request.HTTPRedirectHandler):
            def redirect_request(self, *a, **k):
                return None

        opener = urllib.request.build_opener(NoRedirect)
        try:
            with opener.open(req, timeout=10) as r:
                return r.status, r.read().decode(), r.headers.get("Location")
        except urllib.error.HTTPError as e:
            return e.code, e.read().decode(), e.headers.get("Location")

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(5)


@pytest.fixture
def served(request):
    made = []

    def start(dataset_dir, **kw) -> Served:
        s = Served(make_server(dataset_dir, port=0, **kw))
        made.append(s)
        return s

    yield start
    for s in made:
        s.close()


def _records(path: Path) -> list[dict]:
    """The rows of a JSONL file, without an eval run's manifest line."""
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return [r for r in rows if r.get("kind") != "vlmplan.eval.run"]


def _row_ids(page: str) -> list[str]:
    import re

    return re.findall(r'<tr class="item" data-id="([^"]+)"', page)


def test_index_lists_items_and_filters_recount_the_records(viewer_dataset, served):
    s = served(viewer_dataset)
    items = load_manifest(viewer_dataset)
    status, page = s.get("/")
    assert status == 200
    assert _row_ids(page) == [i["id"] for i in items]
    nav = [i["id"] for i in items if i["task"] == "navigation"]
    assert 0 < len(nav) < len(items)
    assert _row_ids(s.get("/?task=navigation")[1]) == nav
    style = [i["id"] for i in items if i["preference_type"] == "style"]
    assert _row_ids(s.get("/?type=style")[1]) == style
    # outcome filters, recounted from the records file itself
    rand = {r["id"]: r for r in _records(viewer_dataset / "runs" / "random.jsonl")}
    wrong = [i["id"] for i in items if not rand[i["id"]]["correct"]]
    right = [i["id"] for i in items if rand[i["id"]]["correct"]]
    assert wrong and right, "the random run should get some items right and some wrong"
    assert _row_ids(s.get("/?run=random/single&outcome=wrong")[1]) == wrong
    assert _row_ids(s.get("/?run=random/single&outcome=correct")[1]) == right
    assert _row_ids(s.get("/?run=geometric/single&outcome=wrong")[1]) == []
    api = s.json("/api/items?run=random/single&outcome=wrong&task=navigation")
    assert [i["id"] for i in api["items"]] == [i for i in wrong if i in nav]
    assert all(set(i["answers"]) == {"random/single"} for i in api["items"])
    # the accuracy box is over the filtered items
    status, page = s.get("/?task=navigation&run=random/single")
    k = sum(rand[i]["correct"] for i in nav)
    assert f"({k}/{len(nav)})" in page
    # text search
    first = items[0]
    word = first["instruction"].split()[-1].strip(".").lower()
    assert first["id"] in _row_ids(s.get("/?q=" + urllib.parse.quote(word))[1])
    status, page = s.get("/?outcome=sideways")
    assert status == 400 and "unknown outcome" in page


def test_item_page_shows_images_truth_and_answers(viewer_dataset, served):
    s = served(viewer_dataset)
    item = load_manifest(viewer_dataset)[0]
    status, page = s.get("/item/" + item["id"])
    assert status == 200
    import html

    assert html.escape(item["instruction"], quote=True) in page
    for rel in [item["images"]["single"], *item["images"]["multi"]]:
        assert f'src="/files/{rel}"' in page
        assert s.raw("/files/" + rel) == (viewer_dataset / rel).read_bytes()
    assert 'data-run="geometric/single"' in page and 'data-run="random/single"' in page
    for c in item["colours"]:
        assert f'id="colour-{c}"' in page
    assert s.get("/item/nope_0")[0] == 404


def test_runs_page_and_api_match_the_records(viewer_dataset, served):
    s = served(viewer_dataset)
    runs = {r["label"]: r for r in s.json("/api/runs")}
    assert set(runs) == {"geometric/single", "random/single"}
    for label, name in (("geometric/single", "geometric"), ("random/single", "random")):
        recs = _records(viewer_dataset / "runs" / f"{name}.jsonl")
        assert runs[label]["answered"] == len(recs)
        assert runs[label]["overall"]["correct"] == sum(r["correct"] for r in recs)
    status, page = s.get("/runs")
    assert status == 200 and "random/single" in page


def test_files_outside_the_dataset_and_foreign_hosts_are_refused(viewer_dataset, served, tmp_path):
    secret = viewer_dataset.parent / "secret.txt"
    secret.write_text("TOPSECRET")
    s = served(viewer_dataset)
    for path in ("/files/../secret.txt", "/files/%2e%2e/secret.txt", "/files/images", "/files//etc/passwd"):
        status, body = s.get(path)
        assert status == 404 and "TOPSECRET" not in body, path
    assert s.get("/", headers={"Host": "attacker.example:80"})[0] == 403


def test_annotation_is_saved_replaced_and_imported_by_the_builder(dataset_copy, served):
    from vlmplan.cli import main

    s = served(dataset_copy)
    items = load_manifest(dataset_copy)
    item = items[0]
    other = next(c for c in item["colours"] if c != item["truth_colour"])
    ann = dataset_copy / "annotations.jsonl"
    status, _, location = s.post(
        {
            "item_id": item["id"],
            "colour": item["truth_colour"],
            "instruction": item["instruction"],
            "annotator": "ana",
            "back": "task=navigation",
        }
    )
    assert status == 303 and location.startswith(f"/item/{item['id']}?task=navigation") and "saved=1" in location
    # the same problem and instruction again: replaces, not appends
    status, _, _ = s.post({"item_id": item["id"], "colour": other, "instruction": "  " + item["instruction"] + " "})
    assert status == 303
    new_text = "Take whichever path you like best."
    status, _, _ = s.post({"item_id": item["id"], "colour": item["colours"][1], "instruction": new_text})
    assert status == 303
    rows = _records(ann)
    assert [(r["problem_id"], r["instruction"], r["colour"]) for r in rows] == [
        (item["problem_id"], item["instruction"], other),
        (item["problem_id"], new_text, item["colours"][1]),
    ]
    status, page = s.get(f"/item/{item['id']}?saved=1")
    assert 'id="saved"' in page and 'id="annotations"' in page and new_text in page
    # the builder imports the file with the directory's own config; nothing is re-planned
    assert main(["dataset", "build", "--out", str(dataset_copy), "--no-progress"]) == 0
    merged = load_manifest(dataset_copy)
    assert len(merged) == len(items) + 1
    assert merged[0]["id"] == item["id"] and merged[0]["truth_colour"] == other and merged[0]["source"] == "human"
    extra = [m for m in merged if m["instruction"] == new_text]
    assert len(extra) == 1 and extra[0]["truth_colour"] == item["colours"][1] and extra[0]["source"] == "human"
    stats = json.loads((dataset_copy / "build_stats.json").read_text())
    assert stats["planned"] == 0 and stats["rendered"] == 0
    # the viewer picks up the re-assembled manifest by itself
    assert new_text in s.get("/?source=human")[1]


def test_bad_annotations_are_refused_and_files_left_alone(dataset_copy, served):
    s = served(dataset_copy)
    item = load_manifest(dataset_copy)[0]
    ann = dataset_copy / "annotations.jsonl"
    status, page, _ = s.post({"item_id": item["id"], "colour": "chartreuse", "instruction": "x"})
    assert status == 400 and "chartreuse" in page and "choose one of" in page
    status, page, _ = s.post({"item_id": item["id"], "colour": item["colours"][0], "instruction": "   "})
    assert status == 400 and "instruction is empty" in page
    status, page, _ = s.post({"item_id": "nope_0", "colour": "red", "instruction": "x"})
    assert status == 400 and "nope_0" in page
    assert not ann.exists()
    # a cross-site form post is refused
    status, _, _ = s.post(
        {"item_id": item["id"], "colour": item["colours"][0], "instruction": "x"},
        headers={"Origin": "http://attacker.example"},
    )
    assert status == 403 and not ann.exists()
    # a hand-edited file that does not parse is never overwritten
    ann.write_text('{"problem_id": "a", "instruction": "b", "colour": "red"}\n{torn\n')
    before = ann.read_bytes()
    status, page, _ = s.post({"item_id": item["id"], "colour": item["colours"][0], "instruction": "x"})
    assert status == 400 and "line 2" in page and ann.read_bytes() == before
    assert "annotations file" in s.get("/")[1]


def test_csv_annotations_file_keeps_its_format(dataset_copy, served):
    from vlmplan.annotate import load_human_annotations

    ann = dataset_copy / "human.csv"
    ann.write_text("problem_id,instruction,colour\nsomeone/else@0,Go.,red\n")
    s = served(dataset_copy, annotations=ann)
    item = load_manifest(dataset_copy)[0]
    assert s.post({"item_id": item["id"], "colour": item["colours"][2], "instruction": "Hug the wall."})[0] == 303
    got = load_human_annotations(ann)
    assert [(a.problem_id, a.instruction, a.colour) for a in got] == [
        ("someone/else@0", "Go.", "red"),
        (item["problem_id"], "Hug the wall.", item["colours"][2]),
    ]


def test_runs_are_found_reread_and_torn_lines_skipped(dataset_copy, served):
    s = served(dataset_copy)
    assert len(s.json("/api/runs")) == 2
    rows = _records(dataset_copy / "runs" / "random.jsonl")
    extra = [dict(r, model="other-vlm", method="multi") for r in rows[:3]]
    extra.append(dict(rows[0], id="not_in_dataset", model="other-vlm", method="multi"))
    text = "".join(json.dumps(r) + "\n" for r in extra) + '{"id": "torn'
    (dataset_copy / "other.jsonl").write_text(text)
    (dataset_copy / "notes.jsonl").write_text('{"hello": 1}\n')  # not a records file: ignored
    runs = {r["label"]: r for r in s.json("/api/runs")}
    assert set(runs) == {"geometric/single", "random/single", "other-vlm/multi"}
    assert runs["other-vlm/multi"]["answered"] == 3
    assert runs["other-vlm/multi"]["unmatched"] == 1 and runs["other-vlm/multi"]["skipped_lines"] == 1
    ids = [i["id"] for i in s.json("/api/items?method=multi&outcome=missing")["items"]]
    assert ids == [i["id"] for i in load_manifest(dataset_copy)[3:]]


def test_bad_directories_runs_and_ports_are_clear_errors(viewer_dataset, tmp_path, capsys):
    from vlmplan.cli import main

    with pytest.raises(ViewerError, match="does not exist"):
        make_server(tmp_path / "nowhere", port=0)
    with pytest.raises(ViewerError, match="no manifest.jsonl"):
        make_server(tmp_path, port=0)
    (tmp_path / "x.jsonl").write_text('{"a": 1}\n')
    with pytest.raises(ViewerError, match="holds no eval records"):
        make_server(viewer_dataset, runs=[tmp_path / "x.jsonl"], port=0)
    with pytest.raises(ViewerError, match="must be .jsonl or .csv"):
        make_server(viewer_dataset, annotations=tmp_path / "a.txt", port=0)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["serve", str(viewer_dataset), "--port", str(port)]) == 2
        assert "is in use" in capsys.readouterr().err
    assert main(["serve", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_rebuilding_with_other_annotations_is_not_another_config(tmp_path):
    cfg = {**SMALL, "quotas": {"navigation": {"proximity": 1}}, "layouts": ["single"]}
    items = load_manifest(build(cfg, tmp_path / "d", executor="serial", progress=False))
    (tmp_path / "h.jsonl").write_text(
        json.dumps({"problem_id": items[0]["problem_id"], "instruction": "Zig.", "colour": items[0]["colours"][0]})
        + "\n"
    )
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps({**cfg, "annotations": "h.jsonl"}))
    merged = load_manifest(build(cfg_file, tmp_path / "d", executor="serial", progress=False))
    assert len(merged) == len(items) + 1 and merged[-1]["instruction"] == "Zig."
    from vlmplan.dataset import annotations_file

    assert annotations_file(tmp_path / "d") == (tmp_path / "h.jsonl").resolve()


# ------------------------------------------------------------------ the browser


def _chromium() -> tuple[str, str]:
    """Paths of Chromium and its WebDriver, or skip/fail the test saying how to install them."""
    import os

    binary = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
    driver = shutil.which("chromedriver")
    try:
        import selenium  # noqa: F401
    except ImportError:
        binary = None
    if binary and driver:
        return binary, driver
    why = (
        "the browser test needs Chromium, chromedriver and selenium: apt-get install chromium chromium-driver; "
        "pip install '.[test]'"
    )
    if os.environ.get("VLMPLAN_REQUIRE_BROWSER"):
        pytest.fail(why, pytrace=False)
    pytest.skip(why)


@pytest.fixture
def browser(tmp_path):
    binary, driver_path = _chromium()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--window-size=1280,1000",
        f"--user-data-dir={tmp_path / 'chromium-profile'}",
    ):
        opts.add_argument(arg)
    drv = webdriver.Chrome(options=opts, service=Service(driver_path))
    drv.set_page_load_timeout(30)
    yield drv
    drv.quit()


@pytest.fixture
def serve_command(tmp_path):
    """Starts ``vlmplan serve DIR --port 0`` as a separate process; returns its URL."""
    import subprocess
    import sys
    import time

    procs = []

    def start(dataset_dir: Path) -> str:
        log = open(tmp_path / "serve.log", "w+")
        p = subprocess.Popen(
            [sys.executable, "-m", "vlmplan", "serve", str(dataset_dir), "--port", "0"],
            stdout=log,
            stderr=subprocess.STDOUT,
            text=True,
        )
        procs.append((p, log))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            log.seek(0)
            text = log.read()
            if "http://" in text:
                return text.split("vlmplan serve: ", 1)[1].split()[0].rstrip("/")
            if p.poll() is not None:
                pytest.fail(f"vlmplan serve exited with {p.returncode}: {text}")
            time.sleep(0.05)
        pytest.fail(f"vlmplan serve printed no URL within 60 s: {text}")

    yield start
    for p, log in procs:
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
        log.close()


def test_browser_loads_filters_and_saves_an_annotation(dataset_copy, browser, serve_command):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    url = serve_command(dataset_copy)
    items = load_manifest(dataset_copy)
    rand = {r["id"]: r for r in _records(dataset_copy / "runs" / "random.jsonl")}
    wait = WebDriverWait(browser, 15)

    def rows() -> list[str]:
        return [e.get_attribute("data-id") for e in browser.find_elements(By.CSS_SELECTOR, "tr.item")]

    def images_loaded() -> bool:
        return browser.execute_script(
            "const im = [...document.images]; return im.length > 0 && im.every(i => i.complete && i.naturalWidth > 0);"
        )

    browser.get(url + "/")
    assert rows() == [i["id"] for i in items]
    wait.until(lambda d: images_loaded())
    # filters: each select submits the form on change
    Select(browser.find_element(By.ID, "f-task")).select_by_value("navigation")
    wait.until(lambda d: "task=navigation" in d.current_url)
    nav = [i["id"] for i in items if i["task"] == "navigation"]
    assert rows() == nav
    Select(browser.find_element(By.ID, "f-run")).select_by_value("random/single")
    wait.until(lambda d: "run=random" in d.current_url)
    Select(browser.find_element(By.ID, "f-outcome")).select_by_value("wrong")
    wait.until(lambda d: "outcome=wrong" in d.current_url)
    wrong = [i for i in nav if not rand[i]["correct"]]
    assert wrong, "the random run should miss some navigation items"
    assert rows() == wrong
    assert f"(0/{len(wrong)})" in browser.find_element(By.ID, "run-accuracy").text  # accuracy on the filtered items
    # open the first listed item, check its page, save an annotation
    browser.find_element(By.CSS_SELECTOR, f'tr.item[data-id="{wrong[0]}"] a').click()
    wait.until(lambda d: d.find_elements(By.ID, "title"))
    item = next(i for i in items if i["id"] == wrong[0])
    assert browser.find_element(By.ID, "title").text == item["id"]
    assert browser.find_element(By.ID, "instruction").text == item["instruction"]
    wait.until(lambda d: images_loaded())
    assert len(browser.find_elements(By.CSS_SELECTOR, "img.multi-img")) == len(item["colours"])
    other = next(c for c in item["colours"] if c != item["truth_colour"])
    browser.find_element(By.ID, f"colour-{other}").click()
    box = browser.find_element(By.ID, "ann-instruction")
    box.clear()
    box.send_keys("Go the long way round.")
    browser.find_element(By.ID, "ann-annotator").send_keys("tester")
    browser.find_element(By.ID, "save").click()
    wait.until(lambda d: d.find_elements(By.ID, "saved"))
    assert "outcome=wrong" in browser.current_url  # the filters survive the save
    assert "Go the long way round." in browser.find_element(By.ID, "annotations").text
    saved = _records(dataset_copy / "annotations.jsonl")
    assert [(a["problem_id"], a["instruction"], a["colour"], a["annotator"]) for a in saved] == [
        (item["problem_id"], "Go the long way round.", other, "tester")
    ]
    # the runs page
    browser.find_element(By.LINK_TEXT, "runs").click()
    wait.until(lambda d: d.find_elements(By.ID, "runs"))
    assert "random/single" in browser.find_element(By.ID, "runs").text


# ------------------------------------------------------------------ review findings, kept fixed


def test_scene_text_and_source_filters_give_exactly_the_matching_items(viewer_dataset, served):
    s = served(viewer_dataset)
    items = load_manifest(viewer_dataset)
    scene = items[-1]["scene"]
    assert _row_ids(s.get("/?scene=" + urllib.parse.quote(scene))[1]) == [i["id"] for i in items if i["scene"] == scene]
    for q in ("left", "STRAIGHT", items[2]["id"], "nothing-matches-this"):
        want = [
            i["id"] for i in items if q.lower() in (i["instruction"] + " " + i["id"] + " " + i["problem_id"]).lower()
        ]
        assert _row_ids(s.get("/?q=" + urllib.parse.quote(q))[1]) == want, q
    assert _row_ids(s.get("/?source=auto")[1]) == [i["id"] for i in items]
    assert _row_ids(s.get("/?source=human")[1]) == []
    assert _row_ids(s.get("/?method=single&outcome=missing")[1]) == []


def test_pages_split_the_list(viewer_dataset, served):
    s = served(viewer_dataset, page_size=3)
    ids = [i["id"] for i in load_manifest(viewer_dataset)]
    assert len(ids) > 6
    assert _row_ids(s.get("/")[1]) == ids[:3]
    assert _row_ids(s.get("/?page=2")[1]) == ids[3:6]
    last = (len(ids) + 2) // 3
    assert _row_ids(s.get(f"/?page={last + 5}")[1]) == ids[(last - 1) * 3 :]
    assert 'href="/?page=2"' in s.get("/")[1]


def test_localhost_names_are_served_and_may_post(dataset_copy, served):
    s = served(dataset_copy)
    port = s.server.server_address[1]
    item = load_manifest(dataset_copy)[0]
    for host in (f"localhost:{port}", f"127.0.0.1:{port}", f"LOCALHOST:{port}"):
        assert s.get("/", headers={"Host": host})[0] == 200, host
    assert s.get("/", headers={"Host": "127.0.0.1"})[0] == 403  # port 80 is not ours
    status, _, _ = s.post(
        {"item_id": item["id"], "colour": item["colours"][0], "instruction": "Via localhost."},
        headers={"Host": f"localhost:{port}", "Origin": f"http://localhost:{port}"},
    )
    assert status == 303
    for origin in ("null", f"http://localhost:{port + 1}", "file://"):
        status, _, _ = s.post(
            {"item_id": item["id"], "colour": item["colours"][0], "instruction": "x"},
            headers={"Host": f"localhost:{port}", "Origin": origin},
        )
        assert status == 403, origin
    assert [a["instruction"] for a in _records(dataset_copy / "annotations.jsonl")] == ["Via localhost."]
    status, page = s.get("/")
    assert status == 200


def test_frames_and_injected_headers_are_refused(dataset_copy, served):
    s = served(dataset_copy)
    with urllib.request.urlopen(s.url + "/", timeout=10) as r:
        assert (
            r.headers["X-Frame-Options"] == "DENY" and "frame-ancestors 'none'" in r.headers["Content-Security-Policy"]
        )
    item = load_manifest(dataset_copy)[0]
    status, _, location = s.post(
        {
            "item_id": item["id"],
            "colour": item["colours"][0],
            "instruction": "a",
            "back": "task=navigation&evil=1\r\nSet-Cookie: pwned=1",
        }
    )
    assert status == 303 and "\r" not in location and "\n" not in location and "evil" not in location
    assert location == f"/item/{item['id']}?task=navigation&saved=1"
    status, _, location = s.post(
        {"item_id": item["id"], "colour": item["colours"][0], "instruction": "b", "back": "q=€uro"}
    )
    assert status == 303 and location == f"/item/{item['id']}?q=%E2%82%ACuro&saved=1"
    assert s.get("/files/images%00x")[0] == 404


def test_edited_annotations_keep_item_ids_and_runs_are_regraded(dataset_copy, served):
    from vlmplan.cli import main

    s = served(dataset_copy)
    items = load_manifest(dataset_copy)
    item = items[0]
    c = item["colours"]
    for text, colour in (("Instruction A.", c[0]), ("Instruction B.", c[1])):
        assert s.post({"item_id": item["id"], "colour": colour, "instruction": text})[0] == 303
    assert main(["dataset", "build", "--out", str(dataset_copy), "--no-progress"]) == 0
    ids = {m["instruction"]: m["id"] for m in load_manifest(dataset_copy) if m["source"] == "human"}
    assert set(ids) == {"Instruction A.", "Instruction B."}
    # re-annotating A (another colour) keeps both ids and A's place in the file
    assert s.post({"item_id": item["id"], "colour": c[2], "instruction": "instruction  a."})[0] == 303
    assert [r["colour"] for r in _records(dataset_copy / "annotations.jsonl")] == [c[2], c[1]]
    assert main(["dataset", "build", "--out", str(dataset_copy), "--no-progress"]) == 0
    merged = {m["id"]: m for m in load_manifest(dataset_copy)}
    assert merged[ids["Instruction A."]]["truth_colour"] == c[2]
    assert merged[ids["Instruction B."]]["truth_colour"] == c[1]
    # correct an automatic item's truth: the viewer grades the old run against the new truth
    geo = {r["id"]: r for r in _records(dataset_copy / "runs" / "geometric.jsonl")}
    target = items[1]
    assert geo[target["id"]]["correct"]
    new_truth = next(x for x in target["colours"] if x != target["truth_colour"])
    assert s.post({"item_id": target["id"], "colour": new_truth, "instruction": target["instruction"]})[0] == 303
    assert main(["dataset", "build", "--out", str(dataset_copy), "--no-progress"]) == 0
    got = s.json("/api/items?run=geometric/single&q=" + urllib.parse.quote(target["id"]))["items"]
    assert [g["id"] for g in got] == [target["id"]]
    assert got[0]["truth_colour"] == new_truth and got[0]["answers"]["geometric/single"]["correct"] is False
    runs = {r["label"]: r for r in s.json("/api/runs")}
    assert runs["geometric/single"]["regraded"] == 1
    assert "re-graded" in s.get("/runs")[1]
    # resuming the eval re-grades that record in the file itself
    evaluate(dataset_copy, dataset_copy / "runs" / "geometric.jsonl", scorer="geometric", progress=False)
    recs = _records(dataset_copy / "runs" / "geometric.jsonl")
    assert len({r["id"] for r in recs}) == len(recs) == len(load_manifest(dataset_copy))
    again = next(r for r in recs if r["id"] == target["id"])
    assert again["truth_colour"] == new_truth and again["correct"] is False
    assert {r["label"]: r for r in s.json("/api/runs")}["geometric/single"]["regraded"] == 0


def test_non_utf8_and_bom_annotation_files(dataset_copy, served):
    ann = dataset_copy / "annotations.jsonl"
    ann.write_bytes(b'{"problem_id": "x", "instruction": "caf\xe9", "colour": "red"}\n')
    s = served(dataset_copy)
    status, page = s.get("/")
    assert status == 200 and "not UTF-8" in page
    item = load_manifest(dataset_copy)[0]
    status, page, _ = s.post({"item_id": item["id"], "colour": item["colours"][0], "instruction": "x"})
    assert status == 400 and "not UTF-8" in page
    assert ann.read_bytes() == b'{"problem_id": "x", "instruction": "caf\xe9", "colour": "red"}\n'
    csv_file = dataset_copy / "sheet.csv"
    csv_file.write_text("\ufeffproblem_id,instruction,colour\nsomeone/else@0,Café.,red\n", encoding="utf-8")
    s2 = served(dataset_copy, annotations=csv_file)
    assert s2.post({"item_id": item["id"], "colour": item["colours"][1], "instruction": "Niño."})[0] == 303
    from vlmplan.annotate import load_human_annotations

    assert [a.instruction for a in load_human_annotations(csv_file)] == ["Café.", "Niño."]
    status, page = s2.get(f"/item/{item['id']}?saved=1")
    assert "not this file" in page  # the builder would not import it: the banner says how


def test_two_viewers_saving_at_once_lose_nothing(dataset_copy):
    from vlmplan.viewer import ViewerData

    item = load_manifest(dataset_copy)[0]
    viewers = [ViewerData(dataset_copy), ViewerData(dataset_copy)]
    errors = []

    def save(v, tag):
        try:
            for n in range(15):
                v.save_annotation(item["id"], item["colours"][n % 3], f"{tag} {n}.")
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=save, args=(v, f"viewer{k}")) for k, v in enumerate(viewers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    rows = _records(dataset_copy / "annotations.jsonl")
    assert sorted(r["instruction"] for r in rows) == sorted(f"viewer{k} {n}." for k in range(2) for n in range(15))
    assert not list(dataset_copy.glob(".annotations.jsonl.*.tmp"))


def test_a_symlinked_annotations_file_is_written_through(dataset_copy, served, tmp_path):
    shared = tmp_path / "shared.jsonl"
    shared.write_text(json.dumps({"problem_id": "a@0", "instruction": "b", "colour": "red"}) + "\n")
    shared.chmod(0o640)
    (dataset_copy / "annotations.jsonl").symlink_to(shared)
    s = served(dataset_copy)
    item = load_manifest(dataset_copy)[0]
    assert s.post({"item_id": item["id"], "colour": item["colours"][0], "instruction": "Linked."})[0] == 303
    assert (dataset_copy / "annotations.jsonl").is_symlink()
    assert [r["instruction"] for r in _records(shared)] == ["b", "Linked."]
    assert shared.stat().st_mode & 0o777 == 0o640


def test_odd_records_and_manifest_values_do_not_break_pages(dataset_copy, served, tmp_path):
    items = load_manifest(dataset_copy)
    first = dict(items[0], scores=[None] * len(items[0]["colours"]), margin=None, source=None)
    first["candidates"] = [dict(c, length=None) for c in first["candidates"]]
    lines = [json.dumps(first)] + [json.dumps(i) for i in items[1:]]
    (dataset_copy / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    rec = _records(dataset_copy / "runs" / "random.jsonl")[0]
    odd = dict(rec, model="odd", prompt_tokens=None, best=["red", "blue"], scores=None)
    (dataset_copy / "runs" / "odd.jsonl").write_text(json.dumps(odd) + "\n")
    empty = tmp_path / "started.jsonl"
    empty.write_text("")  # an eval that has not written its first record yet
    s = served(dataset_copy, runs=[empty])
    for path in ("/", f"/item/{first['id']}", "/runs", "/api/runs", "/api/items", "/?source=auto"):
        status, body = s.get(path)
        assert status == 200, (path, body[-300:])
    assert first["id"] in _row_ids(s.get("/?source=auto")[1])


def test_items_that_ended_in_error_are_shown_as_errors_and_not_graded(dataset_copy, served):
    """A VLM run whose server failed for some items (records written by `vlmplan eval` against the
    test server on 127.0.0.1): the viewer counts them as errors, never as wrong answers."""
    from vlm_server import Ok, Status, VLMTestServer

    items = load_manifest(dataset_copy)
    failing = {i["instruction"] for i in items[:3]}

    def answers(n, body):
        text = json.dumps(body)
        return Status(401) if any(json.dumps(f)[1:-1] in text for f in failing) else Ok("Best: red")

    with VLMTestServer(respond=answers) as srv:
        evaluate(
            dataset_copy,
            dataset_copy / "runs" / "vlm.jsonl",
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
        )
    recs = _records(dataset_copy / "runs" / "vlm.jsonl")
    errors = {r["id"] for r in recs if r["error"]}
    assert errors and len(errors) < len(recs)
    s = served(dataset_copy)
    run = {r["label"]: r for r in s.json("/api/runs")}["test-vlm/single"]
    assert run["errors"] == len(errors) and run["answered"] == len(recs) - len(errors)
    assert run["overall"]["n"] == len(recs) - len(errors)  # errors are not graded
    assert run["overall"]["correct"] == sum(r["correct"] for r in recs)
    got = {i["id"] for i in s.json("/api/items?run=test-vlm/single&outcome=error")["items"]}
    assert got == errors
    wrong = {i["id"] for i in s.json("/api/items?run=test-vlm/single&outcome=wrong")["items"]}
    assert not wrong & errors
    assert "items ended in error" in s.get("/runs")[1]
