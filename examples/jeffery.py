"""Jeffery orbit of a stiff fiber in shear
=======================================

Jeffery orbit of a straight, very stiff, neutrally buoyant free fiber in simple shear.

A free fiber (``with_obstacle=False``, weight 0) of N_F beads, straight, in the flow-gradient
plane at the angle phi_0 = pi/2 + 0.3 to the flow, centred on the zero-velocity plane of the
shear ``u = rate * y e_x`` (``ShearFlow(rate)``, rate = 1 / T). Be = 1e-2, so the elasto-viscous
number ``mu = 8 pi rate Be = 0.25`` (far below the buckling threshold of a fiber in the
compressional quadrant, mu of order 10^2-10^3): the fiber stays straight (the table gives its
largest sag) and turns as a rigid body.

Jeffery: a spheroid of aspect ratio r_e turns as ``dphi/dt = -rate (sin^2 phi + B cos 2 phi)``
with ``B = 1 / (r_e^2 + 1)``, period ``T = (2 pi / rate)(r_e + 1/r_e)``. B is fitted (least
squares) to the measured ``dphi/dt`` (end-to-end vector, central differences); that fit is
limited by the finite-difference error of ``dphi/dt``. A sharper bound comes from the trajectory:
once phi ~ 1 / (rate t) is small, a term B shifts phi from the B = 0 solution phi_thin
(``cot phi = cot phi_0 + rate t``) by ``delta = -B rate t / 3`` (linearising
``dphi/dt = -rate (phi^2 + B)`` about ``phi_thin``), so ``B_bound = 3 max|phi - phi_thin| /
(rate t_end)`` and ``r_e >= 1 / sqrt(B_bound)``, an order-of-magnitude estimate. Both are
compared with the bead-chain aspect ratio r = L / (2a) = N_F and with Cox's slender-body
estimate r_e = 1.24 r / sqrt(ln r). A chain of point-force beads has no finite-thickness term:
at phi = 0 every bead sits on the zero-velocity plane and the tensions of a straight chain only
move beads along it, so B = 0 (r_e infinite, no flip) is what the model should give; the fit
says how close it is.

    python examples/jeffery.py [--quick]
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Case, ShearFlow, Simulation

RATE = 1.0  # shear rate, 1 / T
BE = 1e-2
PHI0 = 0.5 * math.pi + 0.3


def cox_aspect_ratio(r: float) -> float:
    """Cox (1971): the equivalent spheroid aspect ratio of a slender cylinder of aspect ratio
    ``r``, ``r_e = 1.24 r / sqrt(ln r)``."""
    return 1.24 * r / math.sqrt(math.log(r))


def jeffery_angle(t: np.ndarray, r_e: float) -> np.ndarray:
    """Jeffery's orbit from ``PHI0`` in ``ShearFlow(RATE)`` (clockwise), the angle to the flow:
    ``tan phi = tan(psi) / r_e`` with ``psi = psi_0 - rate t / (r_e + 1/r_e)``,
    ``tan psi_0 = r_e tan(PHI0)`` (same quadrant), unwrapped. It solves
    ``dphi/dt = -rate (r_e^2 sin^2 phi + cos^2 phi) / (r_e^2 + 1)``."""
    w = RATE / (r_e + 1.0 / r_e)
    psi0 = math.atan2(r_e * math.sin(PHI0), math.cos(PHI0))
    psi = psi0 - w * np.asarray(t)
    return np.unwrap(np.arctan2(np.sin(psi), r_e * np.cos(psi)))


def fiber_case(n_beads: int) -> Case:
    """The straight free fiber at ``PHI0`` in ``ShearFlow(RATE)``, neutrally buoyant."""
    a = 0.5 / n_beads
    s = (np.arange(n_beads) - (n_beads - 1) / 2.0) * 2.0 * a
    shape = np.column_stack([s * math.cos(PHI0), s * math.sin(PHI0), np.zeros(n_beads)])
    return Case(
        n_beads=n_beads,
        Be=BE,
        with_obstacle=False,
        weight=0.0,
        Dx_over_L=0.0,
        Dy_over_L=0.0,
        initial_shape=shape,
        flow=ShearFlow(RATE),
    )


def fit_jeffery_b(t: np.ndarray, phi: np.ndarray, rate: float) -> tuple[float, float]:
    """Least-squares ``B`` in ``-dphi/dt / rate = sin^2 phi + B cos 2 phi`` and the rms residual
    of that fit (``dphi/dt`` by second-order central differences)."""
    dphi = np.gradient(phi, t, edge_order=2)
    lhs = -dphi / rate - np.sin(phi) ** 2
    basis = np.cos(2.0 * phi)
    b = float(basis @ lhs / (basis @ basis))
    return b, float(np.sqrt(np.mean((lhs - b * basis) ** 2)))


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "jeffery")
    sizes = [16] if args.quick else [16, 32, 64]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    rows = []
    # rate t: phi falls from 1.87 to ~1 / (rate t)
    t_end = 5.0 if args.gallery else 20.0 if args.quick else 40.0
    for n in sizes:
        case = fiber_case(n)
        with Timer() as tm:
            res = Simulation(case, integrator=args.integrator).run(t_end / RATE, n_frames=801)
        pos = np.asarray(res.positions)
        t = np.asarray(res.times)
        e = pos[:, -1, :] - pos[:, 0, :]
        phi = np.unwrap(np.arctan2(e[:, 1], e[:, 0]))
        mid = pos - pos.mean(axis=1, keepdims=True)
        u = e / np.linalg.norm(e, axis=1, keepdims=True)
        perp = mid - np.einsum("fi,fni->fn", u, mid)[..., None] * u[:, None, :]
        sag = float(np.linalg.norm(perp, axis=2).max())
        b_fit, resid = fit_jeffery_b(t, phi, RATE)
        # thin-rod law (B = 0): cot phi = cot phi_0 + rate t
        thin = np.arctan2(1.0, 1.0 / math.tan(PHI0) + RATE * t)
        r_cox = cox_aspect_ratio(n)
        b_cox = 1.0 / (r_cox**2 + 1.0)
        dev_cox = float(np.max(np.abs(phi - jeffery_angle(t, r_cox))))
        dev_thin = float(np.max(np.abs(phi - thin)))
        b_bound = 3.0 * dev_thin / (RATE * t_end)
        r_min = 1.0 / math.sqrt(b_bound)
        rows.append(
            [
                n,
                case.elastoviscous_number,
                b_fit,
                resid,
                b_bound,
                r_min,
                2.0 * math.pi / RATE * (r_min + 1.0 / r_min),
                float(n),
                r_cox,
                b_cox,
                2.0 * math.pi / RATE * (r_cox + 1.0 / r_cox),
                dev_thin,
                dev_cox,
                float(phi[-1]),
                sag,
                tm.seconds,
            ]
        )
        print(
            f"N_F = {n}: B = {b_fit:.3e} (rms resid {resid:.1e}; Cox B = {b_cox:.3e}), "
            f"B bound {b_bound:.1e} (r_e >~ {r_min:.3g}), max|phi - thin rod| = {dev_thin:.2e} "
            f"(- Jeffery(Cox) {dev_cox:.2e}), "
            f"sag {sag:.2e} L ({tm.seconds:.1f} s)"
        )
        ax.plot(t * RATE, phi, label=f"N_F = {n}")
    tt = np.linspace(0.0, t_end, 400)
    ax.plot(tt, np.arctan2(1.0, 1.0 / math.tan(PHI0) + tt), "k:", label="thin rod (r_e = inf)")
    for n in sizes:
        r_cox = cox_aspect_ratio(n)
        ax.plot(
            tt,
            jeffery_angle(tt, r_cox),
            "--",
            linewidth=0.8,
            label=f"Jeffery, Cox r_e = {r_cox:.1f}",
        )
    ax.set_xlabel("rate t")
    ax.set_ylabel("phi (rad), end-to-end vector to the flow")
    ax.set_title(f"Stiff free fiber in simple shear (Be = {BE:g}, mu = 8 pi rate Be)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "jeffery.png", dpi=110)
    print(f"wrote {out / 'jeffery.png'}")
    write_table(
        out / "jeffery.csv",
        [
            "N_F",
            "mu",
            "B fit (finite differences)",
            "rms residual",
            "B bound (trajectory)",
            "r_e lower bound",
            "T_Jeffery(r_e bound) * rate",
            "r = L/2a",
            "r_e Cox",
            "B Cox",
            "T_Jeffery(Cox) * rate",
            "max|phi - thin rod|",
            "max|phi - Jeffery(Cox)|",
            "phi(t_end)",
            "max sag / L",
            "wall_s",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
