"""Controllers of paper IV-C and the home postures every grasp starts from.

Controllers differ in the variance task variable (paper V-A) and, by default, in the repeat
bias of IV-C, which the paper gives to "repeating explore cases" (every controller gets it
after a grasp that stopped at a self-contact, see LoopSettings): "naive" has neither,
"naive-bias" is naive with exactly explore's bias (the fair baseline), "explore" targets V_max
at every fingertip (the paper's uncertainty-aware controller), "exploit" targets 0, "mixed"
lets the thumb explore while fingers 1 and 2 exploit. "oracle" (:class:`Oracle`) reads the
truth: an upper bound for studies, never a default.

Your own controller: a :class:`Controller` (or a subclass overriding ``variance_targets``),
passed to ``run_episode`` as it is, or registered by name with :func:`register_controller`
for ``runner.run_sweep`` in the same process (a sweep's tasks carry the controller object to
their workers, so its class must be importable there: define it in a module, or in a script
guarded by ``if __name__ == "__main__":``). The command line knows the built-in controllers.
The loop reads only ``variance_targets``, ``aware`` and ``repeat_bias``::

    @dataclass(frozen=True)
    class ThumbAndIndex(Controller):
        def variance_targets(self, v_star, n_fingers):
            return [v_star] + [0.0] * (n_fingers - 2) + [v_star]

    register_controller(ThumbAndIndex("thumb-index", variance="custom", repeat_bias=True))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uagrasp.errors import InputError
from uagrasp.experiments.settings import Settings
from uagrasp.robot.model import Robot


@dataclass(frozen=True)
class Controller:
    """A controller of paper IV-C: what the variance TV targets, and who takes the random bias.

    Attributes:
        name: as on the command line.
        variance: None (no variance TV: naive), "explore" (V* at every fingertip), "exploit"
            (0 at every fingertip) or "mixed" (thumb explores, fingers 1 and 2 exploit); a
            subclass that overrides :meth:`variance_targets` names its own kind here.
        repeat_bias: takes the random approach bias of IV-C when its plan repeats the last one.
    """

    name: str
    variance: str | None
    repeat_bias: bool

    @property
    def aware(self) -> bool:
        """Uncertainty aware: it has the variance TV (and chooses among candidates by V)."""
        return self.variance is not None

    def variance_targets(self, v_star: float, n_fingers: int) -> list[float] | None:
        """Per-fingertip targets of the variance TV, in the order of ``HandSpec.fingertips``
        (the thumb last), psi^2 units (None: no variance TV). ``v_star``: the explore target
        of this grasp (nan for a controller that is not aware)."""
        if self.variance is None:
            return None
        if self.variance == "explore":
            return [v_star] * n_fingers
        if self.variance == "exploit":
            return [0.0] * n_fingers
        if self.variance == "mixed":
            return [0.0] * (n_fingers - 1) + [v_star]
        raise InputError(f"controller {self.name!r}: unknown variance kind {self.variance!r}; "
                         f"override Controller.variance_targets for a kind of your own")


_CONTROLLERS: dict[str, Controller] = {}


def register_controller(c: Controller) -> Controller:
    """Make ``c`` known by its name to :func:`controller` and sweeps of this process.

    Raises:
        InputError: the name is empty, has a comma or a path separator (names become file
            names of the runs), or is taken by another controller.
    """
    if not c.name or any(ch in c.name for ch in ",/\\ ") or c.name.startswith("."):
        raise InputError(f"controller name {c.name!r}: must be non-empty, without commas, "
                         f"slashes or spaces")
    if _CONTROLLERS.get(c.name, c) != c:
        raise InputError(f"controller {c.name!r} is already registered as {_CONTROLLERS[c.name]}")
    _CONTROLLERS[c.name] = c
    return c


@dataclass(frozen=True)
class Oracle(Controller):
    """An upper bound for studies, never a default: **it reads the truth.**

    At every grasp it plans ``candidates`` plans (the plain plan and biased starts, as
    naive-bias draws them; no variance TV), plays each on the true world without keeping
    anything, adds each one's contacts to a copy of the belief and keeps the plan whose
    update gives the lowest eps against the true object. The report places the other
    controllers between naive-bias and it (the share of that gap they close).
    """

    candidates: int = 4


for _c in (
    Controller("naive", None, False),
    # The fair baseline: naive with exactly explore's random bias, from the same draws.
    Controller("naive-bias", None, True),
    Controller("explore", "explore", True),
    Controller("exploit", "exploit", True),
    Controller("mixed", "mixed", True),
    Oracle("oracle", None, True),
):
    register_controller(_c)
CONTROLLERS = tuple(n for n in _CONTROLLERS if n != "oracle")
"""The built-in controllers' names but the oracle's, which reads the truth
(:func:`controller_names` includes it and the registered ones)."""


def controller_names() -> tuple[str, ...]:
    """Every known controller's name: the built-in ones, then those registered."""
    return tuple(_CONTROLLERS)


def controller(name: str | Controller, settings: Settings | None = None) -> Controller:
    """The named controller (a Controller passes as it is); ``loop.repeat_bias_naive = true``
    makes "naive" take the bias (the older spelling of "naive-bias")."""
    c = name if isinstance(name, Controller) else _CONTROLLERS.get(name)
    if c is None:
        raise InputError(f"unknown controller {name!r}; controllers: {list(_CONTROLLERS)}")
    if c.name == "naive" and settings is not None and settings.loop.repeat_bias_naive:
        c = Controller("naive", None, True)
    return c


# Home postures the loop can start every grasp from (loop.home). "urdf": q = 0 of the URDF,
# the hand level, pointing away from the robot, 7-19 cm above the object tops. "top_down": the
# hand pointing down above the middle of the object area (palm centre at (0, -0.66, 1.00) m),
# found by IK; joints 2 and 7 are about 6 % of their range from their limits.
HOMES = {
    "urdf": None,
    "top_down": (-0.086, -1.754, -0.137, -0.777, -1.554, -0.744, 1.760),
}


def home_posture(robot: Robot, name: str) -> np.ndarray:
    """The configuration (nq,) named by ``loop.home`` for this robot (hand joints at 0).

    The homes are the Schunk's: "urdf" is q = 0 clipped into the limits (``Robot.home``),
    "top_down" an arm posture found for it. Any other robot (a ``uagrasp.robots`` preset or
    robot file) has one home, its preset's posture (the Panda's and the Allegro's: the hand
    pointing down above the table), whatever ``loop.home`` names: the Schunk's joint values
    mean nothing on another arm."""
    if name not in HOMES:
        raise InputError(f"loop.home: unknown home {name!r}; homes: {list(HOMES)}")
    arm = HOMES[name]
    if arm is None or getattr(robot, "name", "schunk_sdh") != "schunk_sdh":
        return robot.home.copy()
    q = np.zeros(robot.nq)
    arm_dofs = [k for k in range(robot.nv) if k not in robot.hand_dofs]
    if len(arm_dofs) != len(arm):
        raise InputError(f"loop.home: {name!r} is for a 7-joint arm, this robot's arm has "
                         f"{len(arm_dofs)} joints")
    q[arm_dofs] = arm
    return np.clip(q, robot.lower, robot.upper)
