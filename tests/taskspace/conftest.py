"""Shared fixtures of the taskspace tests: the real Schunk robot, a real GPISP belief on a sphere
near the hand, the table proximities, an analytic sphere surface, and the finite-difference
machinery (belief re-read at every perturbed configuration, as TrajectoryProblem does)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from uagrasp.gpisp.model import GPISP
from uagrasp.robot import Kinematics, ProximityModel, Robot, default_table
from uagrasp.taskspace.surface import read_surface
from uagrasp.taskspace.tasks import KnotStates, TaskVariable

# A sphere just in front of the hand at home (the fingertips are 2-5 cm from its surface).
SPHERE_CENTER = np.array([0.03, -0.73, 0.88])
SPHERE_RADIUS = 0.04


@dataclass(frozen=True)
class Reading:
    mean: np.ndarray
    gradient: np.ndarray
    variance: np.ndarray
    variance_gradient: np.ndarray


class AnalyticSphere:
    """psi = |x - c| - r (unit radial gradient, exact signed distance), and a smooth variance
    V = vmax * (1 - exp(-|x - a|^2 / (2 s^2))) that grows away from an anchor point a, so the
    variance TV has somewhere to go. Implements the taskspace.SurfaceModel protocol."""

    def __init__(self, center: np.ndarray, radius: float, anchor: np.ndarray | None = None,
                 scale: float = 0.05, vmax: float = 1.0):
        self.c = np.asarray(center, float)
        self.r = float(radius)
        self.a = (self.c + np.array([0.0, 0.0, self.r]) if anchor is None
                  else np.asarray(anchor, float))
        self.s = float(scale)
        self.vmax = float(vmax)

    @property
    def max_variance(self) -> float:
        return self.vmax

    observations = None  # an analytic surface has no contacts

    def query_mean_gradient(self, points: np.ndarray) -> Reading:
        return self.query(points)

    def query(self, points: np.ndarray) -> Reading:
        x = np.asarray(points, float).reshape(-1, 3)
        d = x - self.c
        rad = np.linalg.norm(d, axis=1)
        grad = d / np.maximum(rad, 1e-12)[:, None]
        e = x - self.a
        w = np.exp(-np.sum(e * e, axis=1) / (2 * self.s ** 2))
        var = self.vmax * (1 - w)
        vgrad = self.vmax * w[:, None] * e / self.s ** 2
        return Reading(rad - self.r, grad, var, vgrad)

    def hessian(self, points: np.ndarray) -> np.ndarray:
        """Exact Hessian of psi, (m, 3, 3): (I - u u^T) / |x - c|."""
        d = np.asarray(points, float).reshape(-1, 3) - self.c
        rad = np.linalg.norm(d, axis=1)
        u = d / rad[:, None]
        return (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / rad[:, None, None]


@pytest.fixture(scope="session")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="session")
def sphere_gp() -> GPISP:
    """A real GPISP with 8 contacts on one cap of the sphere (the side facing the hand), so
    psi, grad psi, V and grad V are all non-trivial at the hand's frames."""
    rng = np.random.default_rng(7)
    toward_hand = np.array([0.0, 1.0, 0.0])
    dirs = toward_hand + 0.6 * rng.normal(size=(8, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gp = GPISP()
    gp.add(SPHERE_CENTER + SPHERE_RADIUS * dirs, dirs)
    return gp


@pytest.fixture(scope="session")
def sensed_gp() -> GPISP:
    """The sphere's GPISP with every observation type of issue 33 (experiments.sensing): 8
    pad contacts, 3 wrench-localised contacts with their larger noise, and 6 value-only
    free-space observations between the sphere and the hand (f = 0.02..0.07)."""
    rng = np.random.default_rng(11)
    toward_hand = np.array([0.0, 1.0, 0.0])
    dirs = toward_hand + 0.6 * rng.normal(size=(11, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gp = GPISP()
    gp.add(SPHERE_CENTER + SPHERE_RADIUS * dirs[:8], dirs[:8])
    gp.add(SPHERE_CENTER + (SPHERE_RADIUS + 0.003) * dirs[8:], dirs[8:] + 0.05,
           value_noise_std=0.02, gradient_noise_std=3.0)
    free = toward_hand + 0.5 * rng.normal(size=(6, 3))
    free /= np.linalg.norm(free, axis=1, keepdims=True)
    depth = np.linspace(0.02, 0.07, 6)
    gp.add_values(SPHERE_CENTER + (SPHERE_RADIUS + depth)[:, None] * free, depth, 0.01)
    return gp


@pytest.fixture(scope="session")
def analytic_sphere() -> AnalyticSphere:
    return AnalyticSphere(SPHERE_CENTER, SPHERE_RADIUS)


@pytest.fixture(scope="session")
def make_analytic_sphere():
    """The AnalyticSphere class, for tests that place their own."""
    return AnalyticSphere


@pytest.fixture(scope="session")
def table_proximity(robot: Robot) -> ProximityModel:
    return ProximityModel(robot, [default_table()])


def near_home(robot: Robot, rng: np.random.Generator, spread: float = 0.25) -> np.ndarray:
    """A configuration near home (the hand stays near the sphere), strictly inside the limits."""
    span = robot.upper - robot.lower
    lo, up = robot.lower + 0.02 * span, robot.upper - 0.02 * span
    return np.clip(robot.home + rng.uniform(-spread, spread, robot.nv), lo, up)


def evaluate_tv(robot: Robot, kinematics: Kinematics, tv: TaskVariable, q: np.ndarray,
                surface: object | None) -> tuple[np.ndarray, np.ndarray]:
    """phi (d,) and J (d, nv) at one configuration, the belief read exactly as
    TrajectoryProblem.evaluate reads it (request -> read_surface -> value)."""
    knots = KnotStates.stack([kinematics.state(q)])
    request = tv.request(knots)
    reading = None
    if request is not None:
        reading = read_surface(surface, [request])[0]
    phi, J = tv.value(knots, reading)
    return phi[0], J[0]


def fd_jacobian(robot: Robot, kinematics: Kinematics, tv: TaskVariable, q: np.ndarray,
                surface: object | None, eps: float) -> np.ndarray:
    """Central differences of phi in the tangent space: q (+/-) eps e_j via pin.integrate."""
    cols = []
    for j in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[j] = eps
        qp = pin.integrate(robot.model, q, dq)
        qm = pin.integrate(robot.model, q, -dq)
        fp, _ = evaluate_tv(robot, kinematics, tv, qp, surface)
        fm, _ = evaluate_tv(robot, kinematics, tv, qm, surface)
        cols.append((fp - fm) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.fixture(scope="session")
def kinematics(robot: Robot) -> Kinematics:
    return Kinematics(robot)


@pytest.fixture(scope="session")
def fd():
    """The finite-difference helpers, as a namespace for the test modules."""
    class _FD:
        evaluate = staticmethod(evaluate_tv)
        jacobian = staticmethod(fd_jacobian)
        near_home = staticmethod(near_home)
    return _FD
