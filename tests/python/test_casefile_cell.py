"""Periodic cells in case files, sweeps and the CLI (SPEC §12, issue 31 item 2): the ``[cell]``
table of a case file and a scene file (each kind, the round trip through TOML, errors named
``cell.<key>``), sweep axes over cell keys (``cell.row_shift``, ``ewald_tolerance``) and a
short ``fiberrs run`` of a case file with ``[cell]``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fiberrs import Case, Cell, Fiber, Scene, UniformFlow, Wall
from fiberrs.casefile.config import (
    ConfigError,
    case_file_from_dict,
    config_from_objects,
    dump_case_toml,
    parse_case_toml,
    template,
)
from fiberrs.casefile.schema import reference_rows, shared_table_parameters
from fiberrs.sweep.spec import SweepSpec, base_config, expand_grid, load_sweep_toml
from support import cli as fiberrs

#: The smallest fiber a Case allows, free (no obstacle), straight: the quickest run there is.
FIBER = {"n_beads": 3, "Be": 100.0, "Dx_over_L": 0.0, "Dy_over_L": 0.5, "initial_shape": "straight"}
CELLS: dict[str, tuple[dict[str, Any], Cell]] = {
    "dld": (
        {"kind": "dld", "spacing": 3.0, "row_shift": 0.1, "depth": 0.75},
        Cell.dld(spacing=3.0, row_shift=0.1, depth=0.75),
    ),
    "sorting": (
        {"kind": "sorting", "center_distance": 2.5, "depth": 1.0},
        Cell.sorting(center_distance=2.5, depth=1.0),
    ),
    "cubic": ({"kind": "cubic", "side": 2}, Cell.cubic(2.0)),
    "box": ({"kind": "box", "lengths": [2.0, 3.0, 4]}, Cell.box(2.0, 3.0, 4.0)),
    "vectors": (
        {"vectors": [[3.0, 0.0, 0.0], [0.5, 3.0, 0.0], [0.0, 0.25, 2.0]]},
        Cell([[3.0, 0.0, 0.0], [0.5, 3.0, 0.0], [0.0, 0.25, 2.0]]),
    ),
}


def case_dict(cell: dict[str, Any] | None, **tables: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "fiber": dict(FIBER),
        "obstacle": {"enabled": False},
        "run": {"t_end": 0.01, "n_frames": 2},
    }
    if cell is not None:
        data["cell"] = cell
    data.update(tables)
    return data


def toml_of(data: dict[str, Any]) -> str:
    """The TOML text of a case-file dict (through the schema's own writer)."""
    return case_file_from_dict(data).to_toml()


def cell_errors(cell: Any, **tables: Any) -> list[str]:
    with pytest.raises(ConfigError) as exc:
        parse_case_toml(toml_of(case_dict(None, **tables)) + cell).build()
    return exc.value.errors


# ----------------------------------------------------------------------------------------------
# [cell] in a case file
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(CELLS))
def test_each_kind_parses_to_its_cell(kind: str) -> None:
    table, cell = CELLS[kind]
    cf = case_file_from_dict(case_dict(table))
    case = cf.build()
    assert isinstance(case, Case) and case.cell == cell
    assert case.cell.recipe == cell.recipe and case.cell.recipe["kind"] == kind
    assert case.ewald_tolerance == Case().ewald_tolerance  # the default


def test_no_cell_no_table() -> None:
    cf = case_file_from_dict(case_dict(None))
    assert cf.cell is None and cf.to_case().cell is None
    assert "[cell]" not in cf.to_toml()
    assert "cell" not in cf.canonical()  # the run ids of the cases without a cell are unchanged


@pytest.mark.parametrize("kind", list(CELLS))
def test_case_round_trip(kind: str) -> None:
    """Case -> TOML -> Case: the same parameters, cell (its recipe too) and Ewald tolerance."""
    cell = CELLS[kind][1]
    case = Case(**FIBER, with_obstacle=False, cell=cell, ewald_tolerance=1e-7)
    text = dump_case_toml(case, t_end=0.01, n_frames=2)
    assert "[cell]" in text and f'kind = "{kind}"' in text and "ewald_tolerance = 1e-07" in text
    back = parse_case_toml(text).to_case()
    assert back.parameters() == case.parameters()
    assert back.cell.recipe == cell.recipe and back.ewald_tolerance == 1e-7
    again = config_from_objects(back, t_end=0.01, n_frames=2)
    assert again.to_toml() == text  # and the text is a fixed point


def test_scene_file_with_cell_round_trip() -> None:
    fiber = Fiber(np.c_[np.arange(5) * 0.2, np.zeros(5), np.zeros(5)], 0.1, 1.0)
    scene = Scene(
        fibers=[fiber],
        cell=Cell.dld(2.0, 0.25, 1.0),
        ewald_tolerance=1e-9,
        flow=UniformFlow(velocity=(0.0, -0.5, 0.0)),
    )
    text = dump_case_toml(scene, t_end=0.01)
    cf = parse_case_toml(text)
    assert cf.is_scene and cf.cell is not None
    back = cf.to_scene()
    assert back.cell == scene.cell and back.cell.recipe == scene.cell.recipe
    assert back.ewald_tolerance == 1e-9 and repr(back.flow) == repr(scene.flow)


def test_scene_file_cell_errors_keep_their_table() -> None:
    text = dump_case_toml(
        Scene(fibers=[Fiber(np.c_[np.arange(5) * 0.2, np.zeros((5, 2))], 0.1, 1.0)]), t_end=0.01
    )
    with pytest.raises(ConfigError) as exc:
        parse_case_toml(text + '\n[cell]\nkind = "cubic"\nside = 2.0\newald_tolerance = 0.5\n')
    assert exc.value.keys() == ["cell.ewald_tolerance"]
    wall = "[wall]\npoint = [0.0, -1.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\n"
    with pytest.raises(ConfigError) as exc:
        parse_case_toml(text + wall + '[cell]\nkind = "cubic"\nside = 3.0\n').build()
    assert exc.value.keys() == ["cell"]  # not scene.cell


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        ('kind = "dld"\nspacing = 3.0\nrow_shift = 1.5\ndepth = 1.0', "cell.row_shift", "[0, 1)"),
        ('kind = "dld"\nspacing = -3.0\nrow_shift = 0.1\ndepth = 1.0', "cell.spacing", "> 0"),
        ('kind = "dld"\nspacing = 3.0\ndepth = 1.0', "cell.row_shift", "required"),
        ('kind = "cubic"\nside = 2.0\ndepth = 1.0', "cell.depth", "unknown for kind = 'cubic'"),
        ('kind = "hex"\nside = 2.0', "cell.kind", "'dld'"),
        ("side = 2.0", "cell.kind", "give the cell's kind"),
        ('kind = "cubic"\nsid = 2.0', "cell.sid", "did you mean 'side'"),
        ('kind = "cubic"\nside = "2"', "cell.side", "must be a number"),
        ('kind = "box"\nlengths = [1.0, 2.0]', "cell.lengths", "exactly 3 entries"),
        ('kind = "box"\nlengths = [1.0, -2.0, 3.0]', "cell.lengths", "each > 0"),
        ("vectors = [[1, 0, 0], [2, 0, 0], [0, 0, 1]]", "cell.vectors", "linearly independent"),
        ("vectors = [[1, 0, 0], [0, 1, 0]]", "cell.vectors", "3 rows"),
        ('kind = "cubic"\nside = 2.0\newald_tolerance = 1.0', "cell.ewald_tolerance", "0.1]"),
    ],
)
def test_bad_cell_named(body: str, key: str, words: str) -> None:
    errors = cell_errors(f"\n[cell]\n{body}\n")
    assert len(errors) == 1 and errors[0].startswith(f"{key}: "), errors
    assert words in errors[0], errors


def test_one_cell_at_most() -> None:
    errors = cell_errors(
        '\n[[cell]]\nkind = "cubic"\nside = 2.0\n[[cell]]\nkind = "cubic"\nside = 3.0\n'
    )
    assert errors[0].startswith("cell: one periodic cell") and "[[cell]]" in errors[0]


def test_model_refusals_named() -> None:
    """What the model refuses in a cell comes back under the case file's keys."""
    wall = {"point": [0.0, -1.0, 0.0], "normal": [0.0, 1.0, 0.0]}
    errors = cell_errors('\n[cell]\nkind = "cubic"\nside = 3.0\n', wall=wall)
    assert errors[0].startswith("cell: a wall together with a periodic cell")
    errors = cell_errors(
        '\n[cell]\nkind = "cubic"\nside = 3.0\n', flow={"kind": "shear", "rate": 1.0}
    )
    assert errors[0].startswith("flow: a periodic cell takes a UniformFlow only")


def test_geometry_checked_against_the_obstacle_images() -> None:
    """`fiberrs validate` refuses a fiber released on an image of the post (one row up)."""
    data = case_dict(
        {"kind": "dld", "spacing": 2.0, "row_shift": 0.0, "depth": 1.0},
        obstacle={"xi": 2.0, "ds_over_C": 0.1},
    )
    data["fiber"].update(n_beads=16, Dy_over_L=2.0)
    with pytest.raises(ConfigError) as exc:
        case_file_from_dict(data).build()
    assert exc.value.keys() == ["fiber.Dy_over_L"]
    assert "periodic image at (0, 2, 0)" in exc.value.errors[0]
    data["fiber"]["Dy_over_L"] = 1.0  # between the rows
    assert case_file_from_dict(data).build().cell is not None


def test_dld_template() -> None:
    """`fiberrs init --case dld-cell`: an infinitely deep post in a DLD cell, valid as written."""
    cf = parse_case_toml(template("dld-cell"), check=True)
    case = cf.to_case()
    assert case.cell == Cell.dld(spacing=2.5, row_shift=0.1, depth=case.post_depth)
    assert case.ewald_tolerance == 1e-6 and "[cell]" in template("dld-cell")


def test_reference_and_schema_list_the_cell() -> None:
    rows = {r.key: r for r in reference_rows()["cell"]}
    assert {"kind", "spacing", "row_shift", "depth", "side", "lengths", "vectors"} <= set(rows)
    assert "center_distance" in rows and rows["row_shift"].range == "in [0, 1)"
    assert rows["ewald_tolerance"].default == repr(Case().ewald_tolerance)


def test_shared_table_parameters() -> None:
    kw = shared_table_parameters("cell", {"kind": "cubic", "side": 2.0, "ewald_tolerance": 1e-8})
    assert kw == {"cell": Cell.cubic(2.0), "ewald_tolerance": 1e-8}
    with pytest.raises(ConfigError) as exc:
        shared_table_parameters("cell", {"kind": "cubic", "side": 0.0})
    assert exc.value.keys() == ["cell.side"]


# ----------------------------------------------------------------------------------------------
# Sweeps over cell keys
# ----------------------------------------------------------------------------------------------


def _base(**changes: Any) -> Any:
    case = Case(**FIBER, with_obstacle=False, cell=CELLS["dld"][1], **changes)
    return base_config(case, 0.01, 2, None, None, None, None, None, "cells")


def test_sweep_over_row_shift() -> None:
    axes, runs = SweepSpec(_base(), {"cell.row_shift": [0.05, 0.1, 0.2]}).runs()
    assert axes == {"cell.row_shift": [0.05, 0.1, 0.2]}
    assert [r.case.cell for r in runs] == [Cell.dld(3.0, eps, 0.75) for eps in (0.05, 0.1, 0.2)]
    assert [r.config.cell.row_shift for r in runs] == [0.05, 0.1, 0.2]
    assert len({r.run_id for r in runs}) == 3
    cols = runs[1].columns()
    assert cols["cell.row_shift"] == 0.1 and cols["cell_row_shift"] == 0.1
    assert cols["cell_kind"] == "dld" and cols["cell_spacing"] == 3.0


def test_sweep_over_spacing_depth_and_tolerance() -> None:
    grid = {"cell.spacing": [2.0, 4], "cell.depth": [1.0], "ewald_tolerance": [1e-8, 1e-6]}
    axes, runs = SweepSpec(_base(), grid).runs()
    assert axes is not None and axes["cell.spacing"] == [2.0, 4.0]  # as the table holds them
    assert [(r.case.cell.recipe["spacing"], r.case.ewald_tolerance) for r in runs] == [
        (2.0, 1e-8),
        (2.0, 1e-6),
        (4.0, 1e-8),
        (4.0, 1e-6),
    ]
    assert all(r.case.cell.recipe["row_shift"] == 0.1 for r in runs)  # the base's


def test_sweep_switches_kind() -> None:
    axes, runs = SweepSpec(
        _base(ewald_tolerance=1e-9), {"cell.kind": ["cubic"], "cell.side": [2.5, 3]}
    ).runs()
    assert [r.case.cell for r in runs] == [Cell.cubic(2.5), Cell.cubic(3.0)]
    assert all(r.case.ewald_tolerance == 1e-9 for r in runs)  # kept across the kinds


def test_sweep_over_cell_without_base_cell() -> None:
    base = base_config(
        Case(**FIBER, with_obstacle=False), 0.01, 2, None, None, None, None, None, ""
    )
    _, runs = SweepSpec(base, [{"cell.kind": "cubic", "cell.side": 2.0}]).runs()
    assert runs[0].case.cell == Cell.cubic(2.0)
    with pytest.raises(ValueError, match=r"cell\.kind: give the cell's kind"):
        SweepSpec(base, {"cell.side": [2.0]}).runs()


def test_sweep_errors_name_the_key() -> None:
    with pytest.raises(ValueError, match=r"grid point 0 .*cell\.row_shift: must be in \[0, 1\)"):
        SweepSpec(_base(), {"cell.row_shift": [1.5]}).runs()
    with pytest.raises(
        ValueError, match=r"grid\.cell\.rowshift: not a key of \[cell\].*cell\.row_shift"
    ):
        expand_grid({"cell.rowshift": [0.1]})
    with pytest.raises(ValueError, match=r"ewald_tolerance: must be in \[1e-15, 0\.1\]"):
        SweepSpec(_base(), {"ewald_tolerance": [1.0]}).runs()
    with pytest.raises(ValueError, match=r"cell: set both as a Case keyword and as cell\.side"):
        SweepSpec(_base(), [{"cell": Cell.cubic(3.0), "cell.side": 2.0}]).runs()
    with pytest.raises(ValueError, match="ewald_tolerance: set both"):
        SweepSpec(_base(), [{"ewald_tolerance": 1e-8, "cell.ewald_tolerance": 1e-9}]).runs()
    with pytest.raises(ValueError, match="cell: a wall together with a periodic cell"):
        SweepSpec(_base(), {"wall.point": [[0.0, -1.0, 0.0]]}).runs()


def test_table_keys_of_walls_and_flows() -> None:
    """The same mechanism for [wall] and [flow] (no cell)."""
    wall = Wall(point=(0.0, -1.0, 0.0), normal=(0.0, 1.0, 0.0))
    case = Case(**FIBER, with_obstacle=False, wall=wall)
    base = base_config(case, 0.01, 2, None, None, None, None, None, "")
    axes, runs = SweepSpec(base, {"wall.point": [[0, -1, 0], [0, -2, 0]]}).runs()
    assert [r.case.wall.point for r in runs] == [(0.0, -1.0, 0.0), (0.0, -2.0, 0.0)]
    assert axes == {"wall.point": ["[0.0, -1.0, 0.0]", "[0.0, -2.0, 0.0]"]}
    assert runs[1].columns()["wall_point_y"] == -2.0
    with pytest.raises(ValueError, match=r"flow\.kind"):
        SweepSpec(base, {"flow.velocity": [[0.0, -0.1, 0.0]]}).runs()  # no [flow] in the base
    # nested, as TOML reads flow.kind = [...]; a uniform flow slips on the wall: a warning
    grid = {"flow": {"kind": ["uniform"], "velocity": [[0.0, -0.1, 0.0], [0.0, -0.2, 0.0]]}}
    with pytest.warns(UserWarning, match="no-slip"):
        axes, runs = SweepSpec(base, grid).runs()
    assert axes is not None and list(axes) == ["flow.kind", "flow.velocity"]
    assert repr(runs[1].case.flow) == repr(UniformFlow(velocity=(0.0, -0.2, 0.0)))
    assert runs[1].columns()["flow_velocity_y"] == -0.2


def test_sweep_file_with_dotted_cell_keys(tmp_path: Path) -> None:
    text = toml_of(case_dict(CELLS["dld"][0]))
    path = tmp_path / "sweep.toml"
    path.write_text(text + "\n[grid]\ncell.row_shift = [0.05, 0.2]\nBe = [50.0, 200.0]\n")
    spec = load_sweep_toml(path)
    axes, runs = spec.runs()
    assert axes == {"cell.row_shift": [0.05, 0.2], "Be": [50.0, 200.0]}
    assert [r.case.cell.recipe["row_shift"] for r in runs] == [0.05, 0.05, 0.2, 0.2]
    path.write_text(text + "\n[grid]\ncell.row_shift = { start = 0.0, stop = 0.2, num = 3 }\n")
    assert load_sweep_toml(path).runs()[0] == {"cell.row_shift": [0.0, 0.1, 0.2]}
    path.write_text(text + "\n[grid]\ncell.row_shift = [0.5, 1.0]\n")
    with pytest.raises(ConfigError, match=r"grid point 1 .*cell\.row_shift: must be in \[0, 1\)"):
        load_sweep_toml(path)
    path.write_text(text + "\n[[points]]\ncell.spacing = 2.0\n[[points]]\ncell.spacing = 4.0\n")
    _, runs = load_sweep_toml(path).runs()
    assert [r.case.cell.recipe["spacing"] for r in runs] == [2.0, 4.0]


# ----------------------------------------------------------------------------------------------
# The CLI
# ----------------------------------------------------------------------------------------------


def test_cli_validate_run_resume_info(tmp_path: Path, env: dict[str, str]) -> None:
    """A short case file with [cell] validates, runs (saying so), resumes from the run file's
    stored case TOML, and `fiberrs info` shows the [cell] it ran."""
    case = tmp_path / "dld.toml"
    case.write_text(toml_of(case_dict(CELLS["dld"][0])), encoding="utf-8")
    proc = fiberrs("validate", case, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "DLD cell: spacing 3, row shift 0.1, depth 0.75, Ewald tolerance 1e-10" in proc.stdout
    out = tmp_path / "dld.h5"
    proc = fiberrs("run", case, "-o", out, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "periodic cell: DLD cell: spacing 3" in proc.stdout and "completed" in proc.stdout
    proc = fiberrs("run", case, "-o", out, "--resume", env=env)
    assert proc.returncode == 0 and "completed" in proc.stdout, proc.stderr
    info = fiberrs("info", out, env=env)
    assert info.returncode == 0 and "[cell]" in info.stdout and 'kind = "dld"' in info.stdout
    from fiberrs.run.runfile import read_run

    back = parse_case_toml(read_run(out).case_toml).to_case()
    assert back.cell == CELLS["dld"][1]


def test_cli_bad_cell_one_line(tmp_path: Path, env: dict[str, str]) -> None:
    case = tmp_path / "bad.toml"
    case.write_text(
        toml_of(case_dict(None)) + '\n[cell]\nkind = "dld"\nspacing = 3.0\nrow_shift = 2.0\n'
        "depth = 1.0\n",
        encoding="utf-8",
    )
    proc = fiberrs("run", case, env=env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "cell.row_shift: must be in [0, 1), got 2.0" in proc.stderr
    schema = fiberrs("schema", env=env)
    assert "[cell]" in schema.stdout and "row_shift" in schema.stdout
    help_ = fiberrs("sweep", "--help", env=env)
    assert "cell.row_shift" in help_.stdout
