"""The parameter model: every parameter defined once, and everything derived from it (the
objects' fields, the case-file tables, the JSON schema, the error records)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import fiberrs
import numpy as np
import pytest
from cases import FAST
from fiberrs import _core, catalog, params
from fiberrs.config import config_from_objects, parse_case_toml, template
from fiberrs.errors import ConfigError, ErrorRecord
from fiberrs.schema import (
    CASE_KEYS,
    CASE_SHARED_KEYS,
    CASE_TABLES,
    CaseFile,
    case_file_from_dict,
    json_schema,
)

SRC = Path(fiberrs.__file__).parent


def test_case_fields_are_the_parameters() -> None:
    """Each Case field is a parameter with that name, the same default, and a case-file key."""
    ps = params.model_params(fiberrs.Case)
    names = [f.name for f in dataclasses.fields(fiberrs.Case)]
    assert names == list(ps)
    case = fiberrs.Case()
    for name, p in ps.items():
        assert getattr(case, name) == p.default, name
        table, key = CASE_KEYS.get(name) or CASE_SHARED_KEYS[name]
        if not key:  # a whole table shared with scenes ([flow], [wall]): the object itself
            continue
        ann = CaseFile.model_fields[table].annotation  # ``X | None``, or ``X`` for [solver]
        model = getattr(ann, "__args__", (ann,))[0]
        assert model.model_fields[key].default == p.default, name
        assert model.model_fields[key].description == p.description()


def test_rust_defaults_are_the_python_defaults() -> None:
    """The contact-law and viscosity defaults come from the Rust ``impl Default``."""
    rust = _core.defaults()
    scene = fiberrs.Scene([fiberrs.Fiber(np.eye(3), 0.1, 1.0)])
    for key in ("viscosity", "repulsion_strength", "cutoff_factor", "min_index_gap"):
        assert getattr(scene, key) == rust[key], key
    assert scene.fiber_fiber_repulsion is rust["fiber_fiber_repulsion"]
    case = fiberrs.Case()
    assert case.repulsion_ratio == rust["repulsion_strength"]
    assert case.cutoff_factor == rust["cutoff_factor"]


def test_every_parameter_has_unit_doc_and_schema_entry() -> None:
    schema = json_schema()
    defs = schema["$defs"]
    for name, p in params.ALL_PARAMS.items():
        assert p.doc and p.unit is not None, name
    fiber = defs["FiberTable"]["properties"]["Be"]
    assert fiber["unit"] == "1" and fiber["range"] == "> 0" and fiber["default"] == 100.0
    assert "W L^3 / EI" in fiber["description"]
    rings = defs["ObstacleTable"]["properties"]["n_rings"]
    assert rings["range"].startswith("an odd integer")
    assert defs["RunTable"]["properties"]["t_end"]["unit"] == "time"


def test_toml_comments_come_from_the_parameters() -> None:
    text = template("paper-like")
    line = next(ln for ln in text.splitlines() if ln.startswith("Be = "))
    assert params.BE.description() in line


@pytest.mark.parametrize(
    ("kwargs", "record"),
    [
        ({"Be": -3}, ErrorRecord("Be", "must be > 0", -3, True)),
        ({"n_rings": 2}, ErrorRecord("n_rings", params.ODD.text, 2, True)),
        ({"ds_over_C": 0.4}, ErrorRecord("ds_over_C", params.DS_OVER_C.text, 0.4, True)),
        ({"xi": True}, ErrorRecord("xi", "must be a number", True, True)),
    ],
)
def test_case_errors_are_structured_records(kwargs: dict, record: ErrorRecord) -> None:
    with pytest.raises(ConfigError) as info:
        fiberrs.Case(**kwargs)
    assert info.value.records == [record]
    assert isinstance(info.value, fiberrs.FiberrsError) and isinstance(info.value, ValueError)


def test_case_and_file_share_ranges() -> None:
    """The drift the parameter model fixes: a range accepted by one layer and refused by
    another. ds_over_C in (1/3, 0.5] used to pass Case and [obstacle] but not the geometry."""
    with pytest.raises(ConfigError, match=r"ds_over_C: must be in \(0, 1/3\]"):
        fiberrs.Case(ds_over_C=0.4)
    cf = config_from_objects(fiberrs.Case(**FAST), t_end=1.0, n_frames=2)
    text = cf.to_toml().replace("ds_over_C = 0.05", "ds_over_C = 0.4")
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text)
    assert info.value.keys() == ["obstacle.ds_over_C"]


def test_file_errors_are_keyed_by_table() -> None:
    cf = config_from_objects(fiberrs.Case(**FAST), t_end=1.0, n_frames=2)
    text = cf.to_toml().replace("Be = 50.0", "Be = -3.0")
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text)
    assert info.value.records == [ErrorRecord("fiber.Be", "must be > 0", -3.0, True)]


def test_validate_does_not_integrate(monkeypatch: pytest.MonkeyPatch) -> None:
    """Checking a file's geometry uses a straight fiber; no equilibrium shape is computed."""
    import fiberrs.model.equilibrium as simulation

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("validation integrated an ODE")

    monkeypatch.setattr(simulation, "equilibrium_shape", forbidden)
    parse_case_toml(template("set1-gliding"), check=True)
    with pytest.raises(ConfigError, match="checked with a straight fiber"):
        parse_case_toml(
            template("set1-gliding").replace("Dy_over_L = 1.75", "Dy_over_L = 0.0"), check=True
        )


def test_deprecated_spellings_still_work() -> None:
    with pytest.warns(DeprecationWarning, match="with_obstacle"):
        case = fiberrs.Case(obstacle=False)
    assert case.with_obstacle is False and case.obstacles() == []
    with pytest.warns(DeprecationWarning):
        assert case.obstacle is False
    with pytest.raises(ConfigError, match="not both"), pytest.warns(DeprecationWarning):
        fiberrs.Case(obstacle=False, with_obstacle=True)


def test_scene_fiber_theta_and_deprecated_angle_agree() -> None:
    base = {"n_beads": 5, "radius": 0.1, "bending_modulus": 1.0}
    data = {"scene": {}, "run": {"t_end": 1.0}}
    new = CaseFile.model_validate({**data, "fibers": [{**base, "theta": 0.0}]}).to_scene()
    old = CaseFile.model_validate({**data, "fibers": [{**base, "angle": -90.0}]}).to_scene()
    np.testing.assert_allclose(new.initial_positions, old.initial_positions, atol=1e-15)
    # theta = 0 is vertical (from -y), the default pi/2 horizontal
    r = new.initial_positions
    assert np.ptp(r[:, 0]) < 1e-15 and np.ptp(r[:, 1]) == pytest.approx(0.8)


def test_catalog_cases_build_and_match_templates() -> None:
    for name, entry in catalog.CASES.items():
        cf = entry.case_file()
        assert cf.meta.name == name
        if entry.scene is None:
            assert cf.to_case().parameters() == catalog.case(name).parameters()
    with pytest.raises(ConfigError, match="unknown named case"):
        catalog.case("nope")
    assert catalog.paper_n_beads(2.0) == 127


def test_no_parameter_default_written_twice() -> None:
    """The defaults of the contact law and the solver appear as literals only in params.py
    (the Rust ones only in Rust): a copy elsewhere in the package is a drift waiting to
    happen."""
    patterns = {
        "cutoff_factor": re.compile(r"cutoff_factor[^\n=]*=\s*1\.1\b"),
        "min_index_gap": re.compile(r"min_index_gap[^\n=]*=\s*2\b"),
        "repulsion": re.compile(r"repulsion_(strength|ratio)[^\n=]*=\s*4(\.0)?\b"),
        "rtol": re.compile(r"(?i)rtol[^\n=]*=\s*1e-6\b"),
        "atol": re.compile(r"(?i)atol[^\n=]*=\s*1e-8\b"),
        "n_frames": re.compile(r"n_frames[^\n=]*=\s*201\b"),
        "ds_over_C range": re.compile(r"0\.5\]"),
    }
    offenders = []
    for path in sorted(SRC.glob("*.py")):
        if path.name == "params.py":
            continue
        text = path.read_text()
        for what, pat in patterns.items():
            if pat.search(text):
                offenders.append(f"{path.name}: {what}")
    assert offenders == []


def test_case_tables_cover_case_exactly() -> None:
    names = [p.name for ps in CASE_TABLES.values() for p in ps]
    assert sorted([*names, *CASE_SHARED_KEYS]) == sorted(params.model_params(fiberrs.Case))


def test_renamed_toml_keys_are_read_as_their_replacements() -> None:
    base = {
        "scene": {},
        "run": {"t_end": 1.0},
        "fibers": [{"n_beads": 8, "radius": 0.05, "bending_modulus": 1.0, "center": [0.0, 3.0]}],
    }
    old = {"type": "conformal", "width": 1.0, "bead_radius": 0.05, "touching": True}
    new = {"type": "conformal", "width": 1.0, "bead_radius": 0.05, "touching_beads": True}
    a = CaseFile.model_validate({**base, "obstacles": [old]}).to_scene()
    b = CaseFile.model_validate({**base, "obstacles": [new]}).to_scene()
    np.testing.assert_array_equal(a.obstacle_positions, b.obstacle_positions)
    lat = {"type": "lattice", "width": 0.5, "bead_radius": 0.03}
    c = CaseFile.model_validate({**base, "obstacles": [{**lat, "spacing": 1.0}]}).to_scene()
    d = CaseFile.model_validate({**base, "obstacles": [{**lat, "center_distance": 1.0}]})
    np.testing.assert_array_equal(c.obstacle_positions, d.to_scene().obstacle_positions)
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.touching: give touching_beads"):
        case_file_from_dict({**base, "obstacles": [{**new, "touching": True}]})
