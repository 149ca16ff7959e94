"""Finite-difference Jacobian checks: a registry of cases, one or more per task-variable class,
and a test that fails when a concrete TaskVariable subclass has no case.

FD = central differences in the tangent space (pin.integrate), at seeded random configurations
near home (the hand stays near the belief so psi, grad psi and V are non-trivial), with the
belief re-read at every perturbed configuration through request() -> read_surface().
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from uagrasp import kernels, taskspace
from uagrasp.geometry import tangential
from uagrasp.robot import HandSpec, ProximityModel
from uagrasp.robot.kinematics import Kinematics
from uagrasp.taskspace.surface import read_surface
from uagrasp.taskspace.tasks import (
    BeliefCollision,
    CollisionAvoidance,
    FingertipVariance,
    FrameAcceleration,
    FrameVelocity,
    HeightTarget,
    JointAcceleration,
    JointLimits,
    JointVelocity,
    KnotStates,
    PositionTarget,
    Posture,
    SurfaceAlignment,
    SurfacePotential,
    TaskVariable,
)

HAND = HandSpec()


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def kernel_path(request):
    """Every check on both paths of the per-evaluation work (uagrasp.kernels): the compiled
    kernels and their numpy reference."""
    previous = kernels.set_kernels(request.param)
    yield request.param
    kernels.set_kernels(previous)


TESTS_DIR = Path(__file__).resolve().parents[1]
REPO_DIR = TESTS_DIR.parent


@dataclass(frozen=True)
class Case:
    """One FD case: how to build the TV (from the fixtures) and where to evaluate it.

    Attributes:
        id: the pytest id.
        cls: the TaskVariable class covered.
        make: (robot, proximity) -> TV.
        configs: (robot, rng) -> list of configurations.
        surface: "gp" (the real GPISP on the sphere), "analytic" or None.
        eps: FD step, radians.
        rtol, atol: tolerances on |J - J_fd| (atol in units of phi per radian).
        min_active: hinge TVs: at least this many non-zero rows over the configurations (so the
            case actually checks something).
    """

    id: str
    cls: type
    make: Callable
    configs: Callable
    surface: str | None = "gp"
    eps: float = 1e-6
    rtol: float = 1e-6
    atol: float = 1e-8
    min_active: int = 0


def _near_home(n: int, spread: float = 0.15):
    def configs(robot, rng):
        span = robot.upper - robot.lower
        lo, up = robot.lower + 0.06 * span, robot.upper - 0.06 * span
        return [np.clip(robot.home + rng.uniform(-spread, spread, robot.nv), lo, up)
                for _ in range(n)]
    return configs


def _near_limits(robot, rng):
    """Half the coordinates inside the 5 % limit band (alternating sides), the rest mid-range:
    JointLimits has active rows on both sides, none near its switch."""
    span = robot.upper - robot.lower
    out = []
    for _ in range(3):
        q = robot.lower + rng.uniform(0.3, 0.7, robot.nv) * span
        k = rng.permutation(robot.nv)[: robot.nv // 2]
        low = k[::2]
        high = k[1::2]
        q[low] = robot.lower[low] + rng.uniform(0.005, 0.03, low.size) * span[low]
        q[high] = robot.upper[high] - rng.uniform(0.005, 0.03, high.size) * span[high]
        out.append(q)
    return out


def _lower_arm(robot, rng):
    """Configurations that bring the arm down toward the table (j2, j4 bent) so several
    body-table pairs are inside the margin, with a random perturbation."""
    out = []
    for _ in range(3):
        q = robot.home.copy()
        q[1], q[3] = 0.3, -0.9
        q += rng.uniform(-0.1, 0.1, robot.nv)
        span = robot.upper - robot.lower
        out.append(np.clip(q, robot.lower + 0.06 * span, robot.upper - 0.06 * span))
    return out


def _into_table(robot, rng):
    """The fingers pushed 1-4 cm into the table (negative signed distances, EPA's branch)."""
    out = []
    for _ in range(2):
        q = robot.home.copy()
        q[1], q[3], q[7] = 0.5, -0.5, 0.3
        out.append(q + rng.uniform(-0.02, 0.02, robot.nv))
    return out


CASES = [
    Case("posture", Posture,
         lambda robot, prox: Posture("posture", precision=2.0, reference=tuple(robot.home + 0.1),
                                     weights=tuple(np.linspace(0.5, 2.0, robot.nv))),
         _near_home(2), surface=None),
    Case("position_target", PositionTarget,
         lambda robot, prox: PositionTarget("reach", target=(0.0, -0.6, 0.75, 0.05, -0.65, 0.7),
                                            points=(HAND.palm_center, HAND.fingertips[0])),
         _near_home(2), surface=None),
    Case("height_target", HeightTarget,
         lambda robot, prox: HeightTarget("tips_height", target=(0.72, 0.75, 0.7),
                                          points=HAND.fingertips),
         _near_home(2), surface=None),
    Case("joint_limits", JointLimits,
         lambda robot, prox: JointLimits("limits", lower=tuple(robot.lower),
                                         upper=tuple(robot.upper), margin=0.05),
         _near_limits, surface=None, min_active=6),
    Case("table_collision", CollisionAvoidance,
         lambda robot, prox: CollisionAvoidance("table", proximity=prox, margin=0.2),
         _lower_arm, surface=None, eps=1e-5, rtol=1e-5, atol=1e-7, min_active=6),
    # One margin per pair (the fingers nearer the table than the arm: finger_table_relief).
    Case("table_collision_per_pair", CollisionAvoidance,
         lambda robot, prox: CollisionAvoidance(
             "table_pp", proximity=prox, margin=tuple(np.linspace(0.12, 0.2, prox.size))),
         _lower_arm, surface=None, eps=1e-5, rtol=1e-5, atol=1e-7, min_active=4),
    Case("table_collision_penetrating", CollisionAvoidance,
         lambda robot, prox: CollisionAvoidance("table", proximity=prox, margin=0.03),
         _into_table, surface=None, eps=1e-5, rtol=1e-5, atol=1e-7, min_active=6),
    Case("belief_collision_active", BeliefCollision,
         lambda robot, prox: BeliefCollision(
             "belief", point_frames=(HAND.wrist, HAND.wrist, HAND.palm_center),
             offsets=((0.0, 0.0, -0.08), (0.01, 0.02, 0.03), (0.0, 0.03, 0.0)),
             margins=(10.0, 10.0, 10.0)),
         _near_home(3), min_active=9),
    Case("surface_potential_tips", SurfacePotential,
         lambda robot, prox: SurfacePotential("tips", points=HAND.fingertips),
         _near_home(3)),
    Case("surface_potential_palm", SurfacePotential,
         lambda robot, prox: SurfacePotential("palm", target=0.02, points=(HAND.palm_center,)),
         _near_home(2)),
    # On a GPISP the Hessian of psi is analytic (query_mean_hessian): default tolerances. The
    # analytic sphere has none, so read_surface differentiates grad psi centrally (step
    # 1e-4 m); its O(h^2) error shows up there, hence rtol 1e-5.
    Case("surface_alignment_tips", SurfaceAlignment,
         lambda robot, prox: SurfaceAlignment("align", points=HAND.fingertips),
         _near_home(3)),
    Case("surface_alignment_palm_pads", SurfaceAlignment,
         lambda robot, prox: SurfaceAlignment("align_palm",
                                              points=(HAND.palm_center, *HAND.proximal_pads)),
         _near_home(2)),
    Case("surface_alignment_analytic", SurfaceAlignment,
         lambda robot, prox: SurfaceAlignment("align_a", points=HAND.fingertips),
         _near_home(2), surface="analytic", rtol=1e-5, atol=1e-7),
    Case("variance_raw", FingertipVariance,
         lambda robot, prox: FingertipVariance("var", target=1.0, points=HAND.fingertips,
                                               tangential=False, on_surface=False),
         _near_home(3)),
    Case("variance_raw_analytic", FingertipVariance,
         lambda robot, prox: FingertipVariance("var_a", target=1.0, points=HAND.fingertips,
                                               tangential=False, on_surface=False),
         _near_home(2), surface="analytic"),
    # The default variant: V at the Newton projection onto psi = 0, differentiated through the
    # projection (the analytic Hessian on a GPISP; the stencil's on the sphere: rtol 1e-5).
    Case("variance_on_surface", FingertipVariance,
         lambda robot, prox: FingertipVariance("var_s", target=1.0, points=HAND.fingertips),
         _near_home(3), atol=1e-9),
    Case("variance_on_surface_analytic", FingertipVariance,
         lambda robot, prox: FingertipVariance("var_sa", target=1.0, points=HAND.fingertips),
         _near_home(2), surface="analytic", rtol=1e-5, atol=1e-9),
]


# Issue 33: every case on a GPISP again, on one that holds every observation type the sensing
# models add (pad contacts, wrench-localised contacts with their own noise, value-only free
# space): the TVs read the same psi, V and their derivatives, whatever observed them.
SENSED_CASES = [replace(c, id=f"{c.id}_sensed", surface="gp-sensed")
                for c in CASES if c.surface == "gp"]


def _surface(kind, request):
    if kind is None:
        return None
    return request.getfixturevalue({"gp": "sphere_gp", "gp-sensed": "sensed_gp"}.get(
        kind, "analytic_sphere"))


def _switch_gap(tv, kinematics, q, surface) -> np.ndarray:
    """Per row, how far the hinge TVs are from switching (inf for smooth TVs)."""
    state = kinematics.state(q, check=False)
    if isinstance(tv, CollisionAvoidance):
        return np.abs(tv.margins - tv.proximity.compute(state, gradients=False).distance)
    if isinstance(tv, JointLimits):
        lo, up = np.asarray(tv.lower), np.asarray(tv.upper)
        m = tv.margin * (up - lo)
        return np.minimum(np.abs(q - (lo + m)), np.abs(q - (up - m)))
    if isinstance(tv, BeliefCollision):
        knots = KnotStates.stack([state])
        psi = read_surface(surface, [tv.request(knots)])[0].mean[0]
        return np.abs(np.asarray(tv.margins) - psi)
    return np.full(tv.dim(len(q)), np.inf)


@pytest.mark.parametrize("case", CASES + SENSED_CASES, ids=[c.id for c in CASES + SENSED_CASES])
def test_jacobian_matches_finite_differences(case, request, robot, kinematics, table_proximity, fd):
    tv = case.make(robot, table_proximity)
    assert isinstance(tv, case.cls) and tv.exact_jacobian
    surface = _surface(case.surface, request)
    rng = np.random.default_rng(zlib.crc32(case.id.encode()))
    active = 0
    for q in case.configs(robot, rng):
        robot.check_q(q)
        phi, J = fd.evaluate(robot, kinematics, tv, q, surface)
        J_fd = fd.jacobian(robot, kinematics, tv, q, surface, case.eps)
        assert phi.shape == (tv.dim(robot.nv),) and J.shape == (tv.dim(robot.nv), robot.nv)
        assert np.all(np.isfinite(phi)) and np.all(np.isfinite(J))
        # hinge rows within 1 mm (or 1 mrad) of their switch could flip inside the FD stencil:
        # leave them out (the seeded configurations have none today; this keeps it so).
        keep = _switch_gap(tv, kinematics, q, surface) > 1e-3
        err = np.abs(J - J_fd)[keep]
        tol = case.atol + case.rtol * np.max(np.abs(J_fd))
        assert err.max() <= tol, (
            f"{case.id}: max |J - J_fd| = {err.max():.3g} > {tol:.3g} at row/col "
            f"{np.unravel_index(err.argmax(), err.shape)}")
        active += int(np.count_nonzero(np.any(J[keep] != 0, axis=1)))
        if case.id == "table_collision_penetrating":
            assert np.min(
                table_proximity.compute(kinematics.state(q, check=False)).distance) < -0.01
        # A Jacobian that is all zeros would pass trivially; every case moves phi somewhere.
        assert np.max(np.abs(J_fd)) > 1e-3
    assert active >= case.min_active, f"{case.id}: only {active} active rows were checked"


def test_jacobian_registry_passes_surface_hessian_through(robot, kinematics, analytic_sphere):
    """read_surface's central-difference Hessian equals the analytic sphere's exact one."""
    knots = KnotStates.stack([kinematics.state(robot.home)])
    tv = SurfaceAlignment("align", points=HAND.fingertips)
    reading = read_surface(analytic_sphere, [tv.request(knots)])[0]
    exact = analytic_sphere.hessian(knots.positions[:, knots.frame(HAND.fingertips)])
    np.testing.assert_allclose(reading.hessian[0], exact, rtol=1e-5, atol=1e-6)


# --- registry completeness -----------------------------------------------------------------------

def _all_subclasses(cls: type) -> set[type]:
    out = set()
    for sub in cls.__subclasses__():
        out.add(sub)
        out |= _all_subclasses(sub)
    return out


def _is_test_local(cls: type) -> bool:
    """Defined in a test file, or dynamically (exec'd code such as the README example, a
    script's __main__): such classes cannot carry a registry case. Every TV class of the
    package tree (taskspace/, experiments/, ...) must."""
    module = inspect.getmodule(cls)
    path = getattr(module, "__file__", None)
    if path is None or getattr(module, "__name__", "") == "__main__":
        return True
    path = Path(path).resolve()
    return TESTS_DIR in path.parents or REPO_DIR not in path.parents


def uncovered(cases: list[Case], skip_test_local: bool = True) -> list[type]:
    """Concrete TaskVariable subclasses with no FD case."""
    # Import every taskspace module so a TV class in a not-yet-imported file is still seen.
    for info in pkgutil.walk_packages(taskspace.__path__, "uagrasp.taskspace."):
        importlib.import_module(info.name)
    covered = {c.cls for c in cases}
    missing = []
    for cls in _all_subclasses(TaskVariable):
        if inspect.isabstract(cls) or (skip_test_local and _is_test_local(cls)):
            continue
        if cls not in covered:
            missing.append(cls)
    return sorted(missing, key=lambda c: c.__qualname__)


def test_every_task_variable_class_has_a_case():
    missing = uncovered(CASES + WINDOW_CASES)
    assert not missing, f"task variables without a finite-difference case: {missing}"


def test_registry_check_detects_a_missing_case():
    """The completeness check can fail: a concrete class with no case is reported."""

    @dataclass(frozen=True, repr=False)
    class Uncovered(TaskVariable):
        def dim(self, nv):
            return 1

        def value(self, knots, reading):
            return np.zeros((len(knots), 1)), np.zeros((len(knots), 1, knots.nv))

    assert Uncovered not in uncovered(CASES)  # test-local classes are skipped ...
    assert Uncovered in uncovered(CASES, skip_test_local=False)  # ... and would be caught
    assert Posture in uncovered([c for c in CASES if c.cls is not Posture])


# --- the tangential variance TV (paper IV-B-2) ----------------------------------------------------

def test_tangential_variance_row_is_the_tangential_gradient(robot, kinematics, sphere_gp, fd):
    """tangential=True: phi is still V; the row is v_t^T J_lin with v_t = grad V minus its
    component along grad psi; v_t is orthogonal to grad psi; the raw row matches FD."""
    rng = np.random.default_rng(11)
    tv_t = FingertipVariance("var_t", target=1.0, points=HAND.fingertips, tangential=True,
                             on_surface=False)
    tv_raw = FingertipVariance("var", target=1.0, points=HAND.fingertips, tangential=False,
                               on_surface=False)
    assert not tv_t.exact_jacobian and tv_raw.exact_jacobian
    for q in _near_home(3)(robot, rng):
        knots = KnotStates.stack([kinematics.state(q)])
        reading = read_surface(sphere_gp, [tv_t.request(knots)])[0]
        phi_t, J_t = tv_t.value(knots, reading)
        phi_r, J_r = tv_raw.value(knots, reading)
        np.testing.assert_array_equal(phi_t, phi_r)
        # raw Jacobian = FD of V along the kinematics
        J_fd = fd.jacobian(robot, kinematics, tv_raw, q, sphere_gp, 1e-6)
        np.testing.assert_allclose(J_r[0], J_fd, rtol=0, atol=1e-5 * np.abs(J_fd).max() + 1e-7)
        # the projected 3-vector, and the row it gives
        n = reading.gradient[0]
        v = reading.variance_gradient[0]
        v_t = tangential(v, n)
        cos = (np.abs(np.sum(v_t * n, axis=1))
               / (np.linalg.norm(v_t, axis=1) * np.linalg.norm(n, axis=1)))
        assert np.all(cos < 1e-10)
        # non-trivial: the normal part was really removed
        assert np.all(np.linalg.norm(v - v_t, axis=1) > 1e-3 * np.linalg.norm(v, axis=1))
        np.testing.assert_allclose(
            v_t + np.sum(v * n, 1, keepdims=True) / np.sum(n * n, 1, keepdims=True) * n,
            v, rtol=1e-12, atol=1e-14)
        J_lin = knots.jacobians[0, knots.frame(HAND.fingertips), :3, :]
        np.testing.assert_allclose(J_t[0], np.einsum("mi,mij->mj", v_t, J_lin),
                                   rtol=1e-12, atol=1e-14)
        # the row differs from the raw one exactly by the normal part
        np.testing.assert_allclose(J_r[0] - J_t[0], np.einsum("mi,mij->mj", v - v_t, J_lin),
                                   rtol=1e-10, atol=1e-12)


def test_on_surface_variance_reads_V_at_the_projection_onto_the_belief(robot, kinematics,
                                                                        sphere_gp):
    """on_surface=True: phi = V(x - psi g/|g|^2); the projection lies closer to psi = 0; the
    row (checked against FD in the registry) is grad V(p)^T (I - D) J: on the surface it is
    the tangential part of grad V, orthogonal to grad psi (paper IV-B-2)."""
    from uagrasp.taskspace.surface import project_to_surface
    from uagrasp.taskspace.tasks.variance import projection_jacobian

    rng = np.random.default_rng(12)
    tv = FingertipVariance("var_s", target=1.0, points=HAND.fingertips)
    assert tv.on_surface and tv.exact_jacobian
    for q in _near_home(3)(robot, rng):
        knots = KnotStates.stack([kinematics.state(q)])
        reading = read_surface(sphere_gp, [tv.request(knots)])[0]
        phi, _ = tv.value(knots, reading)
        x = knots.positions[0, knots.frame(HAND.fingertips)]
        at_x = sphere_gp.query(x)
        p = project_to_surface(x, at_x.mean, at_x.gradient)
        at_p = sphere_gp.query(p)
        np.testing.assert_allclose(phi[0], at_p.variance, rtol=1e-12, atol=1e-15)
        assert np.all(np.abs(sphere_gp.query(p).mean) < np.abs(at_x.mean))
        # At psi = 0 the projection's Jacobian is the tangent projector I - g g^T / |g|^2.
        flat = replace(reading, mean=np.zeros_like(reading.mean))
        dp = projection_jacobian(flat)[0]
        g = reading.gradient[0]
        P = np.eye(3) - np.einsum("mi,mj->mij", g, g) / np.sum(g * g, 1)[:, None, None]
        np.testing.assert_allclose(dp, P, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.einsum("mij,mj->mi", dp, g), 0.0, atol=1e-12)


def test_every_exact_variance_variant_has_its_own_case(robot, table_proximity):
    """Each variant whose row claims to be d(phi)/dq is checked against the finite
    differences of its *own* value (the on-surface variant once had the tangential row of the
    unprojected value, and no case caught it). On the surface, ``tangential`` is moot: the
    value and its exact row are the same either way."""

    def variant(tv):
        return ("on_surface",) if tv.on_surface else ("at_tip", tv.tangential)

    covered = {variant(c.make(robot, table_proximity)) for c in CASES
               if c.cls is FingertipVariance}
    for tangential_row in (True, False):
        for on_surface in (True, False):
            tv = FingertipVariance("v", target=1.0, points=HAND.fingertips,
                                   tangential=tangential_row, on_surface=on_surface)
            if tv.exact_jacobian:
                assert variant(tv) in covered, variant(tv)
    assert ("at_tip", True) not in covered  # the paper's tangential row is not a gradient


# --- constraint forms and TVs over several knots --------------------------------------------------

def _window_configs(n_windows: int, spread: float = 0.15, step: float = 0.05, lower: bool = False):
    """Windows of 3 configurations near home (or with the arm lowered toward the table),
    consecutive knots ``step`` rad apart per coordinate at most."""
    def configs(robot, rng):
        span = robot.upper - robot.lower
        lo, up = robot.lower + 0.06 * span, robot.upper - 0.06 * span
        out = []
        for _ in range(n_windows):
            q = robot.home + rng.uniform(-spread, spread, robot.nv)
            if lower:
                q[1], q[3] = 0.3, -0.9
            qs = [np.clip(q + rng.uniform(-step, step, robot.nv) * j, lo, up) for j in range(3)]
            out.append(qs)
        return out
    return configs


def _self_proximity(robot):
    return ProximityModel(robot, (), self_pairs=robot.self_pairs)


WINDOW_CASES = [
    Case("joint_velocity", JointVelocity,
         lambda robot, prox: JointVelocity("qdot", weights=tuple(np.linspace(0.5, 2, robot.nv)),
                                           dt=0.1),
         _window_configs(2), surface=None),
    Case("joint_acceleration", JointAcceleration,
         lambda robot, prox: JointAcceleration("qddot", dt=0.1), _window_configs(2), surface=None),
    Case("frame_velocity", FrameVelocity,
         lambda robot, prox: FrameVelocity("palm_v", frame=HAND.palm_center, dt=0.05),
         _window_configs(2), surface=None),
    # Any frame of the model is a task frame: a link frame that is not in the HandSpec.
    Case("frame_acceleration", FrameAcceleration,
         lambda robot, prox: FrameAcceleration("link_a", frame="m6"),
         _window_configs(2), surface=None),
    Case("swept_table", CollisionAvoidance,
         lambda robot, prox: CollisionAvoidance("swept", proximity=prox, margin=0.2, swept=True,
                                                swept_margin=0.1),
         _window_configs(2, lower=True), surface=None, eps=1e-5, rtol=1e-5, atol=1e-7,
         min_active=6),
    Case("swept_self", CollisionAvoidance,
         lambda robot, prox: CollisionAvoidance("swept_self", proximity=_self_proximity(robot),
                                                margin=0.05, swept=True, swept_margin=0.05),
         _window_configs(2, spread=0.4), surface=None, eps=1e-5, rtol=1e-5, atol=1e-7,
         min_active=2),
]


def _window(kin, qs):
    return tuple(KnotStates.stack([kin.state(q, check=False)]) for q in qs)


def _window_value(tv, kin, qs, form):
    phi, J = getattr(tv, form)(_window(kin, qs), None)
    return phi[0], J[0]


@pytest.mark.parametrize("form", ["value", "constraint"])
@pytest.mark.parametrize("case", WINDOW_CASES, ids=[c.id for c in WINDOW_CASES])
def test_window_jacobian_matches_finite_differences(case, form, robot, table_proximity):
    """A TV of order k: J (d, k + 1, nv) is the derivative of phi (or of its constraint
    rows g) with respect to each knot of the window, by central differences."""
    tv = case.make(robot, table_proximity)
    assert tv.order >= 1
    names = tuple(f for f in tv.frames if f not in robot.task_frames)
    kin = Kinematics(robot, names)
    rng = np.random.default_rng(zlib.crc32(case.id.encode()))
    active = 0
    for window in case.configs(robot, rng):
        qs = window[-(tv.order + 1):]
        phi, J = _window_value(tv, kin, qs, form)
        assert J.shape == (tv.dim(robot.nv), tv.order + 1, robot.nv)
        J_fd = np.zeros_like(J)
        for a in range(tv.order + 1):
            for j in range(robot.nv):
                plus = [q.copy() for q in qs]
                minus = [q.copy() for q in qs]
                plus[a][j] += case.eps
                minus[a][j] -= case.eps
                J_fd[:, a, j] = (_window_value(tv, kin, plus, form)[0]
                                 - _window_value(tv, kin, minus, form)[0]) / (2 * case.eps)
        # rows whose hinge or activation switches inside the stencil are left out
        smooth = np.all(np.abs(J_fd - J) < 1e-2 * max(1.0, np.abs(J_fd).max()), axis=(1, 2)) \
            if isinstance(tv, CollisionAvoidance) else np.ones(len(phi), bool)
        assert smooth.mean() > 0.9, f"{case.id}: too many rows switch within the stencil"
        err = np.abs(J - J_fd)[smooth]
        tol = case.atol + case.rtol * np.max(np.abs(J_fd))
        assert err.max() <= tol, f"{case.id} {form}: max |J - J_fd| = {err.max():.3g} > {tol:.3g}"
        active += int(np.count_nonzero(np.any(J[smooth] != 0, axis=(1, 2))))
        assert np.max(np.abs(J_fd)) > 1e-3
    assert active >= case.min_active, f"{case.id}: only {active} active rows were checked"


CONSTRAINT_CASES = [c for c in CASES if c.id in ("joint_limits", "table_collision",
                                                 "table_collision_per_pair",
                                                 "table_collision_penetrating",
                                                 "belief_collision_active")]


@pytest.mark.parametrize("case", CONSTRAINT_CASES, ids=[c.id for c in CONSTRAINT_CASES])
def test_constraint_rows_match_finite_differences(case, request, robot, kinematics,
                                                  table_proximity):
    """The unhinged constraint rows g of the hinge TVs: J is dg/dq (inside the activation
    distance of a collision TV, where g is smooth) and g <= 0 exactly where the hinge phi = 0."""
    tv = case.make(robot, table_proximity)
    if isinstance(tv, CollisionAvoidance):
        tv = replace(tv, activation=float(np.max(tv.margins)) + 0.3)
    surface = _surface(case.surface, request)

    def rows(q):
        knots = KnotStates.stack([kinematics.state(q, check=False)])
        req = tv.request(knots)
        reading = read_surface(surface, [req])[0] if req is not None else None
        g, J = tv.constraint(knots, reading)
        phi, _ = tv.value(knots, reading)
        return g[0], J[0], phi[0]

    rng = np.random.default_rng(zlib.crc32(case.id.encode()) + 1)
    for q in case.configs(robot, rng):
        g, J, phi = rows(q)
        np.testing.assert_array_equal(g > 0, phi != 0)
        J_fd = np.stack([(rows(q + case.eps * e)[0] - rows(q - case.eps * e)[0]) / (2 * case.eps)
                         for e in np.eye(robot.nv)], axis=-1)
        live = np.any(J != 0, axis=1) & (_switch_gap(tv, kinematics, q, surface) > 1e-3)
        assert live.sum() >= 3
        tol = case.atol + case.rtol * np.max(np.abs(J_fd))
        assert np.abs(J - J_fd)[live].max() <= tol


def test_swept_rows_bound_the_distance_along_the_segment(robot):
    """The swept row is a sound bound: for random segments near home, the sampled minimum
    distance of every self pair along the straight segment is at least the bound
    (d0 + d1 - W a(dq)) / 2 the row keeps above the swept margin."""
    prox = _self_proximity(robot)
    tv = CollisionAvoidance("swept", proximity=prox, margin=0.01, swept=True, swept_margin=0.0)
    kin = Kinematics(robot)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(6):
        q0 = np.clip(robot.home + rng.uniform(-0.6, 0.6, robot.nv), robot.lower, robot.upper)
        q1 = np.clip(q0 + rng.uniform(-0.3, 0.3, robot.nv), robot.lower, robot.upper)
        g, _ = tv.constraint(_window(kin, [q0, q1]), None)
        P = prox.size
        bound = tv.swept_margin - g[0, P:]  # = (d0 + d1 - W a) / 2 where the row is live
        live = g[0, P:] > tv.margin - tv.reach
        d_min = np.min([prox.distances(q0 + s * (q1 - q0)) for s in np.linspace(0, 1, 41)], axis=0)
        assert np.all(d_min[live] >= bound[live] - 1e-9)
        checked += int(live.sum())
    assert checked > 10


def test_analytic_belief_hessian_equals_the_stencil_one(robot, kinematics, sphere_gp):
    """read_surface takes a GPISP's analytic Hessian (query_mean_hessian); a model without it
    gets central differences of grad psi: both agree to the stencil's truncation error."""

    class StencilOnly:  # the same GP without query_mean_hessian
        max_variance = sphere_gp.max_variance
        observations = sphere_gp.observations
        query = staticmethod(sphere_gp.query)
        query_mean_gradient = staticmethod(sphere_gp.query_mean_gradient)

    knots = KnotStates.stack([kinematics.state(robot.home)])
    tv = SurfaceAlignment("align", points=(*HAND.fingertips, HAND.palm_center))
    analytic = read_surface(sphere_gp, [tv.request(knots)])[0]
    stencil = read_surface(StencilOnly(), [tv.request(knots)])[0]
    scale = np.abs(analytic.hessian).max()
    assert scale > 1.0
    np.testing.assert_allclose(analytic.hessian, stencil.hessian, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(analytic.gradient, stencil.gradient, rtol=0, atol=1e-10)
