"""Are the asymmetric trapped states seeded by the release offset or by round-off? (issue 34)

Not a gallery example (no figure): two trapped states the report calls asymmetric, each run
from the symmetric start D_x = 0 and from D_x = +-1e-6 L (a mirror pair), with the run's own
setting otherwise:

* Fig. 2's Set II (catalog ``set2-trapping``, one ring, 0 -> 20 T; the paper's release is
  D_x = 0.03 L, also run);
* Fig. 7b (iii): Be = 10, xi = 2 (N_F = 127), K = 0.6, one slice, D_y = 5 L, 0 -> 40 T
  (run at D_x = 0 in ``fig7_friction.py``).

A centred fiber on a mirror-symmetric obstacle is mirror-symmetric for all time in exact
arithmetic. Per run: the outcome, the final centre of mass x_cm/L, the final shape's mirror
asymmetry ``max_i |r_i - M r_{N-1-i}|`` (``M`` the mirror x -> -x; L) and the height
difference of the two ends ``y_N - y_1`` (L, signed). If the +-1e-6 L starts end in mirror
images of each other with an O(1) asymmetry, and the D_x = 0 start ends asymmetric too, the
asymmetry is a symmetry-breaking instability seeded by whatever breaks the symmetry first:
the offset where there is one, round-off at D_x = 0.

    python examples/_symmetry.py      (about a minute; writes examples/output/symmetry/)
"""

from __future__ import annotations

import numpy as np
from _common import HERE, Timer, write_table
from fiberrs import Case, Simulation, analysis, catalog

OFFSETS = (0.0, 1e-6, -1e-6)


def setups() -> dict[str, tuple[Case, float]]:
    """The two trapped states: their case at D_x = 0 and their run length (T)."""
    n = catalog.paper_n_beads(2.0)
    fig7b = Case(**{**catalog.PAPER_STUDY, "Dx_over_L": 0.0}, n_beads=n, Be=10.0, xi=2.0, K=0.6)
    set2 = catalog.case("set2-trapping").replace(n_rings=1)
    return {"set2 (Fig. 2)": (set2, 20.0), "Fig. 7b (iii)": (fig7b, 40.0)}


def mirror_asymmetry(r: np.ndarray) -> float:
    """``max_i |r_i - M r_{N-1-i}|`` of one shape ``(N, 3)``, ``M`` the mirror x -> -x."""
    mirrored = r[::-1] * np.array([-1.0, 1.0, 1.0])
    return float(np.max(np.linalg.norm(r - mirrored, axis=1)))


def main() -> None:
    out = HERE / "output" / "symmetry"
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, (case, t_end) in setups().items():
        offsets = OFFSETS + ((0.03,) if name.startswith("set2") else ())
        for dx in offsets:
            with Timer() as tm:
                res = Simulation(case.replace(Dx_over_L=dx)).run(t_end, n_frames=int(t_end) + 1)
            r = np.asarray(res.positions[-1])
            rows.append(
                [
                    name,
                    dx,
                    analysis.classify(res),
                    float(analysis.center_of_mass(res)[-1, 0]),
                    mirror_asymmetry(r),
                    float(r[-1, 1] - r[0, 1]),
                    tm.seconds,
                ]
            )
            print(rows[-1], flush=True)
    write_table(
        out / "symmetry.csv",
        ["state", "Dx/L", "outcome", "x_cm_end/L", "mirror asymmetry/L", "y_N - y_1 (L)", "wall_s"],
        rows,
    )


if __name__ == "__main__":
    main()
