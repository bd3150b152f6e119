"""The binding's typed API: frozen settings validated once in Rust, RunResult and PlanStatus from
``_core.plan``, and ``vlmplan.sample`` taking settings objects as well as dicts of overrides."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

import vlmplan
from conftest import unreachable_problem
from vlmplan import _core
from vlmplan.errors import SettingsError

BiRrtSettings, PrmSettings, PlanStatus = _core.BiRrtSettings, _core.PrmSettings, _core.PlanStatus


# ------------------------------------------------------------------ settings


@pytest.mark.parametrize("cls", [BiRrtSettings, PrmSettings])
def test_settings_are_frozen_values(cls):
    s = cls()
    field = next(iter(s.to_dict()))
    with pytest.raises(AttributeError):
        setattr(s, field, 1)
    assert cls(**s.to_dict()) == s and hash(cls(**s.to_dict())) == hash(s)
    assert pickle.loads(pickle.dumps(s)) == s
    assert copy.deepcopy(s) == s
    assert eval(repr(s), {cls.__name__: cls}) == s
    assert len({s, cls(**s.to_dict())}) == 1


def test_replace_changes_one_field_and_validates_it():
    s = vlmplan.NAVIGATION_SETTINGS.birrt
    t = s.replace(step_size=0.25)
    assert t.step_size == 0.25 and s.step_size == 0.5
    assert {k: v for k, v in t.to_dict().items() if k != "step_size"} == {
        k: v for k, v in s.to_dict().items() if k != "step_size"
    }
    assert t != s
    with pytest.raises(SettingsError, match=r"birrt\.step_size must be positive, got -1"):
        s.replace(step_size=-1)
    with pytest.raises(SettingsError, match="birrt has no setting 'samples'; known: step_size"):
        s.replace(samples=3)
    with pytest.raises(SettingsError, match=r"prm\.k_neighbors must be an integer between 1 and 2\*\*63, got True"):
        PrmSettings(k_neighbors=True)
    with pytest.raises(SettingsError, match=r"prm\.time_limit must be finite, got inf"):
        PrmSettings(time_limit=math.inf)


def test_time_limit_none_means_no_limit_and_max_samples_holds_one_batch():
    assert BiRrtSettings(time_limit=None).time_limit is None
    assert PrmSettings(time_limit=2.5).time_limit == 2.5
    assert PrmSettings(samples=500, max_samples=100).max_samples == 500
    assert vlmplan.NAVIGATION_SETTINGS.prm.replace(samples=5000).max_samples == 5000


def test_task_defaults_are_typed_settings():
    for settings in (vlmplan.NAVIGATION_SETTINGS, vlmplan.ARM_SETTINGS):
        assert isinstance(settings, vlmplan.PlannerSettings)
        assert isinstance(settings.birrt, BiRrtSettings) and isinstance(settings.prm, PrmSettings)
    assert vlmplan.BiRrtSettings is BiRrtSettings and vlmplan.PrmSettings is PrmSettings
    assert vlmplan.NAVIGATION_SETTINGS.birrt.step_size == 0.5
    assert vlmplan.ARM_SETTINGS.birrt.time_limit == 10.0
    with pytest.raises(SettingsError, match="birrt must be a BiRrtSettings"):
        vlmplan.PlannerSettings(birrt={"step_size": 1.0})  # type: ignore[arg-type]


def test_sample_takes_a_settings_object_or_a_dict_of_overrides(nav_problem):
    by_dict = vlmplan.sample(nav_problem, n=6, seed=3, birrt={"step_size": 0.3}, prm={"samples": 150})
    by_object = vlmplan.sample(
        nav_problem,
        n=6,
        seed=3,
        birrt=vlmplan.NAVIGATION_SETTINGS.birrt.replace(step_size=0.3),
        prm=vlmplan.NAVIGATION_SETTINGS.prm.replace(samples=150),
    )
    default = vlmplan.sample(nav_problem, n=6, seed=3)
    assert len(by_dict) == len(by_object) == 6
    for a, b in zip(by_dict, by_object):
        np.testing.assert_array_equal(a.path, b.path)
    assert any(not np.array_equal(a.path, b.path) for a, b in zip(by_dict, default))
    with pytest.raises(SettingsError, match="birrt must be a BiRrtSettings or a mapping of overrides, got 5"):
        vlmplan.sample(nav_problem, n=2, birrt=5)  # type: ignore[arg-type]
    with pytest.raises(SettingsError, match="prm must be a PrmSettings or a mapping"):
        vlmplan.sample(nav_problem, n=2, prm=BiRrtSettings())  # type: ignore[arg-type]


# ------------------------------------------------------------------ results


def test_plan_returns_run_results_in_run_order(nav_problem):
    p = nav_problem
    runs = ["birrt", "prm:circular", "prm"]
    results = _core.plan(p.world, list(p.start), list(p.goal), runs, seed=5, threads=1)
    assert [type(r) for r in results] == [_core.RunResult] * 3
    assert [r.index for r in results] == [0, 1, 2] and [r.run for r in results] == runs
    assert [(r.planner, r.cost_name) for r in results] == [
        ("birrt", "length"),
        ("prm", "circular"),
        ("prm", "shortest"),
    ]
    assert len({r.seed for r in results}) == 3
    for r in results:
        assert r.status is PlanStatus.SOLVED and r.status == PlanStatus.SOLVED
        assert r.path.dtype == np.float64 and r.path.shape[1] == 2 and len(r.path) >= 2
        np.testing.assert_array_equal(r.path[0], p.start)
        np.testing.assert_array_equal(r.path[-1], p.goal)
        assert r.length == pytest.approx(float(np.linalg.norm(np.diff(r.path, axis=0), axis=1).sum()))
        assert r.iterations > 0 and r.seconds >= 0 and math.isfinite(r.cost)
    again = _core.plan(p.world, list(p.start), list(p.goal), runs, seed=5, threads=2)
    for a, b in zip(results, again):
        np.testing.assert_array_equal(a.path, b.path)


def test_failed_runs_have_a_status_and_no_path():
    p = unreachable_problem()
    results = _core.plan(
        p.world,
        list(p.start),
        list(p.goal),
        ["birrt", "prm"],
        birrt=BiRrtSettings(max_iterations=50),
        prm=PrmSettings(samples=20, max_samples=40),
    )
    for r in results:
        assert r.status is PlanStatus.LIMIT_REACHED, r
        assert r.path.shape == (0, 2) and r.length == 0.0 and math.isnan(r.cost)
    assert results[0].iterations == 50


def test_plan_status_is_an_enum_like_value():
    members = [PlanStatus.SOLVED, PlanStatus.TIMEOUT, PlanStatus.LIMIT_REACHED, PlanStatus.CANCELLED]
    assert [m.value for m in members] == ["solved", "timeout", "limit_reached", "cancelled"]
    assert [m.name for m in members] == ["SOLVED", "TIMEOUT", "LIMIT_REACHED", "CANCELLED"]
    assert [str(m) for m in members] == [m.value for m in members]
    assert len(set(members)) == 4 and PlanStatus.SOLVED != PlanStatus.TIMEOUT
    for m in members:
        assert pickle.loads(pickle.dumps(m)) is m


def test_failed_run_status_is_the_record_string():
    c = vlmplan.sample(unreachable_problem(), n=2, birrt={"max_iterations": 30}, prm={"samples": 20, "max_samples": 20})
    assert [f.status for f in c.failed] == ["limit_reached", "limit_reached"]
