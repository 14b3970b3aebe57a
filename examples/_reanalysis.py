"""Like-for-like readings of committed tables (issue 34), from the committed CSVs only.

Not a gallery example (no figure, no simulation): it reads the committed tables under
``examples/output/`` and writes ``examples/output/reanalysis/``:

* ``flow_map_same_offsets.csv``: the flow-driven trapping map against Fig. 6's at the *same*
  eleven release offsets D_x/L = 0, 0.05, ..., 0.5 (Fig. 6 has 51), with and without the
  symmetric start D_x = 0 (a centred fiber on a mirror-symmetric obstacle stays symmetric in
  exact arithmetic, so whether it glides is decided by round-off);
* ``fig6_fewest_traps.csv``: per Be of Fig. 6, the shapes K with the fewest traps;
* ``suspension_shift_contacted.csv``: the suspension-sorting shifts per cell row of the fibers
  that left the array, with and without the ``no_contact`` ones (never touched a post);
* ``numbers.csv``: single numbers the report quotes (the suspension cost exponent, the wall
  slowdowns and the tank estimate's parts, the Rotne-Prager-Blake normal mobility of a bead at
  rest on the floor against Brenner's exact value).

    python examples/_reanalysis.py
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from fiberrs.model import kernels

HERE = Path(__file__).resolve().parent
OUT = HERE / "output"

#: The release offsets of the flow map (D_x/L), all of them also offsets of Fig. 6.
FLOW_OFFSETS = tuple(round(0.05 * i, 2) for i in range(11))


def read(path: Path) -> list[dict[str, str]]:
    """The rows of a committed CSV table."""
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def write(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    """A CSV table (floats to 6 significant digits)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
    print(f"wrote {path}")


def traps_by_offset(rows: list[dict[str, str]]) -> dict[tuple[float, float], dict[float, str]]:
    """``{(K, Be): {D_x/L: outcome}}`` of a sweep table."""
    out: dict[tuple[float, float], dict[float, str]] = defaultdict(dict)
    for r in rows:
        key = (float(r["K"]), float(r["Be"]))
        out[key][round(float(r["Dx_over_L"]), 2)] = r["outcome"]
    return out


def flow_map_same_offsets() -> list[list[Any]]:
    """Flow map vs Fig. 6 at the flow map's eleven offsets, per (K, Be)."""
    flow = traps_by_offset(read(OUT / "flow_map" / "flow_map_runs.csv"))
    grav = traps_by_offset(read(OUT / "fig6" / "fig6_runs.csv"))
    rows = []
    for key in sorted(flow):
        f, g = flow[key], grav[key]
        n_f = sum(f[d] == "trapped" for d in FLOW_OFFSETS)
        n_g = sum(g[d] == "trapped" for d in FLOW_OFFSETS)
        off_f = sum(f[d] == "trapped" for d in FLOW_OFFSETS[1:])
        off_g = sum(g[d] == "trapped" for d in FLOW_OFFSETS[1:])
        all_g = sum(o == "trapped" for d, o in g.items() if d > 0)
        rows.append(
            [
                key[0],
                key[1],
                n_f,
                n_g,
                n_f - n_g,
                f[0.0],
                g[0.0],
                off_f,
                off_g,
                off_f - off_g,
                all_g,
                len([d for d in g if d > 0]),
            ]
        )
    return rows


def fig6_fewest_traps() -> list[list[Any]]:
    """Per Be of Fig. 6: the trap count of each K and the K with the fewest."""
    counts = read(OUT / "fig6" / "fig6_counts.csv")
    by_be: dict[float, dict[float, int]] = defaultdict(dict)
    for r in counts:
        by_be[float(r["Be"])][float(r["K"])] = int(r["n_trapped"])
    rows = []
    for be in sorted(by_be):
        c = by_be[be]
        low = min(c.values())
        fewest = " ".join(f"{k:g}" for k in sorted(c) if c[k] == low)
        rows.append([be, *[c[k] for k in sorted(c)], fewest, low])
    return rows


def suspension_shift_contacted() -> list[list[Any]]:
    """Mean shift per row (in omega) of the exited fibers per (n_fibers, length), with and
    without the ``no_contact`` ones."""
    fibers = read(OUT / "suspension_sorting" / "sorting_fibers.csv")
    groups: dict[tuple[int, float], list[tuple[str, float]]] = defaultdict(list)
    for r in fibers:
        if r["exited"] == "True":
            key = (int(r["n_fibers"]), float(r["length_L"]))
            groups[key].append((r["outcome"], float(r["dx_per_row_omega"])))
    rows = []
    for key in sorted(groups):
        every = [dx for _, dx in groups[key]]
        touched = [dx for o, dx in groups[key] if o != "no_contact"]
        rows.append(
            [
                key[0],
                key[1],
                len(every),
                float(np.mean(every)),
                len(touched),
                float(np.mean(touched)) if touched else float("nan"),
                float(np.std(touched, ddof=1)) if len(touched) > 1 else float("nan"),
            ]
        )
    return rows


def brenner_normal_mobility(h_over_a: float, terms: int = 400) -> float:
    """Brenner's (1961) exact normal mobility of a sphere at centre height ``h`` above a
    no-slip plane, over the free one: ``1 / lambda`` with ``cosh alpha = h / a`` and
    ``lambda = 4/3 sinh(alpha) sum_n n(n+1)/((2n-1)(2n+3)) [(2 sinh((2n+1) alpha) + (2n+1)
    sinh(2 alpha)) / (4 sinh^2((n+1/2) alpha) - (2n+1)^2 sinh^2(alpha)) - 1]``."""
    alpha = math.acosh(h_over_a)
    total = 0.0
    for n in range(1, terms + 1):
        if (2 * n + 1) * alpha > 700.0:  # the terms fall as exp(-(2n+1) alpha): done
            break
        num = 2.0 * math.sinh((2 * n + 1) * alpha) + (2 * n + 1) * math.sinh(2.0 * alpha)
        den = 4.0 * math.sinh((n + 0.5) * alpha) ** 2 - (2 * n + 1) ** 2 * math.sinh(alpha) ** 2
        total += n * (n + 1) / ((2 * n - 1) * (2 * n + 3)) * (num / den - 1.0)
    return 1.0 / (4.0 / 3.0 * math.sinh(alpha) * total)


def model_normal_mobility(h_over_a: float) -> float:
    """The model's normal self-mobility of one bead at centre height ``h`` above the wall
    (``fiberrs.rpy_matrix`` with the wall: Rotne-Prager-Blake and its near-wall
    regularisation), over the free one."""
    wall = {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}
    m = kernels.rpy_matrix(np.array([[0.0, 0.0, h_over_a]]), np.array([1.0]), wall=wall)
    free = kernels.rpy_matrix(np.array([[0.0, 0.0, 0.0]]), np.array([1.0]))
    return float(m[2, 2] / free[2, 2])


def numbers() -> list[list[Any]]:
    """Single numbers of the report, each with its source."""
    rows: list[list[Any]] = []
    scaling = {
        int(r["n_fibers"]): r for r in read(OUT / "suspension_scaling" / "suspension_scaling.csv")
    }
    per_t = {n: float(r["seconds_per_T"]) for n, r in scaling.items()}
    rows.append(
        [
            "suspension cost exponent 16 -> 64 fibers (seconds per T)",
            math.log(per_t[64] / per_t[16]) / math.log(4.0),
            "suspension_scaling/suspension_scaling.csv",
        ]
    )
    rows.append(
        [
            "suspension 64-fiber wall time (s)",
            float(scaling[64]["wall_s"]),
            "suspension_scaling/suspension_scaling.csv",
        ]
    )
    settle = read(OUT / "wall_post" / "wall_post_settling.csv")
    by = {(int(r["n_rings"]), r["obstacle"]): r for r in settle}
    for n in (15, 31):
        v_free = float(by[(n, "free-standing")]["V0/Vperp"])
        v_wall = float(by[(n, "on a wall")]["V0/Vperp"])
        rows.append(
            [
                f"slowdown at release, obstacle on a wall, {n} rings (%)",
                100.0 * (1.0 - v_wall / v_free),
                "wall_post/wall_post_settling.csv",
            ]
        )
    side = {
        float(r["d/L"]): float(r["V0/V_free"])
        for r in read(OUT / "wall_post" / "wall_post_side_wall.csv")
    }
    one_side = 100.0 * (1.0 - side[2.0])
    floor = read(OUT / "wall_floor" / "wall_floor.csv")
    f = {float(r["H/L"]): float(r["V/V_free at release"]) for r in floor}
    rows.append(["one side wall at 2 L (%)", one_side, "wall_post/wall_post_side_wall.csv"])
    rows.append(["floor 10 L below (%)", 100.0 * (1.0 - f[10.0]), "wall_floor/wall_floor.csv"])
    rows.append(["floor 5 L below (%)", 100.0 * (1.0 - f[5.0]), "wall_floor/wall_floor.csv"])
    rows.append(
        [
            "tank, first-order sum: two side walls at 2 L + floor 10 L (%)",
            2 * one_side + 100.0 * (1.0 - f[10.0]),
            "wall_post_side_wall.csv, wall_floor.csv",
        ]
    )
    rows.append(
        [
            "tank, first-order sum: two side walls at 2 L + floor 5 L (%)",
            2 * one_side + 100.0 * (1.0 - f[5.0]),
            "wall_post_side_wall.csv, wall_floor.csv",
        ]
    )
    h_rest = min(float(r["min h/a over run"]) for r in floor)
    rows.append(["bead height at rest on the floor, min h/a", h_rest, "wall_floor/wall_floor.csv"])
    model, exact = model_normal_mobility(h_rest), brenner_normal_mobility(h_rest)
    rows.append(["model normal mobility at rest (RPB), over free", model, "fiberrs.rpy_matrix"])
    rows.append(["exact normal mobility at rest (Brenner 1961), over free", exact, "series"])
    rows.append(["model / exact normal mobility at rest", model / exact, ""])
    for h in (1.25, 1.5, 2.0, 3.0):
        ratio = model_normal_mobility(h) / brenner_normal_mobility(h)
        rows.append([f"model / exact normal mobility at h/a = {h:g}", ratio, "as above"])
    return rows


def main() -> None:
    out = OUT / "reanalysis"
    write(
        out / "flow_map_same_offsets.csv",
        [
            "K",
            "Be",
            "traps flow (11 offsets)",
            "traps gravity (same 11)",
            "flow - gravity",
            "outcome flow Dx=0",
            "outcome gravity Dx=0",
            "traps flow (10, Dx>0)",
            "traps gravity (same 10)",
            "flow - gravity (Dx>0)",
            "traps gravity (all Dx>0)",
            "gravity offsets Dx>0",
        ],
        flow_map_same_offsets(),
    )
    write(
        out / "fig6_fewest_traps.csv",
        ["Be", "K=-0.6", "K=-0.3", "K=0", "K=0.3", "K=0.6", "fewest at K", "fewest"],
        fig6_fewest_traps(),
    )
    write(
        out / "suspension_shift_contacted.csv",
        [
            "n_fibers",
            "length_L",
            "exited",
            "mean dx per row/omega (exited)",
            "exited and touched a post",
            "mean dx per row/omega (touched)",
            "std (touched, ddof 1)",
        ],
        suspension_shift_contacted(),
    )
    write(out / "numbers.csv", ["quantity", "value", "source"], numbers())


if __name__ == "__main__":
    main()
