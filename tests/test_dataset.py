"""Dataset regeneration (`vlmplan.dataset`): composition, balanced true colours, determinism across
executors, resume after a kill, human annotations and config errors — on a tiny config."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from vlmplan import VlmplanError
from vlmplan.dataset import DEFAULT_CONFIG, DatasetConfig, build, load_manifest
from vlmplan.errors import DatasetConfigError

#: Every layout, at small sizes; 14 navigation + 9 manipulation items (≈ 9 problems).
TINY = {
    "name": "tiny",
    "seed": 3,
    "n_candidates": 24,
    "k": 6,
    "quotas": {"navigation": {"proximity": 9, "style": 5}, "manipulation": {"proximity": 5, "style": 4}},
    "max_items_per_problem": 3,
    "layouts": ["single", "single_top", "multi", "gallery"],
    "width": 128,
    "height": 96,
    "gallery_width": 256,
    "gallery_frames": 2,
    # thumbnails this small cannot show every trail clearly; the visibility gate is tested at
    # full size (tests/test_showing.py)
    "min_visible": {"truth": 0.0, "rival": 0.0},
}


def _write_config(path: Path, cfg: dict) -> Path:
    path.write_text(json.dumps(cfg))
    return path


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "images").rglob("*.png"))}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny dataset built once, uninterrupted, on 2 worker processes."""
    out = tmp_path_factory.mktemp("tiny")
    manifest = build(TINY, out, executor="process", workers=2, progress=False)
    return out, manifest


def test_composition_and_schema(tiny):
    out, manifest = tiny
    items = load_manifest(manifest)
    comp = Counter((i["task"], i["preference_type"]) for i in items)
    assert comp == {
        ("navigation", "proximity"): 9,
        ("navigation", "style"): 5,
        ("manipulation", "proximity"): 5,
        ("manipulation", "style"): 4,
    }
    per_problem = Counter(i["problem_key"] for i in items)
    assert max(per_problem.values()) <= TINY["max_items_per_problem"]
    assert len({i["id"] for i in items}) == len(items)
    for i in items:
        assert i["colours"][i["truth_position"]] == i["truth_colour"]
        assert len(i["colours"]) == len(i["candidates"]) == len(i["scores"]) == 6
        # None: a trail the rule cannot credit at all (ranks below every value)
        best = max(range(6), key=lambda p: (i["scores"][p] is not None, i["scores"][p] or 0.0))
        assert best == i["truth_position"]  # the scores are in colour order too
        imgs = i["images"]
        assert len(imgs["multi"]) == 6
        for rel in [imgs["single"], imgs["single_top"], imgs["gallery"], *imgs["multi"]]:
            assert (out / rel).is_file()
    assert (out / "manifest.parquet").exists() or pytest.importorskip("pyarrow") is None


def test_true_colour_positions_are_balanced(tiny):
    items = load_manifest(tiny[1])
    for task in ("navigation", "manipulation"):
        counts = Counter(i["truth_position"] for i in items if i["task"] == task)
        per_pos = [counts.get(p, 0) for p in range(6)]
        assert max(per_pos) - min(per_pos) <= 1, (task, per_pos)


def test_manifest_loads_with_datasets(tiny):
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset("json", data_files=str(tiny[1]))["train"]
    assert ds.num_rows == len(load_manifest(tiny[1]))
    assert set(ds[0]["images"]) == {"single", "single_top", "multi", "gallery"}
    if (tiny[0] / "manifest.parquet").exists():
        pq = datasets.load_dataset("parquet", data_files=str(tiny[0] / "manifest.parquet"))["train"]
        assert pq["instruction"] == ds["instruction"]


def test_resume_after_kill_gives_the_same_dataset(tiny, tmp_path):
    ref_out, ref_manifest = tiny
    cfg = _write_config(tmp_path / "tiny.json", TINY)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vlmplan",
            "dataset",
            "build",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--executor",
            "serial",
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    items_dir = out / "records" / "items"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if items_dir.is_dir() and len(list(items_dir.glob("*.json"))) >= 2:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the build finished before it could be killed"
    assert not (out / "manifest.jsonl").exists()
    done_before = {p.name: p.stat().st_mtime_ns for p in items_dir.glob("*.json")}
    manifest = build(cfg, out, executor="serial", progress=False)
    stats = json.loads((out / "build_stats.json").read_text())
    assert stats["reused_renders"] >= len(done_before) >= 2
    for name, mtime in done_before.items():  # finished problems were not redone
        assert (items_dir / name).stat().st_mtime_ns == mtime
    assert manifest.read_bytes() == ref_manifest.read_bytes()
    assert _files(out) == _files(ref_out)
    # A finished build run again does nothing and writes the same manifest.
    build(cfg, out, executor="serial", progress=False)
    assert json.loads((out / "build_stats.json").read_text())["rendered"] == 0
    assert manifest.read_bytes() == ref_manifest.read_bytes()


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_die_with_a_killed_build(tmp_path):
    """A SIGKILLed build (only the main process: no chance to clean up) must not leave its pool
    workers running and writing records."""
    cfg = _write_config(tmp_path / "tiny.json", dict(TINY, quotas={"navigation": {"proximity": 60, "style": 30}}))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vlmplan",
            "dataset",
            "build",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--executor",
            "process",
            "--workers",
            "2",
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        workers: list[int] = []
        while time.monotonic() < deadline and proc.poll() is None:
            plans = out / "records" / "plan"
            if plans.is_dir() and any(plans.glob("*.json")) and len(_children(proc.pid)) >= 2:
                workers = _children(proc.pid)
                break
            time.sleep(0.05)
        assert proc.poll() is None and workers, "the build finished (or never started workers) before the kill"
        proc.send_signal(signal.SIGKILL)  # the main process only, not its group
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert not any(_alive(w) for w in workers), "pool workers outlived the killed build"
        snapshot = sorted(p.name for p in (out / "records").rglob("*.json"))
        time.sleep(1.5)
        assert sorted(p.name for p in (out / "records").rglob("*.json")) == snapshot  # nobody writes any more
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.filterwarnings("ignore")
def test_ray_executor_builds_the_same_dataset(tiny, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        manifest = build(TINY, tmp_path, executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert manifest.read_bytes() == tiny[1].read_bytes()


def test_human_annotations_override_and_extend(tmp_path):
    cfg = {
        **TINY,
        "quotas": {"navigation": {"proximity": 2, "style": 1}},
        "layouts": ["single"],
        "problems": ["two_room_flat/sofa_to_bed"],
    }
    plain = load_manifest(build(cfg, tmp_path / "plain", executor="serial", progress=False))
    first = plain[0]
    other = next(c for c in first["colours"] if c != first["truth_colour"])
    ann = tmp_path / "human.jsonl"
    ann.write_text(
        json.dumps({"problem_id": first["problem_id"], "instruction": first["instruction"], "colour": other})
        + "\n"
        + json.dumps(
            {"problem_id": first["problem_id"], "instruction": "Take the blue one.", "colour": first["colours"][1]}
        )
        + "\n"
    )
    cfg_path = _write_config(tmp_path / "cfg.json", {**cfg, "annotations": "human.jsonl"})
    items = load_manifest(build(cfg_path, tmp_path / "human", executor="serial", progress=False))
    assert len(items) == len(plain) + 1
    assert items[0]["truth_colour"] == other and items[0]["source"] == "human"
    assert items[0]["truth_position"] == first["colours"].index(other)
    # the new instruction is appended to its problem's items (other variants may follow)
    extra = [i for i in items if i["problem_id"] == first["problem_id"]][-1]
    assert extra["instruction"] == "Take the blue one." and extra["preference_type"] == "human"
    assert extra["truth_position"] == 1 and extra["preference"] is None
    ann.write_text(json.dumps({"problem_id": "nowhere@0", "instruction": "x", "colour": "red"}) + "\n")
    with pytest.raises(VlmplanError, match="nowhere@0"):
        build(cfg_path, tmp_path / "human2", executor="serial", progress=False)


@pytest.mark.parametrize(
    "change, field",
    [
        ({"colour_order": 1}, "colour_order"),
        ({"k": 1}, "'k'"),
        ({"k": 60}, "'k'"),
        ({"seed": -1}, "'seed'"),
        ({"seed": "zero"}, "'seed'"),
        ({"quotas": {"navigation": {"proximity": 2, "shape": 3}}}, "quotas.navigation"),
        ({"quotas": {"flying": {"style": 3}}}, "flying"),
        ({"quotas": {"navigation": {"style": -3}}}, "quotas.navigation.style"),
        ({"quotas": {"navigation": {"style": 0}}}, "'quotas'"),
        ({"layouts": ["single", "panorama"]}, "panorama"),
        ({"layouts": []}, "'layouts'"),
        ({"problems": ["two_room_flat/nowhere"]}, "two_room_flat/nowhere"),
        ({"jitter": {"position": -0.1}}, "jitter.position"),
        ({"jitter": {"yaw": 0.1}}, "yaw"),
        ({"width": 0}, "'width'"),
        ({"max_items_per_problem": 0}, "max_items_per_problem"),
    ],
)
def test_bad_configs_name_the_field(change, field):
    with pytest.raises(DatasetConfigError, match=field.replace(".", r"\.")):
        DatasetConfig.from_dict({**DEFAULT_CONFIG, **change})


def test_bad_config_files_and_dirs(tmp_path, capsys):
    with pytest.raises(DatasetConfigError, match="cannot read"):
        DatasetConfig.from_file(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"seed": 1,}')
    with pytest.raises(DatasetConfigError, match="not valid JSON"):
        DatasetConfig.from_file(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(DatasetConfigError, match="JSON object"):
        DatasetConfig.from_file(bad)
    arm_only = {**TINY, "problems": ["panda_desk/mug_to_book"]}
    with pytest.raises(DatasetConfigError, match="no navigation problem"):
        build(arm_only, tmp_path / "x", executor="serial", progress=False)
    with pytest.raises(VlmplanError, match="max_problems"):
        build(
            {**TINY, "quotas": {"navigation": {"style": 50}}, "max_problems": 2, "layouts": ["single"]},
            tmp_path / "y",
            executor="serial",
            progress=False,
        )
    # the error's advice works: a raised max_problems resumes the same directory (only a cap
    # changed, no problem or image), planning the new problems and keeping what was planned
    planned = {p.name: p.read_bytes() for p in (tmp_path / "y" / "records" / "plan").iterdir()}
    assert len(planned) == 2
    with pytest.raises(VlmplanError, match="max_problems=4"):
        build(
            {**TINY, "quotas": {"navigation": {"style": 50}}, "max_problems": 4, "layouts": ["single"]},
            tmp_path / "y",
            executor="serial",
            progress=False,
        )
    again = {p.name: p.read_bytes() for p in (tmp_path / "y" / "records" / "plan").iterdir()}
    assert len(again) == 4 and all(again[k] == v for k, v in planned.items())
    from vlmplan.cli import main

    argv = ["dataset", "build", "--out", str(tmp_path / "y"), "--executor", "serial", "--no-progress"]
    assert main([*argv, "--max-problems", "6"]) == 2  # the stored config, its cap raised
    assert "max_problems=6" in capsys.readouterr().err
    assert len(list((tmp_path / "y" / "records" / "plan").iterdir())) == 6
    with pytest.raises(VlmplanError, match="another config"):
        build(
            {**TINY, "seed": 4, "quotas": {"navigation": {"style": 50}}, "max_problems": 2, "layouts": ["single"]},
            tmp_path / "y",
            executor="serial",
            progress=False,
        )
    with pytest.raises(VlmplanError, match="executor"):
        build(TINY, tmp_path / "z", executor="threads")


def test_default_config_composition():
    cfg = DatasetConfig.default()
    assert cfg.quota("navigation") == {"proximity": 90, "style": 36}
    assert cfg.quota("manipulation") == {"proximity": 258, "style": 174}
    assert DatasetConfig.from_dict(cfg.to_dict()) == cfg


def test_cli_registration(tmp_path, capsys):
    from vlmplan.cli import build_parser, main

    parser = build_parser()
    args = parser.parse_args(["dataset", "build", "--out", str(tmp_path), "--executor", "serial", "--workers", "1"])
    assert args.config is None and args.executor == "serial" and args.workers == 1 and callable(args.func)
    bad = _write_config(tmp_path / "bad.json", {"sed": 1})
    assert main(["dataset", "build", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "unknown config field(s) ['sed']" in capsys.readouterr().err


def test_geometric_is_consistent_and_random_is_chance_on_a_built_dataset(tiny):
    """On generated data geometric must score 100% (it shares the ground truth's scores: a
    consistency check of the build, not a result) and random about 1/k."""
    from vlmplan.dataset import Dataset
    from vlmplan.scoring import GeometricScorer, RandomScorer

    out, manifest = tiny
    ds = Dataset(out)
    items = ds.items
    geo, rnd = GeometricScorer(), RandomScorer(seed=1)
    geo_hits = rnd_hits = 0
    for item in items:
        shown = ds.shown(item)
        a = geo.answer(shown, item.instruction)
        geo_hits += a.best == item.truth_colour
        rnd_hits += sum(rnd.answer(shown, item.instruction).best == item.truth_colour for _ in range(30))
    assert geo_hits == len(items)
    assert abs(rnd_hits / (30 * len(items)) - 1 / 6) < 0.05


CORRIDOR = {
    "name": "corridor",
    "bounds": [[0, 0], [8, 5]],
    "objects": [
        {"kind": "box", "label": "table", "center": [4.0, 2.5, 0.4], "size": [1.4, 0.9, 0.8]},
        {"kind": "cylinder", "label": "lamp", "center": [2.5, 3.8, 0.8], "radius": 0.2, "height": 1.6},
        {"kind": "box", "label": "sofa", "center": [5.5, 0.6, 0.4], "size": [1.8, 0.8, 0.8]},
        {"kind": "cylinder", "label": "plant", "center": [6.5, 2.8, 0.5], "radius": 0.25, "height": 1.0},
    ],
}


def test_a_dataset_on_the_users_own_scene(tmp_path):
    (tmp_path / "corridor.json").write_text(json.dumps(CORRIDOR))
    spec = {
        "name": "corridor/a_to_b",
        "scene_file": "corridor.json",
        "start": [1.0, 1.0],
        "goal": [7.0, 4.0],
        "robot_radius": 0.25,
    }
    cfg = {
        "name": "mine",
        "seed": 1,
        "k": 4,
        "n_candidates": 16,
        "layouts": ["single"],
        "width": 320,
        "height": 240,
        "quotas": {"navigation": {"proximity": 2, "style": 1}},
        "problems": [spec],
        "min_visible": {"truth": 0.5, "rival": 0.3},
    }
    path = _write_config(tmp_path / "cfg.json", cfg)
    manifest = build(path, tmp_path / "out", executor="serial", progress=False)
    items = load_manifest(manifest)
    assert len(items) == 3 and {i["scene"] for i in items} == {"corridor"}
    assert all(i["problem_id"].startswith("corridor/a_to_b@") for i in items)
    stored = json.loads((tmp_path / "out" / "config.json").read_text())
    assert stored["problems"][0]["scene"]["name"] == "corridor"  # the scene itself, not a path to it
    # the same problem, given badly, is one clear error naming the entry
    bad = [
        (dict(spec, start=[4.0, 2.5]), "start .* is in collision with table"),
        (dict(spec, goal=[9.0, 4.0]), "goal .* is out of bounds"),
        ({k: v for k, v in spec.items() if k != "goal"}, "needs 'goal'"),
        (dict(spec, colour="red"), "unknown fields \\['colour'\\]"),
        (dict(spec, scene_file="nowhere.json"), "cannot read scene file"),
        (dict(spec, task="flying"), "task must be one of"),
        ("two_room_flat/nowhere", "no built-in problem"),
    ]
    for problem, message in bad:
        with pytest.raises(DatasetConfigError, match=r"problems\[0\].*" + message):
            DatasetConfig.from_dict(dict(cfg, problems=[problem]), base_dir=str(tmp_path))


def test_audit_rechecks_every_item_and_flags_a_wrong_truth(tiny, tmp_path, capsys):
    import shutil

    from vlmplan.cli import main
    from vlmplan.dataset.audit import read_flags

    out = tmp_path / "ds"
    shutil.copytree(tiny[0], out)
    assert main(["dataset", "audit", str(out)]) == 0
    summary = json.loads((out / "audit" / "audit.json").read_text())
    assert summary["items"] == len(load_manifest(out)) and summary["flagged"] == 0
    assert all(b["ok"] for b in summary["balance"].values())
    assert summary["rejections"] == json.loads((out / "build_stats.json").read_text())["rejections"]
    sheet = (out / "audit" / "contact_sheet.html").read_text()
    assert sheet.count('class="item"') == min(40, summary["items"]) and "truth:" in sheet
    # a truth moved to another colour (as a careless edit would) is flagged by the rule check
    items = load_manifest(out)
    bad = dict(items[0])
    bad["truth_position"] = (bad["truth_position"] + 1) % len(bad["colours"])
    bad["truth_colour"] = bad["colours"][bad["truth_position"]]
    (out / "manifest.jsonl").write_text("\n".join(json.dumps(i) for i in [bad, *items[1:]]) + "\n")
    capsys.readouterr()
    assert main(["dataset", "audit", str(out)]) == 1
    assert "1 flagged" in capsys.readouterr().out
    assert {i: f for i, f in read_flags(out).items() if f} == {bad["id"]: ["rule"]}


# ------------------------------------------------------------------ storage URLs, Hub export
def _storage_files(url: str) -> dict[str, bytes]:
    from vlmplan.dataset.storage import Storage

    st = Storage(url)
    return {
        rel: st.read_bytes(rel)
        for rel in st.files()
        if not rel.startswith("records/plan/") and rel != "build_stats.json"
    }


def _local_files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and "records/plan" not in p.as_posix() and p.name != "build_stats.json"
    }


def test_a_build_to_an_fsspec_url_equals_the_local_one_and_resumes(tiny):
    """memory:// is reachable from this process only: the pool's workers return their files and
    the driver writes them; a build that lost records redoes exactly those."""
    fsspec = pytest.importorskip("fsspec")
    from vlmplan.dataset.storage import Storage

    url = "memory://vlmplan-test/tiny"
    manifest = build(TINY, url, executor="process", workers=2, progress=False)
    assert manifest == f"{url}/manifest.jsonl"
    st = Storage(url)
    stats = st.read_json("build_stats.json")
    assert stats["write_from"] == "driver"
    assert _storage_files(url) == _local_files(tiny[0])
    # lose two problems' item records and one of their images: resume redoes those two only
    fs = fsspec.filesystem("memory")
    items = sorted(r for r in st.files("records/items"))
    for rel in items[:2]:
        fs.rm(f"/vlmplan-test/tiny/{rel}")
    fs.rm(f"/vlmplan-test/tiny/images/{Path(items[0]).stem}/single.png")
    build(TINY, url, executor="serial", progress=False)
    stats = st.read_json("build_stats.json")
    assert stats["rendered"] == 2 and stats["planned"] == 0
    assert _storage_files(url) == _local_files(tiny[0])
    fs.rm("/vlmplan-test", recursive=True)


def test_bad_outputs_are_one_line(tmp_path, capsys):
    from vlmplan.cli import main

    cases = [
        (["dataset", "build", "--out", "nosuchproto://x/ds"], "unknown storage protocol 'nosuchproto'"),
        (["dataset", "build", "--out", "memory://x/ds", "--write-from", "workers"], "only this process can reach"),
        (
            ["dataset", "build", "--out", str(tmp_path), "--ray-address", "127.0.0.1:6379", "--executor", "serial"],
            "a Ray address is for executor 'ray'",
        ),
    ]
    for argv, text in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], (argv, err)


def test_export_hub_shards_load_back_with_datasets(tiny, tmp_path, monkeypatch, capsys):
    datasets = pytest.importorskip("datasets")
    import yaml
    from PIL import Image as PILImage

    from vlmplan.cli import main
    from vlmplan.dataset import Dataset
    from vlmplan.export import base_problem

    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    out = tmp_path / "hub"
    assert main(["dataset", "export-hub", str(tiny[0]), str(out), "--shard-items", "4"]) == 0
    assert "parquet shard(s)" in capsys.readouterr().out
    card = (out / "README.md").read_text()
    meta = yaml.safe_load(card.split("---")[1])
    assert meta["license"] == "apache-2.0"
    assert [c["config_name"] for c in meta["configs"]] == ["navigation", "manipulation"]
    feats = {f["name"]: f for f in meta["dataset_info"][0]["features"]}
    assert feats["image_single"]["dtype"] == "image" and feats["image_multi"]["list"] == "image"
    assert "Differences from the study" in card and "How it was generated" in card
    ds = Dataset(tiny[0])
    by_id = {i.id: i for i in ds}
    seen_bases: dict[str, str] = {}
    for task in ("navigation", "manipulation"):
        loaded = datasets.load_dataset(str(out), task)
        assert set(loaded) == {"train", "test"}
        sizes = {
            s["name"]: s["num_examples"]
            for s in next(i for i in meta["dataset_info"] if i["config_name"] == task)["splits"]
        }
        for split in ("train", "test"):
            rows = loaded[split]
            assert rows.num_rows == sizes[split]
            for row in rows:
                item = by_id[row["id"]]
                # the embedded images are the dataset's own PNG files, decoded to PIL
                assert row["image_single"].size == (TINY["width"], TINY["height"])
                assert row["image_single"].format == "PNG"
                assert row["image_single"].tobytes() == PILImage.open(ds.root / item.images.single).tobytes()
                assert len(row["image_multi"]) == 6
                assert row["truth_colour"] == item.truth_colour and row["instruction"] == item.instruction
                assert len(row["trails"]) == 6 and len(row["trails"][0][0]) == (2 if task == "navigation" else 3)
                b = base_problem(item)
                assert seen_bases.setdefault(b, split) == split, f"{b} in both splits"
        test_types = Counter(r["preference_type"] for r in loaded["test"])
        assert test_types["proximity"] == test_types["style"]
    # the shards load without the card too
    pq = datasets.load_dataset("parquet", data_files=str(out / "navigation" / "train-*.parquet"))["train"]
    assert type(pq[0]["image_gallery"]).__name__.endswith("ImageFile")
    # an existing OUT is refused in one line, nothing touched
    capsys.readouterr()  # (datasets' own progress bars)
    assert main(["dataset", "export-hub", str(tiny[0]), str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0]


def test_a_worker_runs_every_thread_pool_on_one_thread():
    """A build's worker leaves the parallelism to the executor: scikit-learn's OpenMP runtime and
    every BLAS run one thread (unlimited, K-means on 50 trails spun a second thread per worker)."""
    import subprocess
    import sys

    code = (
        "import json, threadpoolctl\n"
        "from vlmplan.dataset.tasks import init_worker\n"
        "init_worker()\n"
        "from vlmplan.cluster import cluster  # what the plan step imports\n"
        "import sklearn.cluster\n"
        "print(json.dumps([(i['internal_api'], i['num_threads']) for i in threadpoolctl.threadpool_info()]))\n"
    )
    env = {
        k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    }
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    pools = json.loads(out.stdout.strip().splitlines()[-1])
    assert any(api == "openmp" for api, _ in pools)  # scikit-learn's runtime is loaded and seen
    assert all(n == 1 for _, n in pools), pools


def test_images_drawn_on_the_plan_steps_backgrounds_equal_fresh_renders(tiny, tmp_path):
    """The render step draws on the backgrounds the plan step measured on (handed over by the
    driver); rendered afresh from the stored plan record (as a resumed build does) every image,
    geometry and item record is the same, byte for byte."""
    from vlmplan.dataset.config import DatasetConfig
    from vlmplan.dataset.tasks import render_task
    from vlmplan.records import PlanRecord

    out, _ = tiny
    cfg = DatasetConfig.from_dict(
        {k: v for k, v in json.loads((out / "config.json").read_text()).items() if k != "records_format"}
    )
    cfg_dict = cfg.to_dict()
    cfg_dict["annotations"] = None
    fresh = tmp_path / "fresh"
    items = sorted((out / "records" / "items").glob("*.json"))
    assert len(items) >= 4
    for path in items:
        done = json.loads(path.read_text())
        rec = PlanRecord.from_record(json.loads((out / "records" / "plan" / path.name).read_text()))
        render_task(cfg_dict, rec, done["order"], done["chosen"], str(fresh))  # no backgrounds given
        key = rec.key
        built = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted((out / "images" / key).iterdir())}
        again = {p.relative_to(fresh).as_posix(): p.read_bytes() for p in sorted((fresh / "images" / key).iterdir())}
        assert built == again, key
        assert (fresh / "records" / "items" / path.name).read_bytes() == path.read_bytes()


def _records(root: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((root / "records" / "plan").glob("*.json"))}


def test_problems_of_filled_quotas_are_not_shown_and_the_items_stay_the_same(tmp_path, monkeypatch):
    """A problem whose accepted preferences are all of types whose quota earlier problems filled
    is planned and judged but not shown (no cameras, no visibility; its truths rejected as
    'closed'); the manifest and images equal those of a build that shows every such problem.
    The lag is set to 0 here (the default, 64 positions, needs a longer build to matter)."""
    from vlmplan.dataset import stream

    cfg = dict(TINY, quotas={"navigation": {"proximity": 6, "style": 1}})
    builds = {}
    for lag in (10**6, 0):
        monkeypatch.setattr(stream, "CLOSED_LAG", lag)
        out = tmp_path / f"lag{lag}"
        builds[lag] = (out, build(cfg, out, executor="serial", progress=False))
    (never, never_m), (gated, gated_m) = builds[10**6], builds[0]
    assert gated_m.read_bytes() == never_m.read_bytes()
    assert _files(gated) == _files(never)
    old, new = _records(never), _records(gated)
    # a build keeps a window of plans ahead of its selection, which the lag limits: the problems
    # planned by both are compared
    assert set(new) <= set(old)
    closed = [k for k, r in new.items() if any(why.startswith("closed:") for _, why in r["rejected"])]
    assert closed, "no problem came after its only accepted type's quota was filled"
    for key in closed:
        r = new[key]
        assert r["cameras"] == {} and r["visibility"] == {} and r["truths"] == []
        assert all(why.startswith("closed: the style quota") for _, why in r["rejected"] if why.startswith("closed"))
        assert old[key]["cameras"], "the same problem was shown when no quota was known to be closed"
    # every other problem's record is the same
    assert {k: r for k, r in new.items() if k not in closed} == {k: old[k] for k in new if k not in closed}
    stats = json.loads((gated / "build_stats.json").read_text())
    assert any(k.startswith("closed (") for k in stats["rejections"]["navigation"])


def test_a_stream_of_unsolvable_problems_stops_the_build_with_the_reason():
    """An independent user's dataset of one unreachable goal planned on for ~30 minutes (every
    problem failing) before saying only that the quotas were not met."""
    from vlmplan.dataset import stream as st
    from vlmplan.records import PlanRecord

    cfg = DatasetConfig.from_dict(dict(DEFAULT_CONFIG))
    s = st.Stream(cfg, "navigation")

    def failed(j, status):
        s.next_select = j + 1
        assert s.select(cfg, PlanRecord(s.key(j), "navigation", j, f"p@{j}", "p", status)) is None

    for j in range(st.UNSOLVED_STOP - 1):
        failed(j, "only 3 candidates" if j % 2 else "no collision-free jitter")
        assert s.unsolvable() is None  # not yet: the first few may fail by chance
    failed(st.UNSOLVED_STOP - 1, "only 0 candidates")
    why = s.unsolvable()
    assert why is not None and f"none of the first {st.UNSOLVED_STOP} problems could be planned" in why
    assert "10 no collision-free jitter, 10 with too few candidates" in why and "reachable" in why
    # one problem that planned is enough to go on
    s2 = st.Stream(cfg, "navigation")
    s2.next_select = st.UNSOLVED_STOP + 5
    s2.unsolved = {"no collision-free jitter": st.UNSOLVED_STOP + 4}
    assert s2.unsolvable() is None
