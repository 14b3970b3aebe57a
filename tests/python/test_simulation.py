"""Cases, simulations and the physics checks of SPEC §6.4, §8.3, §8.4, §8.6."""

from __future__ import annotations

import fiberrs
import numpy as np
import pytest
from fiberrs import Case, Simulation, analysis, catalog, rigid_settling_speed
from fiberrs.case import straight_fiber

# SPEC §6.4 [computed]: (N_F, V_perp eta/W, V_par/V_perp)
RIGID_TABLE = [
    (20, 0.32163, 1.4716),
    (32, 0.35894, 1.5216),
    (64, 0.41442, 1.5831),
    (75, 0.42715, 1.5954),
    (127, 0.46948, 1.6319),
]


@pytest.mark.parametrize(("n", "v_perp", "ratio"), RIGID_TABLE)
def test_rigid_rod_settling_speeds(n: int, v_perp: float, ratio: float) -> None:
    # Same model as the reference: 1e-4 relative (table precision is 5 digits).
    assert rigid_settling_speed(n) == pytest.approx(v_perp, rel=1e-4)
    v_par = rigid_settling_speed(n, orientation="parallel")
    assert v_par / rigid_settling_speed(n) == pytest.approx(ratio, rel=1e-4)


def test_tilted_rigid_rod_velocity() -> None:
    """SPEC §8.3: N_F = 75 at 45 degrees moves with (3.1958, -13.9313) W/(8 pi eta)."""
    u = fiberrs.rigid_rod_velocity(75, np.pi / 4) * 8 * np.pi
    np.testing.assert_allclose(u, [3.1958, -13.9313], atol=1e-4)


def test_nearly_rigid_fiber_settles_at_v_perp_without_deforming() -> None:
    case = Case(n_beads=20, Be=0.5, with_obstacle=False, initial_shape="straight", Dy_over_L=0.0)
    sim = Simulation(case)
    res = sim.run(2.0, n_frames=5)
    v = np.linalg.norm(sim.fiber_velocities(res.positions[-1]).mean(axis=0))
    # Be = 0.5: the sag is ~ 3.5e-4 L (linear in Be, SPEC §8.4), so V/V_perp = 1 to 1e-4.
    assert v / sim.v_perp == pytest.approx(1.0, abs=2e-4)
    sag, _ = analysis.sag_and_width(res, -1)
    assert abs(sag) < 1e-3


# SPEC §8.4 [computed] (independent numpy/scipy implementation of the same model).
EQUILIBRIUM_TABLE = [
    (75, 200.0, 1.0720, 0.1975, 0.8846),
    (75, 1000.0, 1.4301, 0.4066, 0.3432),
    (75, 10.0, 1.0001, 0.0071, 0.9865),
    (64, 200.0, 1.0779, 0.2057, 0.8726),
]


@pytest.mark.parametrize(("n", "Be", "v_ratio", "sag", "width"), EQUILIBRIUM_TABLE)
def test_free_fiber_equilibrium(
    n: int, Be: float, v_ratio: float, sag: float, width: float
) -> None:
    shape = fiberrs.equilibrium_shape(n, Be)
    case = Case(n_beads=n, Be=Be, with_obstacle=False, initial_shape=shape, Dy_over_L=0.0)
    sim = Simulation(case)
    u = sim.fiber_velocities(sim.initial_positions).mean(axis=0)
    # The table is stationary to 4 digits: tolerance of two units in the last digit.
    assert np.linalg.norm(u) / sim.v_perp == pytest.approx(v_ratio, abs=2e-4)
    got_sag = (shape[0, 1] + shape[-1, 1]) / 2 - shape[n // 2, 1]
    assert got_sag == pytest.approx(sag, abs=2e-4)
    assert abs(shape[-1, 0] - shape[0, 0]) == pytest.approx(width, abs=2e-4)
    # U-shape, ends up, perpendicular to gravity: no horizontal drift.
    assert abs(u[0]) < 1e-10


def test_equilibrium_shape_is_cached_on_disk(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FIBERRS_CACHE_DIR", str(tmp_path))
    from fiberrs import simulation

    simulation._EQUILIBRIUM_CACHE.clear()
    a = fiberrs.equilibrium_shape(16, 123.0)
    assert list((tmp_path / "equilibrium").glob("*.npy"))
    simulation._EQUILIBRIUM_CACHE.clear()
    np.testing.assert_array_equal(fiberrs.equilibrium_shape(16, 123.0), a)


def small_case(**kw) -> Case:
    params = dict(
        n_beads=24, Be=50.0, xi=1.5, alpha=2.0, ds_over_C=0.02, Dy_over_L=0.8, Dx_over_L=0.1
    )
    params.update(kw)
    return Case(**params)


def test_energy_never_increases_with_an_obstacle() -> None:
    """SPEC §4.3: dPhi/dt = -F' M_eff F' <= 0."""
    sim = Simulation(small_case(), rtol=1e-8, atol=1e-10)
    res = sim.run(6.0, n_frames=121)
    energy = np.array([sim.energy(p) for p in res.positions])
    assert analysis.contact_mask(res).any(), "the run must touch the obstacle"
    scale = abs(energy[0] - energy[-1])
    assert np.all(np.diff(energy) <= 1e-6 * scale)


def test_symmetric_drop_keeps_mirror_symmetry() -> None:
    """SPEC §8.6: D_x = 0 keeps x_cm = 0 and mirror symmetry; on a circle it ends trapped with
    the repulsion carrying the weight.

    The case is one whose symmetric trapped state is stable (Be = 200, xi = 3): for a stiffer
    fiber on a wider obstacle (e.g. Be = 50, xi = 1.5) the symmetric state is unstable and the
    round-off asymmetry (1e-16) grows exponentially until the fiber slides off, as it should.
    """
    sim = Simulation(small_case(Dx_over_L=0.0, Be=200.0, xi=3.0))
    res = sim.run(16.0, n_frames=33)
    x = res.positions[:, :, 0]
    assert np.abs(analysis.center_of_mass(res)[:, 0]).max() < 1e-10
    np.testing.assert_allclose(x, -x[:, ::-1], atol=1e-10)
    forces = res.forces(res.n_frames - 1)
    total = forces["repulsion"].sum(axis=0)
    # Steady trapped state (SPEC §4.3): sum F^R = F^G y (F^G = 1), to the residual speed.
    assert total[1] == pytest.approx(1.0, abs=1e-3)
    assert analysis.speed(res)[-1] < 1e-3 * res.v_perp


def test_small_gliding_run() -> None:
    sim = Simulation(small_case(Dx_over_L=0.3, Be=20.0))
    res = sim.run(20.0, n_frames=201)
    assert res.status == "completed"
    assert analysis.classify(res) == "glided"
    shift = analysis.lateral_shift(res)
    assert shift.delta_x > 0.1  # drifts to the side it was released on
    assert analysis.speed(res).min() < 0.9 * res.v_perp  # slowed down on contact


def test_set2_trapping_event() -> None:
    """SPEC §8.7.2 (Set II): the fiber slows continuously and stays trapped, asymmetrically."""
    case = catalog.case("set2-trapping")
    res = Simulation(case).run(16.0, n_frames=161)
    assert analysis.classify(res) == "trapped"
    speed = analysis.speed(res) / res.v_perp
    assert speed[-1] < 1e-3
    x = res.positions[-1, :, 0]
    assert abs(x.mean()) > 1e-3  # asymmetric trapped state


def test_case_validation_names_the_parameter() -> None:
    for kw, name in [
        ({"Be": -3}, "Be"),
        ({"K": 1.0}, "K"),
        ({"n_rings": 2}, "n_rings"),
        ({"n_beads": 2}, "n_beads"),
        ({"xi": 0}, "xi"),
        ({"alpha": float("nan")}, "alpha"),
        ({"ds_over_C": 0.9}, "ds_over_C"),
        ({"initial_shape": "curly"}, "initial_shape"),
        ({"initial_shape": np.zeros((3, 3))}, "initial_shape"),
    ]:
        with pytest.raises(ValueError, match=name):
            Case(**kw)


def test_fiber_starting_in_the_obstacle_is_refused() -> None:
    with pytest.raises(ValueError, match="obstacle"):
        Simulation(small_case(Dy_over_L=0.0, initial_shape="straight"))


def test_obstacle_a_bead_slips_through_is_refused() -> None:
    with pytest.raises(ValueError, match="slip through"):
        Simulation(small_case(ds_over_C=0.2))


def test_simulation_properties_and_velocities() -> None:
    case = small_case(initial_shape="straight")
    sim = Simulation(case)
    assert sim.initial_positions.shape == (24, 3)
    np.testing.assert_allclose(
        fiberrs.case.midpoint(sim.initial_positions), [0.1, 0.8, 0.0], atol=1e-12
    )
    assert sim.obstacle_positions.shape == (50, 3)
    assert sim.obstacle_radii.shape == (50,)
    assert np.allclose(sim.obstacle_radii, 2.0 / 48)
    u = sim.fiber_velocities(sim.initial_positions)
    assert u.shape == (24, 3) and np.all(u[:, 1] < 0)


def test_hand_built_scene_with_two_fibers() -> None:
    a = 1 / 40
    f1 = fiberrs.Fiber(straight_fiber(20, a) + [0, 1.0, 0], a, 1 / 100, 1.0)
    f2 = fiberrs.Fiber(straight_fiber(20, a) + [0.3, 1.6, 0], a, 1 / 100, 1.0)
    obstacle = fiberrs.conformal_obstacle(0.0, 0.5, 2 * a, ds_over_C=0.02)
    scene = fiberrs.Scene(fibers=[f1, f2], obstacles=[obstacle])
    sim = Simulation(scene)
    res = sim.run(1.0, n_frames=3)
    assert res.positions.shape == (3, 40, 3)
    assert res.fiber_offsets == [0, 20, 40]
    # Hydrodynamic interaction: the pair settles faster than a lone fiber.
    lone = Simulation(fiberrs.Scene(fibers=[f1], obstacles=[obstacle]))
    assert sim.fiber_velocities(sim.initial_positions)[:20, 1].mean() < (
        lone.fiber_velocities(lone.initial_positions)[:, 1].mean()
    )


def test_run_arguments_are_validated() -> None:
    sim = Simulation(small_case(initial_shape="straight"))
    with pytest.raises(ValueError, match="t_end"):
        sim.run(-1.0)
    with pytest.raises(ValueError, match="n_frames"):
        sim.run(1.0, n_frames=1)
    with pytest.raises(ValueError, match="rtol"):
        sim.run(1.0, rtol=0.0)
    with pytest.raises(ValueError, match="atol"):
        Simulation(small_case(initial_shape="straight"), atol=-1.0)


def test_resume_continues_the_same_trajectory() -> None:
    sim = Simulation(small_case(), rtol=1e-8, atol=1e-10)
    full = sim.run(6.0, n_frames=13)
    first = sim.run(3.0, n_frames=7)
    rest = sim.run(
        6.0,
        frame_times=full.times[7:],
        t_start=first.times[-1],
        start_positions=first.positions[-1],
    )
    np.testing.assert_allclose(rest.positions[-1], full.positions[-1], atol=1e-6)


def test_solver_statistics_are_reported() -> None:
    res = Simulation(small_case(initial_shape="straight")).run(1.0, n_frames=3)
    s = res.stats
    assert s.n_steps > 0 and s.n_rhs >= s.n_steps and s.n_lu >= 1 and s.wall_time > 0
    assert s.n_jacobian >= 1


class _CallbackBug(Exception):
    """An exception of the user's code (not a fiberrs error)."""


@pytest.mark.parametrize("hook", ["on_frame", "on_step"])
def test_callback_exception_propagates_unchanged(hook: str) -> None:
    """An exception raised by ``on_frame``/``on_step`` is the user's, not a solver failure:
    it leaves ``run`` as itself (also a ``ValueError``, which the solver guard catches for the
    core's errors), never as a ``SimulationError``."""
    from cases import FAST

    class UserValueError(_CallbackBug, ValueError):
        pass

    calls = []

    def callback(*args: object) -> None:
        calls.append(args)
        if len(calls) == 3:
            raise UserValueError("from the callback")

    sim = Simulation(Case(**FAST))
    with pytest.raises(UserValueError, match="from the callback") as info:
        sim.run(4.0, 21, **{hook: callback})
    assert not isinstance(info.value, fiberrs.SimulationError)
    assert len(calls) == 3


def test_keyboard_interrupt_propagates_with_the_partial_result() -> None:
    """Ctrl-C inside a run (here raised by ``on_frame`` at frame 3) stops a Python loop over
    runs: ``KeyboardInterrupt`` leaves ``run`` with the frames computed so far attached."""
    from cases import FAST

    def on_frame(k: int, t: float, positions: np.ndarray) -> None:
        if k == 3:
            raise KeyboardInterrupt

    sim = Simulation(Case(**FAST))
    with pytest.raises(KeyboardInterrupt) as info:
        sim.run(4.0, 21, on_frame=on_frame)
    res = info.value.result
    assert res.status == "interrupted"
    # frames 0..3 were recorded before on_frame(3) raised
    assert 3 <= res.n_frames <= 4
    np.testing.assert_array_equal(res.times, np.linspace(0, 4, 21)[: res.n_frames])
    assert info.value.time == res.times[-1]
    assert res.stats.n_steps > 0 and res.stats.n_rhs > 0


def test_bdf_uses_the_rust_lu(monkeypatch: pytest.MonkeyPatch) -> None:
    """simulation.py replaces scipy BDF's ``lu``/``solve_lu`` by the Rust LU and progress.py
    reads ``h_abs``/``order``: both are scipy internals (pinned range in pyproject.toml). Every
    Newton matrix must be factorized by ``_core.lu_factor`` and scipy's own LU never called."""
    import scipy.integrate._ivp.bdf as bdf
    from cases import FAST
    from fiberrs import _core

    factored: list[int] = []
    solved: list[int] = []
    real_factor = _core.lu_factor

    class CountingFactor:
        def __init__(self, a: np.ndarray) -> None:
            factored.append(a.shape[0])
            self.inner = real_factor(a)

        def solve(self, b: np.ndarray) -> np.ndarray:
            solved.append(b.shape[0])
            return self.inner.solve(b)

    def scipy_lu(*args: object, **kwargs: object) -> None:
        raise AssertionError("scipy's LU was called instead of the Rust LU")

    monkeypatch.setattr(_core, "lu_factor", CountingFactor)
    monkeypatch.setattr(bdf, "lu_factor", scipy_lu)
    monkeypatch.setattr(bdf, "lu_solve", scipy_lu)
    steps: list[tuple[float, int]] = []
    sim = Simulation(Case(**FAST))
    res = sim.run(2.0, 5, on_step=lambda s: steps.append((float(s.h_abs), int(s.order))))
    assert res.status == "completed"
    n = sim.system.n_dof
    assert len(factored) == res.stats.n_lu > 0 and set(factored) == {n}
    assert len(solved) >= res.stats.n_steps > 0 and set(solved) == {n}
    assert len(steps) == res.stats.n_steps
    assert all(h > 0 and 1 <= order <= 5 for h, order in steps)


def test_system_is_an_attribute_of_simulation_and_result() -> None:
    """One convention: ``Simulation.system`` and ``Result.system`` are attributes; the old
    ``Result.system()`` spelling returns the same object with a DeprecationWarning."""
    from cases import FAST

    sim = Simulation(Case(**FAST))
    res = sim.run(0.5, 2)
    assert res.system is sim.system
    with pytest.warns(DeprecationWarning, match="property"):
        assert res.system() is sim.system
