"""Experiment settings: one dataclass per section, loaded from TOML and ``--set key=value``.

Unknown keys and bad values raise ConfigError naming them. Every number has a unit in its
section's docstring.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from uagrasp import config, gpisp
from uagrasp.config import parse_fields
from uagrasp.errors import ConfigError
from uagrasp.robot.world import TABLE_TOP
from uagrasp.taskspace.grasp import GraspSettings


@dataclass(frozen=True)
class SceneSettings:
    """Where objects go. Metres and radians, world frame.

    objects: built-in kinds ("small", "long", "big") and/or closed mesh file paths; each sample
        draws one uniformly.
    x_range, y_range: the uniform region of the object's centre on the table top.
    yaw_range: uniform yaw about world z.
    mesh_scale: factor converting mesh file units to metres (0.001 for a file in mm).
    table_top: height of the table surface.
    repair_mesh: repair nearly closed mesh files (drop degenerate and duplicate faces, merge
        vertices, fix winding, fill small holes) and say what changed; else they are refused.
    """

    objects: tuple[str, ...] = ("small", "long", "big")
    x_range: tuple[float, float] = (-0.10, 0.10)
    y_range: tuple[float, float] = (-0.72, -0.60)
    yaw_range: tuple[float, float] = (0.0, 3.141592653589793)
    mesh_scale: float = 1.0
    table_top: float = TABLE_TOP
    repair_mesh: bool = False


@dataclass(frozen=True)
class BeliefSettings:
    """The GPISP's hyperparameters (see gpisp.GPISP, which explains the defaults): metres and
    psi units.

    table_support: beyond the paper's GP, the belief knows that the object stands on the known
    table with walls that reach down to it: below every new touch on a wall (outward normal
    |n_z| <= 0.7) it adds a support observation at the wall's foot, 1 cm above the table top,
    with the touch's horizontal normal, unless one lies within support_spacing (m) already.
    The paper's prior reads everything far from a contact as outside, so a belief of touches on
    the upper walls is a lid with nothing under it; with support its walls reach the table,
    and the grasp TVs aim at them. It assumes walls that neither overhang nor slope much
    (boxes, cylinders, bottles; an L-block's overhang is not). Reported apart from the paper's
    GP (docs/paper/variants.md).
    """

    length_scale: float = gpisp.DEFAULT_LENGTH_SCALE
    signal_std: float = gpisp.DEFAULT_SIGNAL_STD
    prior_mean: float = 1.0
    value_noise_std: float = gpisp.DEFAULT_VALUE_NOISE_STD
    gradient_noise_std: float = gpisp.DEFAULT_GRADIENT_NOISE_STD
    table_support: bool = False
    support_spacing: float = 0.02


@dataclass(frozen=True)
class LoopSettings:
    """The grasp loop (paper Algorithm 1).

    grasps: grasps per run. contact_tolerance: play/close resolution (m).
    point_noise_std (m) / normal_noise_std: tactile sensor noise. repeat_tolerance: a plan whose
    final configuration is within this (rad, max abs) of the previous one "repeats" and gets the
    random approach bias of std repeat_bias (rad, arm joints) (paper IV-C). The paper adds it
    "for repeating explore cases", so by default the naive controller, which knows nothing of
    uncertainty, does not get it; repeat_bias_naive = true gives it the bias too (README.md
    reports the experiment both ways). Every controller gets it after a grasp whose approach
    stopped at a self-contact (two robot bodies, between the planner's knots): that grasp
    taught the belief nothing, so without the bias the same plan would fail again.
    stop_on_flat_variance: stop a run early when omega-hat (the belief's variance on its own
    surface) decreased by less than this fraction over the last 3 grasps; 0 disables.
    close_after_contact: beyond the paper, close the fingers after an object contact too (the
    paper closes only when the approach touched nothing), for more contacts per grasp.
    warm_start: start each plan from the previous grasp's trajectory (else from home).
    home: the configuration every grasp starts from and returns to, a name of the robot's
    homes (robot.homes.home_posture): "top_down" (the default: the hand pointing down above
    the object area) or "urdf" (q = 0 of the URDF: for ours the hand level just above the
    objects), or one of a robot file's [homes]. The paper's q_1 = 0 is its own
    robot's, whose posture it does not show; with ours the hand came in level and touched the
    top face on the way in (docs/paper/variants.md measures both).
    check_plan: before play(), the robot follows its plan against what it knows of the world,
        its own body and the table (never the object): if that dry run stops at a self- or
        table contact, the plan is played only up to where its dry run stopped, and close()
        runs from there: a penalty plan cut short by its iteration bound can leave two fingers
        crossing between knots, and such a grasp stopped at the robot itself and taught the
        belief nothing. False: every plan is played as planned.
    max_iterations: Gauss-Newton iterations per plan. backend: the QP backend; ProxSuite's
    sparse solver by default, because its dense solver's results differ in the last bits from
    one process to the next, which over 20 grasps changes runs: same seed, same numbers needs
    a deterministic solver.
    """

    #: Grasps per run (Algorithm 1's iterations), counted from one.
    grasps: int = 20
    #: The step of play() and close(): contacts are resolved to this distance (m).
    contact_tolerance: float = 1e-3
    #: Std of the tactile sensor's noise on a contact point (m); 0: exact.
    point_noise_std: float = 0.0
    #: Std of the noise on a contact normal (dimensionless, added to the unit vector, then
    #: renormalised); 0: exact.
    normal_noise_std: float = 0.0
    #: A plan whose final configuration is within this of the previous one (rad, max abs)
    #: "repeats" and gets the random approach bias (paper IV-C).
    repeat_tolerance: float = 0.05
    #: Std of the random approach bias of the arm joints (rad).
    repeat_bias: float = 0.15
    #: true: the naive controller gets the approach bias too (the paper gives it to explore).
    repeat_bias_naive: bool = False
    #: Stop a run early when omega-hat fell by less than this fraction over the last 3 grasps
    #: (dimensionless; 0 disables).
    stop_on_flat_variance: float = 0.0
    #: Close the fingers after an object contact too (beyond the paper).
    close_after_contact: bool = False
    #: Start each plan from the previous grasp's trajectory (else from home).
    warm_start: bool = True
    #: Gauss-Newton iterations per plan.
    max_iterations: int = 30
    #: The QP backend (a qpsolvers name or "proxsuite-sparse", deterministic).
    backend: str = "proxsuite-sparse"
    #: The posture every grasp starts from and returns to: a name of the robot's homes.
    home: str = "top_down"
    #: Dry-run each plan against the known world (robot and table) and play it only up to
    #: where that run stopped.
    check_plan: bool = True
    #: Plans per grasp of the controllers that choose among candidates (issue 31: explore by
    #: predicted information gain, naive-bias at random, the oracle by the truth); the first
    #: from the warm start, the others from IV-C's biased starts. 1: the paper's single plan.
    candidate_plans: int = 1
    #: Gauss-Newton iterations of each biased candidate (the first has max_iterations).
    candidate_iterations: int = 5
    #: Std of the random bias of the arm joints of the biased candidates (rad; as repeat_bias).
    candidate_bias: float = 0.15
    #: The variance kinds of the biased candidates of a controller that chooses by gain, in
    #: turn ("explore", "exploit", "mixed" or "naive": no variance TV); empty: its own kind.
    candidate_kinds: tuple[str, ...] = ()


@dataclass(frozen=True)
class MetricSettings:
    """Shape metrics after every grasp: grid resolution of the belief mesh (cells per axis),
    padding of the metric box around the true object (m), surface samples for omega/Chamfer."""

    resolution: int = 32
    padding: float = 0.05
    surface_samples: int = 1000


@dataclass(frozen=True)
class OutcomeSettings:
    """Does the grasp hold? (beyond the paper; experiments.outcome). Off by default: then
    results and run times are those of the loop without it.

    lift: after every grasp's close(), lift-test it in MuJoCo (robot.lift): the fingers squeeze
        with bounded torques, the arm lifts the palm ``lift_height`` (m) in ``lift_time`` (s)
        and holds it ``hold_time`` (s); it holds when the object stays within
        ``max_displacement`` (m) and ``max_rotation`` (degrees) of its start pose in the palm
        frame, at least ``min_clearance`` (m) above the table. Also the analytic quality of
        close()'s contacts on the true surface (robot.quality: force closure and the
        Ferrari-Canny epsilon with friction cones of ``quality_mu``).
    stop_on_hold: end a run at its first grasp that held (the attempts to the first held lift
        are then its grasps; later grasps are not run).
    friction: MuJoCo's sliding friction coefficient of every geom. density: the object's, kg/m^3
        (its mass = density x volume). finger_torque (N m) / finger_force (N): the bound of a
        revolute / prismatic finger joint's squeeze.
    """

    lift: bool = False
    friction: float = 1.0
    density: float = 500.0
    finger_torque: float = 1.5
    finger_force: float = 20.0
    lift_height: float = 0.10
    lift_time: float = 1.0
    hold_time: float = 1.0
    max_displacement: float = 0.02
    max_rotation: float = 15.0
    min_clearance: float = 0.01
    quality_mu: float = 0.5
    stop_on_hold: bool = False


@dataclass(frozen=True)
class SensingSettings:
    """Where the robot senses a contact (issue 33; robot.tactile, experiments.sensing).

    model: ["body"] (the paper's assumption: every robot body reads its contacts exactly),
        ["pads"] (the hand's tactile pads only, ``HandSpec.pads``) or a list of links that
        read over their whole surface. A contact no sensor read still stops the motion.
    unsensed: what such a contact teaches: "stop" (nothing), "wrench" (the wrist
        force/torque sensor's localisation on the touching link, added with its own noise),
        "free" (the free space the fingers swept before the stop, observed outside) or
        "wrench+free".
    taxel_pitch (m), pad_angle (degrees: the largest angle between the object's normal and
    the pad's at which it reads), pad_point_noise_std (m), pad_normal_noise_std: the pads'
    reading (in place of loop.point_noise_std / normal_noise_std, the body's and links').
    wrench_force (N), wrench_force_noise_std (N), wrench_torque_noise_std (N m): the
    simulated wrench; wrench_value_noise_std (psi ~ m) and wrench_gradient_noise_std: its
    observation's noise in the GP. free_spacing (m): the swept points' spacing along the
    path; free_margin (m): they are observed where psi is below their depth plus this;
    free_value_noise_std: their observation's noise; free_per_grasp: at most so many a
    grasp, where the belief contradicts them most (experiments.sensing).
    """

    model: tuple[str, ...] = ("body",)
    unsensed: str = "stop"
    taxel_pitch: float = 0.0034
    pad_angle: float = 60.0
    pad_point_noise_std: float = 5e-4
    pad_normal_noise_std: float = 0.02
    wrench_force: float = 5.0
    wrench_force_noise_std: float = 0.1
    wrench_torque_noise_std: float = 0.005
    wrench_value_noise_std: float = 0.02
    wrench_gradient_noise_std: float = 3.0
    free_spacing: float = 0.02
    free_margin: float = 0.05
    free_value_noise_std: float = 0.01
    free_per_grasp: int = 8


@dataclass(frozen=True)
class RobotSettings:
    """The robot: a preset name of ``uagrasp.robots`` (schunk_sdh, panda, panda_allegro) or a
    robot TOML file (docs/robots.md)."""

    preset: str = "schunk_sdh"


@dataclass(frozen=True)
class Settings:
    """All settings of an experiment."""

    robot: RobotSettings = field(default_factory=RobotSettings)
    scene: SceneSettings = field(default_factory=SceneSettings)
    belief: BeliefSettings = field(default_factory=BeliefSettings)
    loop: LoopSettings = field(default_factory=LoopSettings)
    metrics: MetricSettings = field(default_factory=MetricSettings)
    planner: GraspSettings = field(default_factory=GraspSettings)
    outcome: OutcomeSettings = field(default_factory=OutcomeSettings)
    sensing: SensingSettings = field(default_factory=SensingSettings)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {f.name: _plain(dataclasses.asdict(getattr(self, f.name))) for f in fields(self)}

    def to_toml(self) -> str:
        lines = []
        for section, values in self.to_dict().items():
            lines.append(f"[{section}]")
            for key, value in values.items():
                lines.append(f"{key} = {_toml_value(value)}")
            lines.append("")
        return "\n".join(lines)


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {value!r} to TOML")


def _section(cls: Any, name: str, data: Mapping[str, Any], base: Any) -> Any:
    """Section ``name`` of the settings: ``base`` with the keys of ``data`` (uagrasp.config:
    unknown keys and values of the wrong type refused), each meeting its rule (RULES)."""
    out = parse_fields(cls, data, name, base=base)
    for key in data:
        check_value(f"{name}.{key}", getattr(out, key))
    if cls is GraspSettings:
        out = GraspSettings.from_mapping(dataclasses.asdict(out))  # its cross-key checks
    _validate_section(name, out)
    return out


# --- one rule per key -----------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    """What a value of one setting must be: ``text`` is said in the error, ``ok`` checks it."""

    text: str
    ok: Callable[[Any], bool]
    hint: Callable[[], str] | None = None  # more said in the error, e.g. what is available


def _between(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Rule:
    text = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def ok(v: Any) -> bool:
        return (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)

    return Rule(text, ok)


def _available_backends() -> list[str]:
    try:
        import qpsolvers

        others = sorted(qpsolvers.available_solvers)
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        others = []
    return ["proxsuite", "proxsuite-sparse", *others]


# The robot's homes are its preset's (robot.homes.home_names); the robot is loaded, and the
# name checked against them, before any run (runner.check_objects).
_HOME = Rule("a home posture's name (the robot's: 'top_down', 'urdf', or its preset's homes)",
             lambda v: isinstance(v, str) and v.isidentifier())
_BACKEND = Rule("an installed QP backend", lambda v: v in _available_backends(),
                lambda: f"available: {', '.join(_available_backends())}")
_ANY = Rule("any value of its type", lambda v: True)
_STD = _between(0.0, 1.0)  # a sensor noise std of a metre (or a radian) or more is a typo
_GP_STD = _between(0.0, 1e3)  # psi units and psi per metre
_POSITIVE_FINITE = Rule("finite and > 0", lambda v: math.isfinite(v) and v > 0)

MAX_GRASPS = 10_000
"""Upper bound of loop.grasps: the paper runs 20; 10,000 grasps are ~10 CPU hours per run."""
MAX_ITERATIONS = 1_000
"""Upper bound of loop.max_iterations (Gauss-Newton iterations per plan; 30 by default)."""
CANDIDATE_KINDS = ("explore", "exploit", "mixed", "naive")
"""The variance kinds loop.candidate_kinds may name ("naive": no variance TV)."""
MAX_CANDIDATES = 64
"""Upper bound of loop.candidate_plans (each candidate is a plan and an imagined rollout)."""
MAX_RESOLUTION = 256
"""Upper bound of metrics.resolution: 256^3 grid cells per metric evaluation (~1 GB)."""
MAX_SURFACE_SAMPLES = 1_000_000
"""Upper bound of metrics.surface_samples."""
UNSENSED_USES = ("stop", "wrench", "free", "wrench+free")
"""What sensing.unsensed may name: the uses of a contact no sensor read."""
MAX_KNOTS = 200
"""Upper bound of planner.n_knots and the other knot counts (20 by default)."""

def _robots() -> list[str]:
    from uagrasp.robot.presets import PRESETS

    return list(PRESETS)


_ROBOT = Rule("a preset of uagrasp.robots or a robot .toml file",
              lambda v: v in _robots() or str(v).lower().endswith(".toml"),
              lambda: f"presets: {', '.join(_robots())}")

RULES: dict[str, Rule] = {
    "robot.preset": _ROBOT,
    "scene.objects": Rule("a non-empty list of kinds or mesh files", lambda v: len(v) > 0),
    "scene.x_range": Rule("[lo, hi] with lo <= hi, metres", lambda v: v[0] <= v[1]),
    "scene.y_range": Rule("[lo, hi] with lo <= hi, metres", lambda v: v[0] <= v[1]),
    "scene.yaw_range": Rule("[lo, hi] with lo <= hi, radians",
                            lambda v: v[0] <= v[1] and all(abs(x) <= 100 for x in v)),
    "scene.mesh_scale": _between(1e-6, 1e3, lo_open=False),
    "scene.table_top": _between(0.3, 1.2),
    "scene.repair_mesh": _ANY,
    "belief.length_scale": _between(0.0, 10.0, lo_open=True),
    "belief.signal_std": _between(0.0, 1e3, lo_open=True),
    "belief.prior_mean": _between(-1e3, 1e3),
    "belief.value_noise_std": _GP_STD,
    "belief.gradient_noise_std": _GP_STD,
    "belief.table_support": _ANY,
    "belief.support_spacing": _between(0.0, 1.0, lo_open=True),
    "loop.grasps": _between(1, MAX_GRASPS),
    "loop.contact_tolerance": _between(0.0, 0.05, lo_open=True, hi_open=True),
    "loop.point_noise_std": _STD,
    "loop.normal_noise_std": _STD,
    "loop.repeat_tolerance": _between(0.0, 10.0),
    "loop.repeat_bias": _between(0.0, 10.0),
    "loop.repeat_bias_naive": _ANY,
    "loop.stop_on_flat_variance": _between(0.0, 1.0),
    "loop.close_after_contact": _ANY,
    "loop.check_plan": _ANY,
    "loop.candidate_plans": _between(1, MAX_CANDIDATES),
    "loop.candidate_iterations": _between(1, MAX_ITERATIONS),
    "loop.candidate_bias": _between(0.0, 10.0),
    "loop.candidate_kinds": Rule("a list of 'explore', 'exploit', 'mixed' or 'naive'",
                                 lambda v: all(k in CANDIDATE_KINDS for k in v)),
    "loop.warm_start": _ANY,
    "loop.max_iterations": _between(1, MAX_ITERATIONS),
    "loop.home": _HOME,
    "loop.backend": _BACKEND,
    "metrics.resolution": _between(8, MAX_RESOLUTION),
    "metrics.padding": _between(0.0, 1.0),
    "metrics.surface_samples": _between(10, MAX_SURFACE_SAMPLES),
    "outcome.lift": _ANY,
    "outcome.friction": _between(0.0, 10.0, lo_open=True),
    "outcome.density": _between(0.0, 1e5, lo_open=True),
    "outcome.finger_torque": _between(0.0, 1e3, lo_open=True),
    "outcome.finger_force": _between(0.0, 1e4, lo_open=True),
    "outcome.lift_height": _between(0.0, 1.0, lo_open=True),
    "outcome.lift_time": _between(0.0, 10.0, lo_open=True),
    "outcome.hold_time": _between(0.0, 10.0),
    "outcome.max_displacement": _between(0.0, 1.0, lo_open=True),
    "outcome.max_rotation": _between(0.0, 180.0, lo_open=True),
    "outcome.min_clearance": _between(0.0, 1.0),
    "outcome.quality_mu": _between(0.0, 10.0, lo_open=True),
    "outcome.stop_on_hold": _ANY,
    "sensing.model": Rule("['body'], ['pads'] or a list of the robot's links",
                          lambda v: len(v) > 0 and (len(v) == 1 or not set(v) & {"body", "pads"})),
    "sensing.unsensed": Rule("'stop', 'wrench', 'free' or 'wrench+free'",
                             lambda v: v in UNSENSED_USES),
    "sensing.taxel_pitch": _between(0.0, 0.05, lo_open=True),
    "sensing.pad_angle": _between(0.0, 90.0, lo_open=True),
    "sensing.pad_point_noise_std": _STD,
    "sensing.pad_normal_noise_std": _STD,
    "sensing.wrench_force": _between(0.0, 1e3, lo_open=True),
    "sensing.wrench_force_noise_std": _between(0.0, 1e3),
    "sensing.wrench_torque_noise_std": _between(0.0, 1e2),
    "sensing.wrench_value_noise_std": _GP_STD,
    "sensing.wrench_gradient_noise_std": _GP_STD,
    "sensing.free_spacing": _between(0.001, 1.0),
    "sensing.free_margin": _between(0.0, 10.0),
    "sensing.free_value_noise_std": _GP_STD,
    "sensing.free_per_grasp": _between(0, 1000),
    "planner.n_knots": _between(2, MAX_KNOTS),
    "planner.grasp_knots": _between(1, MAX_KNOTS),
    "planner.align_knots": _between(1, MAX_KNOTS),
    "planner.variance_knots": _between(1, MAX_KNOTS),
    "planner.c_w": _POSITIVE_FINITE,
    "planner.arm_metric": _POSITIVE_FINITE,
    "planner.hand_metric": _POSITIVE_FINITE,
}
"""One rule per setting, stated once: errors quote ``Rule.text``. Planner weights, margins and
precisions not listed follow PLANNER_DEFAULT_RULE (a weight of 0 switches its term off)."""

PLANNER_DEFAULT_RULE = _between(0.0, 1e12)


def rule_for(key: str) -> Rule:
    """The rule of ``section.key`` (ConfigError for a key without one)."""
    if key in RULES:
        return RULES[key]
    if (key.startswith("planner.")
            and key.split(".", 1)[1] in {f.name for f in fields(GraspSettings)}):
        return PLANNER_DEFAULT_RULE
    raise ConfigError(f"{key}: unknown setting")


def check_value(key: str, value: Any) -> None:
    """ConfigError naming ``key`` unless ``value`` (already of the key's type) meets its rule."""
    rule = rule_for(key)
    try:
        ok = bool(rule.ok(value))
    except (TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        hint = f"; {rule.hint()}" if rule.hint is not None else ""
        raise ConfigError(f"{key}: must be {rule.text}, got {_show(value)}{hint}")


def _show(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def _validate_section(name: str, s: Any) -> None:
    """The rules that relate two keys of one section (each key's own rule is in RULES)."""
    if isinstance(s, GraspSettings) and s.grasp_knots > s.n_knots:
        raise ConfigError(f"planner.grasp_knots: must be <= planner.n_knots ({s.n_knots}), "
                          f"got {s.grasp_knots}")


def validate_settings(settings: Settings) -> Settings:
    """Check every key of the resolved settings against its rule (ConfigError naming it)."""
    for section, values in settings.to_dict().items():
        for key, value in values.items():
            check_value(f"{section}.{key}", tuple(value) if isinstance(value, list) else value)
        _validate_section(section, getattr(settings, section))
    return settings


REMOVED = {
    "loop.candidates": ("choosing among biased plans by their fingertips' variance", 0),
    "loop.gain_shell": ("the predicted information gain on a shell around the belief's "
                        "surface", 0.0),
    "loop.explore_reach": ("the aware palm pulled toward the belief's most uncertain point",
                           False),
    "loop.repair_rounds": ("the constrained repair of a plan whose dry run stops", 0),
    "scene.lift": ("the object held above the table", 0.0),
    "planner.self_swept": ("the swept self rows as penalties", 0),
    "loop.approaches": ("approach directions from the front and the sides, the aware "
                        "controller taking the most uncertain one", ["top"]),
    "loop.approach_precision": ("the pre-approach posture's precision of loop.approaches",
                                100.0),
    "loop.approach_knots": ("the pre-approach posture's knots of loop.approaches", [6, 7, 8]),
    "loop.grasp_height": ("the fingertips aimed at a drawn height between the table and the "
                          "belief's top", [0.15, 0.6]),
    "planner.tips_height_precision": ("the precision of loop.grasp_height's fingertip target",
                                      0.0),
}
"""Settings that were measured worse and left the code, with what they were and the value that
did nothing (their numbers and the git revision that had them: docs/paper/variants.md). A file
that sets one to that value still reads (an experiment's config.toml written before the
removal says what its runs did), the key ignored; any other value is refused, naming it."""


def _check_removed(section: str, data: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` without the removed keys that hold their no-op value; ConfigError naming a
    removed key set to anything else."""
    kept = {}
    for key, value in data.items():
        removed = REMOVED.get(f"{section}.{key}")
        if removed is None:
            kept[key] = value
            continue
        what, noop = removed
        if _plain({"v": value})["v"] != noop:
            raise ConfigError(f"{section}.{key}: removed ({what}, measured worse: "
                              f"docs/paper/variants.md); delete it from the settings")
    return kept


def build_settings(data: Mapping[str, Any] | None = None, base: Settings | None = None) -> Settings:
    """Settings from a nested mapping {section: {key: value}} over ``base`` (default Settings())."""
    base = base or Settings()
    data = data or {}
    sections = {f.name: f for f in fields(Settings)}
    unknown = sorted(set(data) - set(sections))
    if unknown:
        raise ConfigError(f"unknown settings section(s) {unknown}; known: {sorted(sections)}")
    updates = {}
    for name, value in data.items():
        if not isinstance(value, Mapping):
            raise ConfigError(f"settings section [{name}] must be a table of key = value")
        current = getattr(base, name)
        updates[name] = _section(type(current), name, _check_removed(name, value), current)
    return dataclasses.replace(base, **updates)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML table of a settings file; ConfigError naming the file for unreadable bytes,
    text that is not UTF-8 (TOML is UTF-8 by definition) or invalid TOML."""
    return config.read_toml(path, "config file")


PROFILES_DIR = Path(__file__).parent / "profiles"
"""The bundled profiles: one TOML file each (paper.toml: the defaults; best.toml)."""


def profile_names() -> list[str]:
    """The bundled profiles' names ("paper" first)."""
    names = sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))
    return sorted(names, key=lambda n: n != "paper")


def profile_settings(name: str | Path, base: Settings | None = None) -> Settings:
    """The settings of a profile over ``base`` (default Settings()): a bundled profile's name
    (:func:`profile_names`; "paper" is the defaults, "best" what measurably beats them) or a
    TOML file of the same form. ConfigError naming it when it is neither."""
    path = PROFILES_DIR / f"{name}.toml"
    if not path.is_file():
        path = Path(name)
        if path.suffix.lower() != ".toml" or not path.is_file():
            raise ConfigError(f"profile {str(name)!r}: not a bundled profile "
                              f"({', '.join(profile_names())}) nor a TOML file")
    return build_settings(read_toml(path), base or Settings())


def load_settings(path: str | Path | None = None, overrides: list[str] | None = None,
                  base: Settings | None = None) -> Settings:
    """Settings from a TOML file (optional) and ``section.key=value`` overrides, in that order,
    over ``base`` (default Settings())."""
    settings = base or Settings()
    if path is not None:
        data = read_toml(path)
        settings = build_settings(data, settings)
    for item in overrides or []:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. loop.grasps=10")
        key, value = item.split("=", 1)
        section, name = key.strip().split(".", 1)
        settings = build_settings({section: {name: value.strip()}}, settings)
    return validate_settings(settings)
