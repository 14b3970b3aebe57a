"""Several fibers in motion (issue 15, SPEC §11.4): the block Jacobian against the dense one,
the pair of side-by-side fibers that settles faster than one, and fiber-fiber collisions that
never interpenetrate.

Units: lengths in the fiber length ``L``, times in ``T = L eta / W``, forces in ``F^G = W L``
(``fiberrs.suspension`` and :class:`~fiberrs.Case` conventions: ``eta = 1``, weight 1).
"""

from __future__ import annotations

import math

import fiberrs
import numpy as np
import pytest
from fiberrs import Fiber, Scene, Simulation, Wall
from fiberrs.config import config_from_objects, parse_case_toml
from fiberrs.errors import ConfigError, FiberPenetrationError

N = 16  # beads per fiber
A = 0.5 / N  # bead radius (L = 2 a N = 1)


def straight(x0: float, y0: float, n: int = N, angle: float = 0.0) -> np.ndarray:
    """A straight fiber of ``n`` touching beads (spacing 2a) centred at ``(x0, y0)``, at
    ``angle`` (rad) from the x axis."""
    s = (np.arange(n) - (n - 1) / 2) * 2 * A
    return np.column_stack([x0 + s * math.cos(angle), y0 + s * math.sin(angle), 0 * s])


def fiber(pos: np.ndarray, Be: float = 100.0, weight: float = 1.0) -> Fiber:
    """A fiber of the given positions, ``B = weight L^2 / Be`` (``Be = W L^3 / B``)."""
    return Fiber(pos, A, weight / Be, weight, None)


def cluster_scene() -> Scene:
    """Four fibers over a coarse circle: 0 and 1 stacked 2.05 a apart (in contact, one Jacobian
    cluster), 2 tilted beside them, 3 farther out."""
    obstacle = fiberrs.conformal_obstacle(0.0, 0.5, 2 * A, ds_over_C=0.05)
    fibers = [
        fiber(straight(0.05, 0.6)),
        fiber(straight(0.05, 0.6 + 2.05 * A)),
        fiber(straight(1.3, 0.9, angle=0.4)),
        fiber(straight(-1.5, 1.2)),
    ]
    return Scene(fibers=fibers, obstacles=[obstacle])


# ----------------------------------------------------------------------------------------------
# The Jacobian option
# ----------------------------------------------------------------------------------------------


def test_jacobian_option_is_checked_and_resolved() -> None:
    sc = cluster_scene()
    assert Simulation(sc).system.jacobian_coupling == "dense"  # 128 planar entries: auto dense
    sim = Simulation(sc, jacobian="blocks")
    assert sim.system.jacobian_coupling == "blocks" and sim.jacobian == "blocks"
    assert sim.system.jacobian_clusters(sc.initial_positions) == [[0, 1], [2], [3]]
    with pytest.raises(ConfigError) as info:
        Simulation(sc, jacobian="sparse")
    assert info.value.records[0].key == "jacobian"
    assert "dense" in str(info.value) and "blocks" in str(info.value)


def test_jacobian_in_the_case_file_and_out_of_the_run_identity() -> None:
    sim = Simulation(cluster_scene(), jacobian="blocks")
    cf = config_from_objects(sim, t_end=1.0)
    assert cf.solver.jacobian == "blocks"
    back = parse_case_toml(cf.to_toml())
    assert back.solver.jacobian == "blocks" and back.solver_kwargs()["jacobian"] == "blocks"
    dense = config_from_objects(sim, t_end=1.0, jacobian="dense")
    # The Jacobian steers Newton only: a run may be resumed with the other one.
    assert dense.canonical() == cf.canonical()
    with pytest.raises(ConfigError) as info:
        parse_case_toml(cf.to_toml().replace('jacobian = "blocks"', 'jacobian = "full"'))
    assert info.value.records[0].key == "solver.jacobian"


def test_sparse_jacobian_is_close_to_the_dense_one_inside_the_blocks() -> None:
    """``jacobian_sparse`` holds the cluster blocks of the dense Jacobian, with each cluster
    held by the obstacle beads within half a fiber length of it only (the lower half of the
    circle, 0.6-0.85 L below the pair, is left out: its share of the obstacle correction is a
    far-field 1/r term, well under 1 % of the block; measured 5e-4)."""
    sc = cluster_scene()
    dense = Simulation(sc, jacobian="dense").system
    blocks = Simulation(sc, jacobian="blocks").system
    y = np.asarray(dense.state_from_positions(sc.initial_positions))
    jd = np.asarray(dense.jacobian(0.0, y))
    data, rows, ptr = blocks.jacobian_sparse(0.0, y)
    from scipy.sparse import csc_matrix

    jb = csc_matrix((data, rows, ptr), shape=jd.shape).toarray()
    pair = np.arange(4 * N)  # fibers 0 and 1, two planar entries per bead
    np.testing.assert_allclose(
        jb[np.ix_(pair, pair)], jd[np.ix_(pair, pair)], rtol=0, atol=1e-2 * abs(jd).max()
    )
    assert not np.array_equal(jb[np.ix_(pair, pair)], jd[np.ix_(pair, pair)])
    assert np.count_nonzero(jb[pair][:, 4 * N :]) == 0  # no coupling to the other clusters
    assert abs(jd[pair][:, 4 * N :]).max() > 0  # which the dense Jacobian has


@pytest.mark.parametrize("integrator", ["scipy", "rust"])
def test_block_jacobian_gives_the_dense_trajectory_to_the_tolerance(integrator: str) -> None:
    """The Jacobian only steers Newton's iteration (SPEC §4.4): at rtol = 1e-6 the block run is
    as accurate as the dense one, both measured against a dense run at rtol = 1e-10 (the
    error of a run is its local errors, ~rtol, accumulated; the block run may not exceed
    twice the dense run's error plus 10 rtol L)."""
    sc = cluster_scene()
    t_end, rtol = 2.0, 1e-6
    ref = Simulation(sc, integrator=integrator, jacobian="dense", rtol=1e-10, atol=1e-12)
    x_ref = ref.run(t_end, 5).positions
    err = {}
    for jac in ("dense", "blocks"):
        res = Simulation(sc, integrator=integrator, jacobian=jac, rtol=rtol).run(t_end, 5)
        assert res.status == "completed"
        err[jac] = float(np.abs(res.positions - x_ref).max())
    assert err["dense"] < 1e-3
    assert err["blocks"] <= 2 * err["dense"] + 10 * rtol, err


# ----------------------------------------------------------------------------------------------
# A pair of side-by-side fibers settles faster than one
# ----------------------------------------------------------------------------------------------


def line_stokeslet_speedup(d: float, n_quad: int = 400) -> float:
    """Extra settling speed (units ``W / eta``) of a straight horizontal fiber of length 1 from
    a parallel one a distance ``d`` above or below it, both of weight ``F^G = 1`` spread
    uniformly: the leading-order (Stokeslet) interaction of slender-body theory, ``(1/L^2)
    int int G_yy(s - s', d) ds ds'`` with ``G_yy = (1 + d^2/r^2) / (8 pi eta r)``, ``r^2 = (s
    - s')^2 + d^2``, by the midpoint rule."""
    s = (np.arange(n_quad) + 0.5) / n_quad - 0.5
    dx = s[:, None] - s[None, :]
    r = np.sqrt(dx**2 + d**2)
    return float(np.mean((1 + d**2 / r**2) / (8 * math.pi * r)))


@pytest.mark.parametrize("d", [0.25, 0.5, 1.0])
def test_two_fibers_side_by_side_settle_faster_than_one(d: float) -> None:
    """Two parallel horizontal fibers, one ``d`` above the other, settle faster than one alone
    (the classical result for a sedimenting pair: each is carried by the other's Stokeslet
    field; Batchelor 1970 for slender bodies, the rod-pair problem of Jung, Spagnolie & Shelley
    2006). At t = 0 the fibers are straight (no elastic force), so the speed-up is the RPY sum
    of one fiber's bead weights at the other's beads, which must match the line-Stokeslet
    integral to the discretisation (bead spacing 2a against a line, relative O(a/d)) and the
    finite-size terms of RPY (relative O((a/d)^2)): 2 (a/d) + (a/d)^2 allowed."""
    one = Simulation(Scene(fibers=[fiber(straight(0.0, 0.0), Be=1.0)]))
    pair = Simulation(
        Scene(fibers=[fiber(straight(0.0, 0.0), Be=1.0), fiber(straight(0.0, d), Be=1.0)])
    )
    v1 = np.asarray(one.fiber_velocities(one.initial_positions))[:, 1].mean()
    v2 = np.asarray(pair.fiber_velocities(pair.initial_positions))[:, 1].reshape(2, N).mean(1)
    assert v1 < 0 and np.all(v2 < v1)  # both fall faster than one alone
    expected = line_stokeslet_speedup(d)
    tol = 2 * (A / d) + (A / d) ** 2
    for v in v2:
        assert abs((v1 - v) - expected) <= tol * expected, (v1 - v, expected)
    # And they keep doing so: over 2 T (Be = 1: nearly rigid), the pair's centres of mass fall
    # farther than the single fiber's.
    r1 = one.run(2.0, 3)
    r2 = pair.run(2.0, 3)
    drop1 = -np.diff(fiberrs.analysis.center_of_mass(r1)[[0, -1], 1])[0]
    for k in range(2):
        com = fiberrs.analysis.center_of_mass(r2, fiber=k)
        assert com[0, 1] - com[-1, 1] > drop1


# ----------------------------------------------------------------------------------------------
# Collisions between fibers
# ----------------------------------------------------------------------------------------------


def floor_scene(weight_top: float, repulsion: float = 4.0) -> Scene:
    """Fiber 0 lying on a floor (a no-slip wall at y = 0), fiber 1 crossing above it at 0.5 rad,
    falling onto it with weight ``weight_top``."""
    bottom = fiber(straight(0.0, 1.2 * A), Be=50.0)
    top = fiber(straight(0.05, 0.3, angle=0.5), Be=50.0, weight=weight_top)
    return Scene(
        fibers=[bottom, top],
        wall=Wall(point=(0.0, 0.0, 0.0), normal=(0.0, 1.0, 0.0)),
        repulsion_strength=repulsion,
    )


def test_a_fiber_falling_onto_another_never_passes_through_it() -> None:
    sim = Simulation(floor_scene(weight_top=5.0))
    res = sim.run(4.0, 161)
    assert res.status == "completed"
    breach = sim.system.breach_ratio
    touching = 0
    for k in range(res.n_frames):
        closest = sim.system.closest_contact(res.positions[k])
        contacts = sim.system.fiber_contacts_frames(res.positions[k])
        if contacts[0, 1]:
            touching += 1
        if closest is not None and closest["kind"] == "fiber":
            assert closest["ratio"] > breach
    assert touching > 20  # they did collide, for many frames
    # The top fiber rests on the bottom one: the bead of the top fiber above the bottom fiber's
    # middle is still above it (it did not pass through).
    last = res.positions[-1]
    bottom, top = last[:N], last[N:]
    j = int(np.argmin(np.abs(top[:, 0] - bottom[N // 2, 0])))
    assert top[j, 1] > bottom[N // 2, 1] + 2 * A * breach


def test_a_collision_too_strong_for_the_contact_law_is_a_named_failure() -> None:
    # A weight of 400 F^G pressing with a contact law of strength 0.05 F^G.
    sim = Simulation(floor_scene(weight_top=400.0, repulsion=0.05))
    with pytest.raises(FiberPenetrationError) as info:
        sim.run(2.0, 81)
    err = info.value
    assert sorted(err.fibers) == [0, 1]
    assert all(0 <= b < N for b in err.beads)
    assert "fiber 0 bead" in str(err) and "fiber 1 bead" in str(err)
    assert err.result is not None and err.result.status == "failed"
    assert err.result.n_frames >= 1  # the frames before the failure are kept
    assert isinstance(err, fiberrs.ContactPenetrationError)


def test_a_suspension_from_toml_runs_and_is_analysed_from_the_command_line(tmp_path) -> None:
    """``[suspension]`` → ``fiberrs run`` → ``fiberrs info --suspension`` (summary and one row
    per fiber) and ``fiberrs plot --kind suspension``."""
    import json

    from click.testing import CliRunner
    from fiberrs.cli import cli

    case = tmp_path / "susp.toml"
    case.write_text(
        '[[obstacles]]\ntype = "conformal"\nK = 0.0\nwidth = 0.5\nbead_radius = 0.0625\n'
        "ds_over_C = 0.05\n\n[suspension]\nn_fibers = 3\nn_beads = 16\nBe = 100.0\n"
        'region = [-1.0, 1.0, 0.6, 2.0]\nseed = 2\n\n[solver]\nintegrator = "rust"\n\n'
        "[run]\nt_end = 1.0\nn_frames = 5\n"
    )
    run = CliRunner().invoke(cli, ["run", str(case), "-o", str(tmp_path / "s.h5")])
    assert run.exit_code == 0, run.output
    info = CliRunner().invoke(cli, ["info", str(tmp_path / "s.h5"), "--suspension", "--json"])
    assert info.exit_code == 0, info.output
    data = json.loads(info.output)
    assert data["summary"]["n_fibers"] == 3 and len(data["fibers"]) == 3
    assert {r["fiber"] for r in data["fibers"]} == {0, 1, 2}
    text = CliRunner().invoke(cli, ["info", str(tmp_path / "s.h5"), "--suspension"])
    assert "[suspension summary]" in text.output and "[fibers]" in text.output
    plot = CliRunner().invoke(
        cli, ["plot", str(tmp_path / "s.h5"), "--kind", "suspension", "-o", str(tmp_path / "p.png")]
    )
    assert plot.exit_code == 0, plot.output
    assert (tmp_path / "p.png").stat().st_size > 10_000
