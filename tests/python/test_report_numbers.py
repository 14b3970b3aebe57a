"""The numbers docs/reproduction.md, walls.md, flows.md and suspensions.md quote from committed
tables (issue 34), read back from those tables.

Each test reads a committed CSV under ``examples/output/`` (no simulation; well under a second
in all) and checks a number or a statement of the report against it, so that a rerun that
changes the data fails here until the text is updated. ``examples/_reanalysis.py`` computes
the like-for-like readings; its committed output must equal what it computes from the
committed inputs now.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "examples" / "output"
sys.path.insert(0, str(REPO / "examples"))

import _reanalysis  # noqa: E402  (examples/_reanalysis.py)


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def written(values: list[list[object]]) -> list[list[str]]:
    """Rows as ``_reanalysis.write`` formats them."""
    return [[f"{v:.6g}" if isinstance(v, float) else str(v) for v in row] for row in values]


@pytest.mark.parametrize(
    ("name", "compute"),
    [
        ("flow_map_same_offsets.csv", _reanalysis.flow_map_same_offsets),
        ("fig6_fewest_traps.csv", _reanalysis.fig6_fewest_traps),
        ("suspension_shift_contacted.csv", _reanalysis.suspension_shift_contacted),
        ("numbers.csv", _reanalysis.numbers),
    ],
)
def test_committed_reanalysis_is_what_the_committed_tables_give(name: str, compute) -> None:
    with (OUT / "reanalysis" / name).open(newline="") as fh:
        committed = list(csv.reader(fh))[1:]
    assert committed == written(compute())


def test_flow_map_against_fig6_at_the_same_offsets() -> None:
    """reproduction.md, "Flow-driven trapping map": at the same 11 offsets the maps differ by at
    most one event per cell and not at all in 14 of 20 cells; 20 of the 33 flow traps are
    D_x = 0 starts; 13 flow against 14 gravity traps at D_x > 0; K = 0 counts 2, 1, 1, 1."""
    table = rows(OUT / "reanalysis" / "flow_map_same_offsets.csv")
    diff = [int(r["flow - gravity"]) for r in table]
    assert len(table) == 20 and max(map(abs, diff)) == 1 and diff.count(0) == 14
    flow_total = sum(int(r["traps flow (11 offsets)"]) for r in table)
    at_zero = sum(r["outcome flow Dx=0"] == "trapped" for r in table)
    assert (flow_total, at_zero) == (33, 20)
    assert sum(r["outcome gravity Dx=0"] == "trapped" for r in table) == 19
    assert sum(int(r["traps flow (10, Dx>0)"]) for r in table) == 13
    assert sum(int(r["traps gravity (same 10)"]) for r in table) == 14
    k0 = [r for r in table if float(r["K"]) == 0.0]
    assert [int(r["traps flow (11 offsets)"]) for r in k0] == [2, 1, 1, 1]
    assert [int(r["traps gravity (same 11)"]) for r in k0] == [2, 1, 1, 1]
    be10 = {float(r["K"]): int(r["traps flow (10, Dx>0)"]) for r in table if r["Be"] == "10"}
    assert [be10[k] for k in sorted(be10)] == [3, 2, 1, 0, 0]


def test_fig6_and_fig5_trap_counts() -> None:
    """reproduction.md, Fig. 6 and Fig. 5 tables: only K = 0 has the fewest traps at
    Be = 100 and 200 (K = 0.3: 6 and 6 against 7, 6 and 5, 5 on K < 0); Fig. 5 traps 12, 12, 4,
    4, 5 of 16 per K."""
    fewest = {float(r["Be"]): r for r in rows(OUT / "reanalysis" / "fig6_fewest_traps.csv")}
    for be, k03, kneg in ((100.0, 6, (7, 6)), (200.0, 6, (5, 5))):
        assert fewest[be]["fewest at K"] == "0"
        assert int(fewest[be]["K=0.3"]) == k03
        assert (int(fewest[be]["K=-0.6"]), int(fewest[be]["K=-0.3"])) == kneg
    assert fewest[1000.0]["fewest at K"] == "0.3" and fewest[1000.0]["K=0"] == "1"
    fig5 = rows(OUT / "fig5" / "fig5.csv")
    per_k = [
        sum(r["outcome"] == "trapped" for r in fig5 if float(r["K"]) == k)
        for k in (-0.6, -0.3, 0.0, 0.3, 0.6)
    ]
    assert per_k == [12, 12, 4, 4, 5]


def test_suspension_shifts_without_no_contact_fibers() -> None:
    """reproduction.md, suspension sorting at 16 fibers: the short fibers that touched a post
    shift -0.04 omega per row (n = 2), the long ones -0.81 (n = 5); pooled with the two
    no_contact fibers the short ones give -0.56."""
    table = {
        (r["n_fibers"], r["length_L"]): r
        for r in rows(OUT / "reanalysis" / "suspension_shift_contacted.csv")
    }
    short, long_ = table[("16", "0.5")], table[("16", "1")]
    assert short["exited and touched a post"] == "2"
    assert round(float(short["mean dx per row/omega (touched)"]), 2) == -0.04
    assert round(float(short["mean dx per row/omega (exited)"]), 2) == -0.56
    assert long_["exited and touched a post"] == "5"
    assert round(float(long_["mean dx per row/omega (touched)"]), 2) == -0.81


def test_single_numbers() -> None:
    """suspensions.md: n^2.32; reproduction.md/walls.md: 44% and 32%, the tank's 7.7-9.0%, the
    Rotne-Prager-Blake normal mobility 4.2x Brenner's at rest and within 5% at h = 2a."""
    num = {r["quantity"]: float(r["value"]) for r in rows(OUT / "reanalysis" / "numbers.csv")}
    assert round(num["suspension cost exponent 16 -> 64 fibers (seconds per T)"], 2) == 2.32
    assert round(num["slowdown at release, obstacle on a wall, 15 rings (%)"]) == 44
    assert round(num["slowdown at release, obstacle on a wall, 31 rings (%)"]) == 32
    assert round(num["tank, first-order sum: two side walls at 2 L + floor 10 L (%)"], 1) == 7.8
    assert round(num["tank, first-order sum: two side walls at 2 L + floor 5 L (%)"], 1) == 9.0
    assert round(num["model / exact normal mobility at rest"], 1) == 4.2
    assert abs(num["model / exact normal mobility at h/a = 2"] - 1.0) < 0.06


def test_brenner_series_limits() -> None:
    """The exact normal mobility of examples/_reanalysis.py against its two limits: the far
    field 1 - 9a/(8h) + a^3/(2h^3) to O((a/h)^5) at h = 20a, and lubrication, 1/(a/d + ln(a/d)/5
    + 0.971) for a gap d = h - a (Cox & Brenner 1967) to O(d ln d) at d = 10^-3 a."""
    h = 20.0
    far = 1.0 - 9.0 / (8.0 * h) + 1.0 / (2.0 * h**3)
    assert _reanalysis.brenner_normal_mobility(h) == pytest.approx(far, abs=2.0 / h**4)
    d = 1e-3
    lub = 1.0 / (1.0 / d + math.log(1.0 / d) / 5.0 + 0.971)
    assert _reanalysis.brenner_normal_mobility(1.0 + d, terms=4000) == pytest.approx(lub, rel=1e-2)


def test_symmetric_starts_end_in_mirror_images() -> None:
    """reproduction.md, Set II and Fig. 7b (iii): from D_x = +-1e-6 L the trapped states are
    mirror images (x_cm and the end-height difference change sign, the asymmetry does not);
    D_x = 0 ends in one of them; Set II from 0.03 L ends 0.091 L apart, from 0 0.013 L."""
    table = rows(OUT / "symmetry" / "symmetry.csv")
    for state in ("set2 (Fig. 2)", "Fig. 7b (iii)"):
        by = {float(r["Dx/L"]): r for r in table if r["state"] == state}
        plus, minus, zero = by[1e-6], by[-1e-6], by[0.0]
        for key in ("x_cm_end/L", "y_N - y_1 (L)"):
            assert float(plus[key]) == pytest.approx(-float(minus[key]), rel=1e-3)
        asym = float(plus["mirror asymmetry/L"])
        assert float(minus["mirror asymmetry/L"]) == pytest.approx(asym, rel=1e-3)
        assert float(zero["mirror asymmetry/L"]) == pytest.approx(asym, rel=1e-2)
        assert {plus["outcome"], minus["outcome"], zero["outcome"]} == {"trapped"}
    set2 = {float(r["Dx/L"]): r for r in table if r["state"] == "set2 (Fig. 2)"}
    assert round(abs(float(set2[0.03]["y_N - y_1 (L)"])), 3) == 0.091
    assert round(abs(float(set2[0.0]["y_N - y_1 (L)"])), 3) == 0.013


def test_fig2_located_extremes() -> None:
    """reproduction.md, Fig. 2 table: the located Set I minimum, maximum and first contact per
    depth, the Set II first contact; the located minimum lies below every frame value (frames
    are points of the same curve) by more than its error estimate."""
    table = rows(OUT / "fig2" / "fig2.csv")
    set1 = [r for r in table if r["set"] == "set1"]
    assert [r["n_rings"] for r in set1] == ["1", "5", "15", "31"]
    located = [float(r["Vmin/Vperp (contact, located)"]) for r in set1]
    assert [round(v, 3) for v in located] == [0.543, 0.545, 0.541, 0.539]
    assert max(float(r["err Vmin/Vperp"]) for r in set1) <= 0.006
    for r, v in zip(set1, located, strict=True):
        frames = float(r["Vmin/Vperp (contact frames)"])
        assert frames - v > float(r["err Vmin/Vperp"])
    vmax = [round(float(r["Vmax/Vperp (after first contact, located)"]), 3) for r in set1]
    assert vmax == [1.157, 1.156, 1.149, 1.138]
    t_c = [round(float(r["t_first_contact/T (located)"]), 3) for r in set1]
    assert t_c == [3.931, 4.001, 4.087, 4.159]
    set2 = [r for r in table if r["set"] == "set2" and r["Dx/L"] == "0.03"]
    t_c2 = [round(float(r["t_first_contact/T (located)"]), 3) for r in set2]
    assert t_c2 == [3.008, 3.06, 3.125, 3.184]
    assert all(r["outcome"] == "trapped" and float(r["Vend/Vperp"]) < 6e-8 for r in set2)


def test_deep_obstacle_located_numbers() -> None:
    """reproduction.md, deep obstacles: the located flow minimum is flat within 0.03 V_perp
    from 1 to 569 rings (the frame-sampled one was non-monotonic), the 569-ring maximum is V at
    the end of the run, V0 falls 15% from 31 to 569 rings and first contact 0.64 T later; the
    quiescent maximum falls 0.007 and 0.011 V_perp per doubling from 5 to 31 rings."""
    table = rows(OUT / "deep_obstacle" / "deep_obstacle.csv")
    by = {(r["condition"], int(r["n_rings"]), r["mode"]): r for r in table}
    flow = [by[("settling+flow", n, "dense")] for n in (1, 5, 15, 31)]
    deep = by[("settling+flow", 569, "near31")]
    vmin = [float(r["Vmin/Vperp (contact, located)"]) for r in [*flow, deep]]
    assert [round(v, 3) for v in vmin] == [1.055, 1.029, 1.029, 1.026, 1.047]
    assert max(vmin) - min(vmin) < 0.03
    assert max(float(r["err Vmin/Vperp"]) for r in [*flow, deep]) <= 0.012
    assert float(deep["t_Vmax/T"]) == pytest.approx(12.0)  # still rising at the end
    assert float(deep["Vmax/Vperp (located)"]) == pytest.approx(float(deep["Vend/Vperp"]))
    assert round(float(deep["Vend/Vperp"]), 3) == 1.942
    assert [round(float(r["Vend/Vperp"]), 3) for r in flow] == [2.065, 2.061, 2.056, 2.05]
    v0_31, v0_569 = float(flow[-1]["V0/Vperp"]), float(deep["V0/Vperp"])
    assert round(100 * (1 - v0_569 / v0_31)) == 15
    t31, t569 = (float(r["t_first_contact/T (located)"]) for r in (flow[-1], deep))
    assert round(t569 - t31, 2) == 0.64
    quiet = [by[("settling", n, "dense")] for n in (5, 15, 31)]
    vmax = [float(r["Vmax/Vperp (located)"]) for r in quiet]
    assert [round(a - b, 3) for a, b in zip(vmax, vmax[1:], strict=False)] == [0.007, 0.011]


def test_flow_depth_located_numbers_and_the_two_integrators() -> None:
    """reproduction.md, the depth conjecture: the spreads over 1-31 rings quoted in the text,
    and the Rust-integrator runs of flow_depth against the scipy ones of deep_obstacle (the
    same cases): located extremes within 0.003 V_perp, first contact within 1e-3 T."""
    spread = {r["condition"]: r for r in rows(OUT / "flow_depth" / "flow_depth_spread.csv")}
    got = {
        c: (round(float(r["spread Vmin/Vperp"]), 3), round(float(r["spread Vmax/Vperp"]), 3))
        for c, r in spread.items()
    }
    assert got == {
        "settling": (0.006, 0.016),
        "settling+flow": (0.028, 0.025),
        "carried": (0.026, 0.047),
    }
    t_c = {c: round(float(r["spread t_first_contact/T"]), 2) for c, r in spread.items()}
    assert t_c == {"settling": 0.23, "settling+flow": 0.29, "carried": 1.0}
    flow = {(r["condition"], r["n_rings"]): r for r in rows(OUT / "flow_depth" / "flow_depth.csv")}
    deep = {
        (r["condition"], r["n_rings"]): r
        for r in rows(OUT / "deep_obstacle" / "deep_obstacle.csv")
        if r["mode"] == "dense"
    }
    shared = [k for k in flow if k in deep]
    assert len(shared) == 8
    for k in shared:
        for col in ("Vmin/Vperp (contact, located)", "Vmax/Vperp (located)", "V0/Vperp"):
            assert abs(float(flow[k][col]) - float(deep[k][col])) <= 0.003, (k, col)
        t_f = float(flow[k]["t_first_contact/T (located)"])
        assert abs(t_f - float(deep[k]["t_first_contact/T (located)"])) <= 1e-3, k


def test_dld_under_flow_zigzags_where_gravity_bumped() -> None:
    """reproduction.md, "The same array under a mean flow": every flow run zigzags (ratio
    within 0.15, 13 of 14 within 0.08, 9.4-12.1 rows), and the pairs that bumped under
    gravity (epsilon = 0.3, lambda >= 2.5 L, Be = 10) do not bump in the flow."""
    flow = {r["label"]: r for r in rows(OUT / "dld_periodic" / "dld_flow_runs.csv")}
    gravity = {r["label"]: r for r in rows(OUT / "dld_periodic" / "dld_runs.csv")}
    assert len(flow) == 14 and set(flow) <= set(gravity)
    ratios = [float(r["ratio_to_shift"]) for r in flow.values()]
    assert all(r["mode"] == "zigzag" for r in flow.values())
    assert max(abs(q) for q in ratios) <= 0.15
    assert sum(abs(q) <= 0.08 for q in ratios) == 13
    n_rows = [float(r["rows"]) for r in flow.values()]
    assert round(min(n_rows), 1) == 9.4 and round(max(n_rows), 1) == 12.1
    for label in ("eps0.3-lam2.5-Be10", "eps0.3-lam4-Be10"):
        assert gravity[label]["mode"] == "bump"
        assert abs(float(flow[label]["ratio_to_shift"])) < 0.05
