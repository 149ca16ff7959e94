"""Controllers of paper IV-C: strategies that choose each grasp's plan.

A controller sees a :class:`GraspContext` (the grasp's index, the belief, the planner, the run's
random stream and the last grasp's plan) and returns the :class:`~uagrasp.experiments.planner.
Planned` grasp to play. Planning itself is the :class:`~uagrasp.experiments.planner.Planner`'s;
a controller decides what to ask of it and which of its plans to take.

The built-in ones differ in the variance task variable (paper V-A) and, by default, in the
repeat bias of IV-C, which the paper gives to "repeating explore cases" (every controller gets
it after a grasp that stopped at a self-contact, see LoopSettings): "naive" has neither,
"naive-bias" is naive with exactly explore's bias (the fair baseline), "explore" targets V* at
every fingertip (the paper's uncertainty-aware controller), "exploit" targets 0, "mixed" lets the
thumb explore while fingers 1 and 2 exploit. Beyond the paper, "explore-exploit" explores five
grasps, then exploits, and "adaptive" (:class:`Adaptive`) explores until its belief stops
learning, then exploits (issue 30). "oracle" (:class:`Oracle`) reads the truth: an
upper bound for studies, never a default; the loop hands the truth only to a strategy that
says ``reads_truth`` (the oracle, and the study "explore-study", :class:`GainStudy`).

With loop.candidate_plans = K > 1 (issue 31; profile best), a controller with a ``select``
plans K candidates (:meth:`Controller.plan_candidates`) and takes one
(:meth:`Controller.choose_among`): explore the highest information gain predicted in its
imagination (:mod:`uagrasp.experiments.imagine`), naive-bias one at random, the oracle the
lowest true eps among naive-bias's K.

Your own controller: a :class:`Controller` subclass overriding ``variance_targets`` (what the
variance TV aims at) or ``choose`` (the whole choice, e.g. explore for a few grasps, then
exploit: ``context.grasp`` is the 1-based index of the grasp being planned), passed to
``run_episode`` as it is, or registered by name with :func:`register_controller` for
``runner.run_sweep`` in the same process (a sweep's tasks carry the controller object to their
workers, so its class must be importable there: define it in a module, or in a script guarded
by ``if __name__ == "__main__":``). The command line knows the built-in controllers::

    @dataclass(frozen=True)
    class ThumbAndIndex(Controller):
        def variance_targets(self, v_star, n_fingers):
            return [v_star] + [0.0] * (n_fingers - 2) + [v_star]

    register_controller(ThumbAndIndex("thumb-index", variance="custom", repeat_bias=True))

Light: importing this module loads no planner (results and reports read the names).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from uagrasp.errors import InputError

if TYPE_CHECKING:
    from uagrasp.experiments.belief import Belief
    from uagrasp.experiments.planner import Planned, Planner
    from uagrasp.experiments.settings import LoopSettings, Settings
    from uagrasp.experiments.truth import Truth
    from uagrasp.taskspace.solver import PlanResult


@dataclass
class GraspContext:
    """What a controller may see when it chooses grasp ``grasp`` (1-based).

    Attributes:
        grasp: the index of the grasp being planned (1 = the first).
        belief: the robot's belief (``belief.gp``: the GPISP; never the truth).
        planner: the planner of this robot and workspace.
        rng: the run's random stream (the bias draws; paired controllers draw alike).
        previous: the last grasp's planned trajectory (T + 1, nq), or None.
        self_stopped: the last grasp's approach stopped at a self-contact only.
        loop: the loop's settings (warm start, repeat tolerance and bias).
        truth: only for a controller with ``reads_truth`` (the oracle): the true world's
            rollout and metrics; None for every other.
        lifted: whether the last grasp's lift held (outcome.lift; None: not tested), what a
            real robot's wrist tells it.
        memory: the run's own scratch space for the controller, kept from grasp to grasp (a
            strategy's state; the loop never reads it).
        sensing: where the robot senses (experiments.sensing.Sensing; None: every body), what
            its imagination predicts with.
    """

    grasp: int
    belief: Belief
    planner: Planner
    rng: np.random.Generator
    previous: np.ndarray | None
    self_stopped: bool
    loop: LoopSettings
    truth: Truth | None = None
    lifted: bool | None = None
    memory: dict[str, Any] = field(default_factory=dict)
    sensing: Any = None

    @property
    def initial(self) -> np.ndarray | None:
        """Where a plan starts its solve: the last plan (loop.warm_start), else None."""
        return self.previous if self.loop.warm_start else None

    def repeats(self, plan: PlanResult) -> bool:
        """``plan`` ends within loop.repeat_tolerance (rad) of the last plan."""
        from uagrasp.experiments.planner import repeats

        return repeats(plan, self.previous, self.loop.repeat_tolerance)

    def biased_start(self, plan: PlanResult) -> np.ndarray:
        """``plan`` with IV-C's random bias (std loop.repeat_bias, rad) from the run's stream."""
        return self.planner.biased_start(plan, self.rng, self.loop.repeat_bias)


@dataclass(frozen=True)
class Controller:
    """A controller of paper IV-C: what the variance TV targets, and who takes the random bias.

    Attributes:
        name: as on the command line.
        variance: None (no variance TV: naive), "explore" (V* at every fingertip), "exploit"
            (0 at every fingertip) or "mixed" (thumb explores, fingers 1 and 2 exploit); a
            subclass that overrides :meth:`variance_targets` names its own kind here.
        repeat_bias: takes the random approach bias of IV-C when its plan repeats the last one.
        select: how it chooses among ``loop.candidate_plans`` plans when that is above 1 (issue
            31; :meth:`choose_among`): "gain", the highest predicted information gain
            (experiments.imagine); "random", one of them at random (naive-bias at equal
            compute); None: one plan, the paper's, whatever loop.candidate_plans.
    """

    name: str
    variance: str | None
    repeat_bias: bool
    select: str | None = None

    reads_truth = False
    """The loop hands the truth (GraspContext.truth) only to a controller that says so."""

    @property
    def aware(self) -> bool:
        """Uncertainty aware: it has the variance TV."""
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

    def choose(self, context: GraspContext) -> Planned:
        """The grasp to play: one plan with this controller's variance targets, planned again
        from IV-C's biased start when it repeats the last one (this controller's
        ``repeat_bias``; every controller's after a self-stopped grasp, whose belief is
        unchanged, so the plan would fail the same way: a recovery, not exploration)."""
        if self.select is not None and context.loop.candidate_plans > 1:
            return self.choose_among(context)
        t0 = time.perf_counter()
        planner = context.planner
        v_star = planner.explore_target(context.belief.gp) if self.aware else float("nan")
        targets = self.variance_targets(v_star, len(planner.robot.hand.fingertips))
        problem = planner.problem(context.belief.gp, targets)
        plan = planner.solve(problem, context.initial)
        biased = False
        if (self.repeat_bias or context.self_stopped) and context.repeats(plan):
            plan = planner.solve(problem, context.biased_start(plan))
            biased = True
        return planner.finish(plan, v_star, biased, 1, t0)

    def plan_candidates(self, context: GraspContext) -> tuple[list[Planned], float]:
        """Issue 31: K = loop.candidate_plans plans with this controller's variance targets,
        unchecked (``Planned.checked`` False), and a uniform number in [0, 1) for a random
        choice among them.

        The first is planned from the warm start, the other K - 1 from IV-C's biased starts
        of it (std loop.candidate_bias) with loop.candidate_iterations Gauss-Newton iterations
        each (a candidate that loses needs no more); a "gain" controller's biased candidates
        take the variance kinds of loop.candidate_kinds in turn, if it names any. The first is
        left out when it repeats the last grasp (the bias's reason). The K - 1 biases, then
        the uniform number, are drawn from the run's stream by every controller alike: paired
        controllers (naive-bias, the oracle) see the same starts."""
        from uagrasp.experiments.planner import Planned

        planner, loop = context.planner, context.loop
        gp = context.belief.gp
        v_star = planner.explore_target(gp) if self.aware else float("nan")
        n_fingers = len(planner.robot.hand.fingertips)
        problem = planner.problem(gp, self.variance_targets(v_star, n_fingers))
        first = planner.solve(problem, context.initial)
        starts = [planner.biased_start(first, context.rng, loop.candidate_bias)
                  for _ in range(loop.candidate_plans - 1)]
        u = float(context.rng.random())
        options = [] if context.repeats(first) else [(first, False, v_star)]
        kinds = loop.candidate_kinds if self.select == "gain" else ()
        problems: dict[str, Any] = {}
        for i, start in enumerate(starts):
            p, v = problem, v_star
            if kinds:  # loop.candidate_kinds: other variance targets, from the same start
                kind = kinds[i % len(kinds)]
                if kind != "naive" and np.isnan(v_star):
                    v_star = planner.explore_target(gp)
                v = v_star if kind != "naive" else float("nan")
                if kind not in problems:
                    variance = None if kind == "naive" else kind
                    problems[kind] = planner.problem(gp, Controller(
                        self.name, variance, True).variance_targets(v, n_fingers))
                p = problems[kind]
            options.append((planner.solve(p, start, loop.candidate_iterations), True, v))
        return [Planned(p, v, b, len(options), 0.0) for p, b, v in options], u

    def choose_among(self, context: GraspContext) -> Planned:
        """Issue 31: the :meth:`plan_candidates`, one taken by ``select`` and checked
        (Planner.finish), as a single plan is.

        "gain" plays each candidate in the belief's imagination
        (:class:`~uagrasp.experiments.imagine.Imagination`) as planned (the imagined world has
        the table and the robot's own body, where the continuous check would stop it) and
        takes the highest predicted information gain (its ``predicted_gain`` column; ties, as
        when nothing is predicted anywhere: the first); "random" the uniform number's; "truth"
        (the oracle) the lowest eps after it on the true world, each candidate checked."""
        t0 = time.perf_counter()
        planner, loop = context.planner, context.loop
        options, u = self.plan_candidates(context)
        columns: dict[str, Any] = {}
        if self.select == "random":
            index = min(int(u * len(options)), len(options) - 1)
        elif self.select == "gain":
            from uagrasp.experiments.imagine import Imagination

            imagination = Imagination(planner, context.belief.gp, loop.close_after_contact,
                                      sensing=context.sensing)
            gains = np.array([imagination.predict(p).gain for p in options])
            index = int(np.argmax(gains))
            columns = {"predicted_gain": float(gains[index]),
                       **self.study(context, options, gains, imagination)}
        elif self.select == "truth":
            if context.truth is None:
                raise InputError(f"controller {self.name!r} reads the truth: it runs only in "
                                 f"the experiment's loop, which has one")
            checked = [planner.finish(p.plan, p.v_star, p.biased, p.candidates)
                       for p in options]
            eps = [context.truth.eps_after(p, context.belief, context.rng) for p in checked]
            return replace(checked[int(np.argmin(eps))], seconds=time.perf_counter() - t0)
        else:
            raise InputError(f"controller {self.name!r}: unknown select {self.select!r}; "
                             f"'gain', 'random', 'truth' (reads the truth) or None")
        chosen = options[index]
        return replace(planner.finish(chosen.plan, chosen.v_star, chosen.biased,
                                      chosen.candidates),
                       columns=columns, seconds=time.perf_counter() - t0)

    def study(self, context: GraspContext, planned: list[Planned], gains: np.ndarray,
              imagination: Any) -> dict[str, float]:
        """Columns a study adds to the record of a "gain" choice (:class:`GainStudy`); none."""
        return {}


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
    naive-bias draws them; no variance TV; with loop.candidate_plans > 1, the same K candidates as
    naive-bias's, :meth:`Controller.choose_among`), plays each on the true world without keeping
    anything (its own copy of the run's random stream, a copy of the belief), and keeps the
    plan whose update gives the lowest eps against the true object. The report places the other
    controllers between naive-bias and it (the share of that gap they close).
    """

    candidates: int = 4
    reads_truth = True

    def choose(self, context: GraspContext) -> Planned:
        if context.loop.candidate_plans > 1:
            # The same K candidates as naive-bias's (Controller.choose_among), chosen by the
            # truth: equal compute.
            return self.choose_among(context)
        t0 = time.perf_counter()
        planner, truth = context.planner, context.truth
        if truth is None:
            raise InputError(f"controller {self.name!r} reads the truth: it runs only in the "
                             f"experiment's loop, which has one")
        targets = self.variance_targets(float("nan"), len(planner.robot.hand.fingertips))
        problem = planner.problem(context.belief.gp, targets)
        first = planner.solve(problem, context.initial)
        # Every biased start is drawn before any rollout: the run's stream then stands where
        # the chosen plan's play() takes it up (each rollout plays on a copy of it).
        options = [(first, False)] + [(planner.solve(problem, context.biased_start(first)), True)
                                      for _ in range(self.candidates - 1)]
        best: tuple[float, Planned] | None = None
        for plan, biased in options:
            planned = planner.finish(plan, float("nan"), biased, len(options))
            eps = truth.eps_after(planned, context.belief, context.rng)
            if best is None or eps < best[0]:
                best = (eps, planned)
        assert best is not None
        return replace(best[1], seconds=time.perf_counter() - t0)


@dataclass(frozen=True)
class GainStudy(Controller):
    """A study of the predicted information gain, never a default: **it reads the truth.**

    It chooses exactly as the "gain" controller of the same variance targets (explore), so
    that its runs replay that controller's, and in addition plays every candidate on the true
    world (on copies of the run's stream and of nothing else) to measure each one's realised
    gain, the same variance reduction with the contacts the truth gave. Its ``gain_rank``
    column is the Spearman rank correlation of predicted against realised gain over the
    grasp's candidates (nan when either is constant), ``realised_gain`` the chosen one's.
    Candidates are played as planned on both sides, imagined and true (the chosen one is then
    checked, and cut where the check stops, before the loop plays it), so that the two gains
    compare like with like.
    """

    reads_truth = True

    def study(self, context: GraspContext, planned: list[Planned], gains: np.ndarray,
              imagination: Any) -> dict[str, float]:
        import copy

        from scipy.stats import spearmanr

        if context.truth is None:
            raise InputError(f"controller {self.name!r} reads the truth: it runs only in the "
                             f"experiment's loop, which has one")
        realised = []
        for p in planned:
            rng = copy.deepcopy(context.rng)
            realised.append(imagination.realised(context.truth.rollout(p, rng), rng))
        r = np.array(realised)
        rank = (float(spearmanr(gains, r).statistic)
                if np.ptp(gains) > 0 and np.ptp(r) > 0 else float("nan"))
        return {"gain_rank": rank, "realised_gain": float(r[int(np.argmax(gains))])}


@dataclass(frozen=True)
class ExploreThenExploit(Controller):
    """Explore for the first ``k`` grasps, exploit from grasp k + 1 on (a fixed policy, the
    adaptive one's baseline)."""

    k: int = 5

    def variance_targets(self, v_star: float, n_fingers: int) -> list[float] | None:
        raise InputError(f"controller {self.name!r} chooses per grasp: use choose()")

    def choose(self, context: GraspContext) -> Planned:
        kind = "explore" if context.grasp <= self.k else "exploit"
        return Controller(self.name, kind, self.repeat_bias).choose(context)


@dataclass(frozen=True)
class Adaptive(Controller):
    """Explore until the belief says it knows the object, then grasp.

    The rule reads the belief alone: omega-hat, the mean variance on the belief's own surface
    (experiments.planner.belief_surface_mean_variance; the paper's IV-C stopping criterion),
    after every grasp. While it still falls by at least ``flat`` (a fraction) over the last
    ``window`` grasps, the belief is still learning: explore. Once it is flat, exploit: the
    grasp whose fingertips aim where the belief is surest. After a lift that did not hold (what
    a real robot's wrist tells it), the failed grasp's contacts are in the belief as any grasp's
    are, and the next grasp explores once before the rule is read again.

    Tried and not kept (git 3064c73; why, measured: docs/grasping/README.md): a threshold on
    the variance at the exploit plan's contacts predicted on the belief. A belief of one touch
    is a small blob around it, on which every contact looks sure.
    """

    flat: float = 0.1
    window: int = 3

    def variance_targets(self, v_star: float, n_fingers: int) -> list[float] | None:
        raise InputError(f"controller {self.name!r} chooses per grasp: use choose()")

    def choose(self, context: GraspContext) -> Planned:
        from uagrasp.experiments.planner import belief_surface_mean_variance

        memory = context.memory
        w = memory.setdefault("omega_hat", [])
        w.append(belief_surface_mean_variance(context.belief.gp))
        flat = len(w) > self.window and (w[-self.window - 1] - w[-1]) < self.flat * w[
            -self.window - 1]
        failed = context.lifted is False and memory.get("last") == "exploit"
        kind = "exploit" if flat and not failed else "explore"
        memory["last"] = kind
        return Controller(self.name, kind, self.repeat_bias).choose(context)


ORACLE = "oracle"
"""The name of the registered :class:`Oracle`, the upper bound that reads the truth."""

BASELINES = ("naive", "naive-bias")
"""The controllers without the variance TV that the aware ones are compared with (naive-bias:
the fair baseline, naive with explore's random bias from the same draws)."""

for _c in (
    Controller("naive", None, False),
    Controller("naive-bias", None, True, select="random"),
    Controller("explore", "explore", True, select="gain"),
    Controller("exploit", "exploit", True),
    Controller("mixed", "mixed", True),
    Oracle(ORACLE, None, True, select="truth"),
    # Beyond the paper (issue 30): explore, then grasp; "adaptive" decides when by itself.
    ExploreThenExploit("explore-exploit", "explore-exploit", True, k=5),
    Adaptive("adaptive", "adaptive", True),
    # Issue 31: explore's choice by predicted information gain, with its realised gain.
    GainStudy("explore-study", "explore", True, select="gain"),
):
    register_controller(_c)
STUDIES = (ORACLE, "explore-study")
"""The registered controllers that read the truth (studies, never defaults)."""
CONTROLLERS = tuple(n for n in _CONTROLLERS if n not in STUDIES)
"""The built-in controllers' names but the oracle's, which reads the truth
(:func:`controller_names` includes it and the registered ones)."""


def controller_names() -> tuple[str, ...]:
    """Every known controller's name: the built-in ones, then those registered."""
    return tuple(_CONTROLLERS)


def controller(name: str | Controller, settings: Settings | Any = None) -> Controller:
    """The named controller (a Controller passes as it is); ``loop.repeat_bias_naive = true``
    makes "naive" take the bias (the older spelling of "naive-bias")."""
    c = name if isinstance(name, Controller) else _CONTROLLERS.get(name)
    if c is None:
        raise InputError(f"unknown controller {name!r}; controllers: {list(_CONTROLLERS)}")
    if c.name == "naive" and settings is not None and settings.loop.repeat_bias_naive:
        c = Controller("naive", None, True)
    return c


__all__ = ["BASELINES", "CONTROLLERS", "ORACLE", "STUDIES", "Adaptive", "Controller",
           "ExploreThenExploit", "GainStudy", "GraspContext", "Oracle",
           "controller", "controller_names", "register_controller"]
