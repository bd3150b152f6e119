"""Scene declaration, ids, JSON round trip and the built-in scenes / problems."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import vlmplan
from vlmplan import Box, Cylinder, Mesh, NavigationProblem, Scene, SceneError, Sphere, scenes

TETRA = [(0.0, 0.0, 0.0), (0.4, 0.0, 0.0), (0.0, 0.4, 0.0), (0.0, 0.0, 0.4)]


def sample_scene() -> Scene:
    """One object of every kind, a repeated label, an explicit id, a yaw, a colour, a non-obstacle."""
    return Scene(
        "flat",
        ((0.0, 0.0), (6.0, 5.0)),
        [
            Box("chair", (1.0, 1.0, 0.45), size=(0.45, 0.45, 0.9), yaw=0.3, color=(0.5, 0.4, 0.3, 1.0)),
            Box("chair", (2.0, 1.0, 0.45), size=(0.45, 0.45, 0.9)),
            Box("table", (3.0, 3.0, 0.38), size=(1.4, 0.8, 0.76), id="desk"),
            Cylinder("lamp", (5.0, 4.0, 0.8), radius=0.18, height=1.6),
            Sphere("ball", (1.0, 4.0, 0.2), radius=0.2),
            Mesh("rock", (4.5, 1.5, 0.1), vertices=TETRA, yaw=0.5),
            Box("rug", (3.0, 1.5, 0.005), size=(1.0, 1.0, 0.01), obstacle=False),
        ],
    )


# ------------------------------------------------------------------ declaration


def test_declaration_normalises_fields():
    s = sample_scene()
    assert s.name == "flat"
    assert s.bounds == ((0.0, 0.0), (6.0, 5.0))
    kinds = [o.kind for o in s.objects]
    assert kinds == ["box", "box", "box", "cylinder", "sphere", "mesh", "box"]
    chair = s.objects[0]
    assert chair.center == (1.0, 1.0, 0.45) and all(isinstance(v, float) for v in chair.center)
    assert chair.size == (0.45, 0.45, 0.9)
    assert chair.yaw == 0.3
    assert chair.color == (0.5, 0.4, 0.3, 1.0)
    assert s.object("lamp").radius == 0.18 and s.object("lamp").height == 1.6
    assert s.object("rock").vertices == TETRA
    assert s.object("rug").obstacle is False
    assert s.labels == ["ball", "chair", "lamp", "rock", "rug", "table"]


def test_core_objects_tuples():
    s = sample_scene()
    core = {t[0]: t for t in s.core_objects()}
    assert core["chair_1"] == ("chair_1", "chair", "box", [1.0, 1.0, 0.45], 0.3, [0.45, 0.45, 0.9], None, True)
    assert core["lamp"][2:7] == ("cylinder", [5.0, 4.0, 0.8], 0.0, [0.18, 1.6], None)
    assert core["ball"][5] == [0.2]
    assert core["rock"][5] == [] and core["rock"][6] == [list(v) for v in TETRA]
    assert core["rug"][7] is False


def test_repeated_labels_get_distinct_ids():
    s = sample_scene()
    assert [o.id for o in s.objects] == ["chair_1", "chair_2", "desk", "lamp", "ball", "rock", "rug"]
    # a label that occurs once keeps the label as its id; three chairs count up
    s3 = Scene("t", ((0, 0), (5, 5)), [Box("chair", (1, 1, 0.5)) for _ in range(3)] + [Box("sofa", (3, 3, 0.5))])
    assert [o.id for o in s3.objects] == ["chair_1", "chair_2", "chair_3", "sofa"]


def test_explicit_ids_are_kept_and_generated_ids_avoid_them():
    s = Scene(
        "t",
        ((0, 0), (5, 5)),
        [
            Box("chair", (1, 1, 0.5), id="chair_1"),
            Box("chair", (2, 1, 0.5)),
            Box("chair", (3, 1, 0.5)),
        ],
    )
    assert [o.id for o in s.objects] == ["chair_1", "chair_2", "chair_3"]
    # an explicit id equal to another object's label: the labelled object gets a numbered id
    s = Scene("t", ((0, 0), (5, 5)), [Box("chair", (1, 1, 0.5)), Box("stool", (2, 1, 0.5), id="chair")])
    assert [o.id for o in s.objects] == ["chair_1", "chair"]


def test_duplicate_ids_rejected():
    with pytest.raises(SceneError, match=r"unique.*'x'"):
        Scene("t", ((0, 0), (5, 5)), [Box("a", (1, 1, 0.5), id="x"), Box("b", (2, 1, 0.5), id="x")])


def test_object_lookup_by_id_and_label():
    s = sample_scene()
    assert s.object("desk").label == "table"
    assert s.object("table").id == "desk"  # the only table, by label
    assert s.object("chair_2").center == (2.0, 1.0, 0.45)
    with pytest.raises(SceneError, match=r"'chair' names 2 objects.*chair_1.*chair_2"):
        s.object("chair")
    with pytest.raises(SceneError, match=r"no object 'sofa'"):
        s.object("sofa")


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Box("b", (1, 1)), "center"),
        (lambda: Box("b", (1, 1, 1), size=(1, 0, 1)), "size"),
        (lambda: Box("b", (1, 1, 1), size=(1, 1)), "size"),
        (lambda: Box("b", (1, 1, math.nan)), "center"),
        (lambda: Box("b", (1, 1, 1), yaw=math.inf), "yaw"),
        (lambda: Box("b", (1, 1, 1), color=(1, 0, 0)), "color"),
        (lambda: Box("b", (1, 1, 1), color=(2, 0, 0, 1)), "color"),
        (lambda: Cylinder("c", (1, 1, 1), radius=-1), "radius"),
        (lambda: Cylinder("c", (1, 1, 1), height=0), "height"),
        (lambda: Sphere("s", (1, 1, 1), radius=0), "radius"),
        (lambda: Mesh("m", (1, 1, 1), vertices=TETRA[:3]), "vertices"),
        (lambda: Mesh("m", (1, 1, 1), vertices=[(0, 0), (1, 0), (0, 1), (1, 1)]), "vertices[0]"),
        (lambda: Box("", (1, 1, 1)), "label"),
    ],
)
def test_bad_object_fields_name_the_field(make, field):
    with pytest.raises(SceneError) as e:
        Scene("t", ((0, 0), (5, 5)), [Box("ok", (4, 4, 0.5)), make()])
    msg = str(e.value)
    assert "objects[1]" in msg and field in msg, msg


def test_an_object_wholly_off_the_floor_is_an_error_one_overhanging_it_is_not():
    # a wall along the edge that reaches past it, a lamp half over the edge, a rotated box
    # whose corner is still on the floor: all accepted
    Scene(
        "t",
        ((0, 0), (5, 5)),
        [
            Box("wall", (2.5, -0.05, 1), size=(5.2, 0.12, 2)),
            Cylinder("lamp", (5.1, 2, 0.5), radius=0.2, height=1),
            Box("crate", (5.5, 2, 0.5), size=(1.2, 1.2, 1), yaw=math.pi / 4),
        ],
    )
    # a typo in a centre (or in the bounds) leaves the object off the floor
    for obj in [Box("sofa", (15, 2, 0.4), size=(2, 1, 0.8)), Cylinder("lamp", (2, -3, 0.5), radius=0.2, height=1)]:
        where = rf"objects\[1\] \('{obj.label}'\) at .* wholly outside the floor bounds x 0..5, y 0..5"
        with pytest.raises(SceneError, match=where):
            Scene("t", ((0, 0), (5, 5)), [Box("ok", (4, 4, 0.5)), obj])


@pytest.mark.parametrize("bounds", [((0, 0), (0, 5)), ((0, 0), (5, -1)), ((0, 0),), ((0, 0), (1, math.nan)), "big"])
def test_bad_bounds(bounds):
    with pytest.raises(SceneError, match="bounds"):
        Scene("t", bounds)


def test_bad_scene_name_and_non_object():
    with pytest.raises(SceneError, match="name"):
        Scene("", ((0, 0), (1, 1)))
    with pytest.raises(SceneError, match=r"objects\[0\] must be a Box, Cylinder, Sphere or Mesh"):
        Scene("t", ((0, 0), (1, 1)), [("box", 1, 2)])  # type: ignore[list-item]


def test_scene_errors_are_value_errors():
    assert issubclass(SceneError, vlmplan.VlmplanError) and issubclass(SceneError, ValueError)


# ------------------------------------------------------------------ JSON


def _distance_table(scene: Scene, points: np.ndarray, radius: float = 0.25) -> list:
    w = NavigationProblem(scene, start=(0.5, 0.5), goal=(0.5, 0.5), robot_radius=radius).world
    return [(w.distances(p), w.collisions(p)) for p in points]


@pytest.mark.parametrize("make", [sample_scene, scenes.two_room_flat, scenes.panda_tabletop])
def test_json_round_trip(make):
    s = make()
    text = s.to_json()
    back = Scene.from_json(text)
    assert back.to_dict() == s.to_dict()
    assert back == s
    assert json.loads(text) == s.to_dict()
    assert Scene.from_json(s.to_json(indent=None)).to_dict() == s.to_dict()
    # the world built from the round-tripped scene is the same world
    lo, hi = np.array(s.bounds[0]) + 0.3, np.array(s.bounds[1]) - 0.3
    pts = np.random.default_rng(0).uniform(lo, hi, size=(300, 2))
    assert _distance_table(back, pts) == _distance_table(s, pts)


def test_json_round_trip_keeps_ids_labels_and_flags():
    back = Scene.from_json(sample_scene().to_json())
    assert [(o.id, o.label, o.obstacle) for o in back.objects] == [
        ("chair_1", "chair", True),
        ("chair_2", "chair", True),
        ("desk", "table", True),
        ("lamp", "lamp", True),
        ("ball", "ball", True),
        ("rock", "rock", True),
        ("rug", "rug", False),
    ]
    assert back.object("chair_1").color == (0.5, 0.4, 0.3, 1.0)
    assert back.object("rock").vertices == TETRA


def _mutated(fn) -> str:
    d = sample_scene().to_dict()
    fn(d)
    return json.dumps(d)


@pytest.mark.parametrize(
    "mutate, needles",
    [
        (lambda d: d["objects"][1].__setitem__("size", [1, -1, 1]), ["objects[1]", "size"]),
        (lambda d: d["objects"][1].__setitem__("size", [1, 1]), ["objects[1]", "size"]),
        (lambda d: d["objects"][1].__setitem__("size", "big"), ["objects[1]", "size"]),
        (lambda d: d["objects"][0].__setitem__("colour", [1, 0, 0, 1]), ["objects[0]", "unknown", "colour"]),
        (lambda d: d["objects"][3].__setitem__("size", [1, 1, 1]), ["objects[3]", "unknown", "size"]),
        (lambda d: d["objects"][2].__setitem__("kind", "cone"), ["objects[2].kind", "cone", "box", "cylinder"]),
        (lambda d: d["objects"][2].pop("kind"), ["objects[2].kind"]),
        (lambda d: d["objects"][4].pop("center"), ["objects[4]", "center"]),
        (lambda d: d["objects"][3].__setitem__("radius", 0), ["objects[3]", "radius"]),
        (lambda d: d["objects"][5].__setitem__("vertices", [[0, 0, 0]]), ["objects[5]", "vertices"]),
        (lambda d: d["objects"][5].__setitem__("vertices", 7), ["objects[5]", "vertices"]),
        (lambda d: d["objects"][0].__setitem__("yaw", "north"), ["objects[0]", "yaw"]),
        (lambda d: d["objects"][0].__setitem__("center", [1, None, 0]), ["objects[0]", "center"]),
        (lambda d: d["objects"].__setitem__(1, 5), ["objects[1]"]),
        (lambda d: d.__setitem__("objects", {}), ["objects", "list"]),
        (lambda d: d.pop("bounds"), ["bounds"]),
        (lambda d: d.pop("name"), ["name"]),
        (lambda d: d.__setitem__("bounds", [[0, 0], [0, 5]]), ["bounds"]),
    ],
)
def test_bad_json_names_the_field(mutate, needles):
    with pytest.raises(SceneError) as e:
        Scene.from_json(_mutated(mutate))
    msg = str(e.value)
    for needle in needles:
        assert needle in msg, (needle, msg)


@pytest.mark.parametrize(
    "text, needle", [("{not json", "not valid JSON"), ("[1, 2]", "JSON object"), ("", "not valid JSON")]
)
def test_not_a_scene_json(text, needle):
    with pytest.raises(SceneError, match=needle):
        Scene.from_json(text)


def test_unknown_top_level_field_rejected():
    text = json.dumps(
        {"name": "x", "bounds": [[0, 0], [5, 5]], "object": [{"kind": "box", "label": "a", "center": [1, 1, 0.5]}]}
    )
    with pytest.raises(SceneError, match="object"):
        Scene.from_json(text)


def test_bad_color_type_names_the_field():
    with pytest.raises(SceneError, match=r"objects\[0\].*color"):
        Scene.from_json(_mutated(lambda d: d["objects"][0].__setitem__("color", 5)))


def test_non_string_id_rejected():
    with pytest.raises(SceneError, match="id"):
        Scene.from_json(_mutated(lambda d: d["objects"][0].__setitem__("id", 5)))


# ------------------------------------------------------------------ built-in scenes and problems


def test_builtin_scene_names_and_load():
    names = scenes.names()
    assert names == sorted(names) and {"panda_tabletop", "two_room_flat"} <= set(names)
    nav = [n for n in names if not n.startswith("panda_")]
    assert len(nav) >= 5 and len(names) - len(nav) >= 3
    flat = scenes.load("two_room_flat")
    assert isinstance(flat, Scene) and flat.name == "two_room_flat"
    ids = [o.id for o in flat.objects]
    assert len(ids) == len(set(ids))
    assert {"table", "sofa", "bed", "chair_1", "chair_2", "fridge"} <= set(ids)
    assert flat.object("rug").obstacle is False
    # a fresh copy each call: mutating one does not change the next
    flat.objects.clear()
    assert len(scenes.load("two_room_flat").objects) == len(ids)
    table = scenes.load("panda_tabletop")
    assert {o.kind for o in table.objects} == {"box", "cylinder", "sphere", "mesh"}


def test_builtin_problems():
    names = scenes.problem_names()
    assert names == sorted(names)
    assert {"two_room_flat/sofa_to_bed", "two_room_flat/fridge_to_tv", "panda_tabletop/left_to_right"} <= set(names)
    for name in names:
        p = scenes.problem(name)
        assert p.scene.name == name.split("/")[0]
        assert p.world.is_free(list(p.start)) and p.world.is_free(list(p.goal)), name
    nav = scenes.problem("two_room_flat/sofa_to_bed")
    assert isinstance(nav, vlmplan.NavigationProblem) and nav.start == (1.0, 3.6) and nav.goal == (8.5, 5.0)
    arm = scenes.problem("panda_tabletop/left_to_right")
    assert isinstance(arm, vlmplan.ArmProblem) and len(arm.start) == 7 and arm.world.dof == 7


def test_unknown_builtin_names():
    with pytest.raises(SceneError, match=r"no built-in scene 'kitchen'.*two_room_flat"):
        scenes.load("kitchen")
    with pytest.raises(SceneError, match=r"no built-in problem 'two_room_flat/nowhere'.*sofa_to_bed"):
        scenes.problem("two_room_flat/nowhere")


def test_load_file(tmp_path):
    path = tmp_path / "my_flat.json"
    path.write_text(sample_scene().to_json())
    s = scenes.load_file(path)
    assert s.to_dict() == sample_scene().to_dict()
    assert scenes.load_file(str(path)).to_dict() == s.to_dict()


def test_load_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.json"
    with pytest.raises(SceneError, match=r"cannot read scene file .*missing\.json"):
        scenes.load_file(missing)
    broken = tmp_path / "broken.json"
    broken.write_text('{"name": "x", "bounds": ')
    with pytest.raises(SceneError, match=r"scene file .*broken\.json is not valid JSON"):
        scenes.load_file(broken)
    bad = tmp_path / "bad_size.json"
    bad.write_text(_mutated(lambda d: d["objects"][1].__setitem__("size", [1, 0, 1])))
    with pytest.raises(SceneError) as e:
        scenes.load_file(bad)
    assert "bad_size.json" in str(e.value) and "objects[1]" in str(e.value) and "size" in str(e.value)
