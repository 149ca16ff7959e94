"""One grasp's record: the columns of results.csv, timings.csv and the report, stated once.

Every field of :class:`GraspRecord` is a column. Its metadata says where it goes:

- ``timing()``: a wall-clock phase time in seconds (``t_<phase>``), written to timings.csv and
  the run's timing file only (results.csv holds results, byte-identical for the same seed);
  the report's speed table has a row per phase;
- ``metric(label)``: a measure of the belief after the grasp, tabulated per object and
  controller in summary.md (``figure=True``: also a panel of Fig. 4 and a paired test);
- ``optional()``: a results.csv column that only some runs fill (the grasp's outcome, with
  outcome.lift): absent from results.csv when no run set it;
- anything else: a results.csv column (diagnosis), in field order.

So a new column is one line here: ``lifted: int = column(0)``. Light: importing it loads no
planner (the store and the report read results without one).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

TIMING = "timing"
METRIC = "metric"


def timing() -> Any:
    """A phase time field (seconds, default 0): timings.csv, not results.csv."""
    return dataclasses.field(default=0.0, metadata={"kind": TIMING})


def metric(label: str, figure: bool = False, default: float = float("nan")) -> Any:
    """A belief-quality field, ``label`` its name in the report; ``figure``: a Fig. 4 panel."""
    return dataclasses.field(default=default,
                             metadata={"kind": METRIC, "label": label, "figure": figure})


def column(default: Any) -> Any:
    """A plain results.csv column with its default (what a grasp that did not set it has)."""
    return dataclasses.field(default=default)


def optional() -> Any:
    """A column only some runs have (default None): results.csv holds it only when a run set
    it, so that a run without it writes the file it always wrote."""
    return dataclasses.field(default=None, metadata={"optional": True})


@dataclass
class GraspRecord:
    """What happened in one grasp, and the belief's quality after it (paper V-A-1)."""

    grasp: int
    eps: float = metric("approximation error eps", figure=True)
    omega: float = metric("variance on the true surface omega", figure=True)
    iou: float = metric("IoU with the true object")
    chamfer: float = metric("Chamfer distance to the true surface (m)")
    n_contacts: int = column(0)
    n_observations: int = column(0)
    bodies: str = column("")
    table_hit: bool = column(False)
    closed: bool = column(False)
    plan_status: str = column("")  # the solver's: converged, max_iterations or stalled
    plan_iterations: int = column(0)
    biased: bool = column(False)
    t_plan: float = timing()
    t_play: float = timing()
    t_close: float = timing()
    t_update: float = timing()
    t_metrics: float = timing()
    t_test: float = timing()  # outcome.lift: the lift test and the quality (0 without)
    # Diagnosis (docs/paper/diagnosis.md): where and how the grasp touched.
    v_star: float = column(float("nan"))  # the explore target V* of this grasp's plan
    first_touch: float = column(float("nan"))  # play()'s stop time in knots (nan: no touch)
    self_stop: bool = column(False)  # the approach stopped at a self-contact
    top_contacts: int = column(0)  # observations with an upward normal (n_z > 0.7)
    side_contacts: int = column(0)  # |n_z| <= 0.7
    bottom_contacts: int = column(0)  # n_z < -0.7
    v_contact: float = column(float("nan"))  # mean V at the new observations, before the update
    d_earlier: float = column(float("nan"))  # the new observations' least distance to earlier, m
    min_height: float = column(float("nan"))  # lowest new observation above the table top, m
    candidates: int = column(1)  # plans considered for this grasp
    # Coverage (experiments.coverage, reads the truth; never seen by a controller): the new
    # observations in the object's lower half and on its far side, each one's height fraction
    # and face, and the share of the exposed true surface within 3 cm of an observation after
    # the grasp.
    low_contacts: int = column(0)
    far_contacts: int = column(0)
    heights: str = column("")
    faces: str = column("")
    coverage: float = column(float("nan"))
    # loop.check_plan: 0 the plan's continuous check passed (or no check); 2 it stopped at the
    # robot or the table and the plan was played only up to there (1, a constrained repair,
    # was removed with loop.repair_rounds: docs/paper/variants.md).
    replanned: int = column(0)
    # The grasp's outcome on the truth (outcome.lift; experiments.outcome): the lift test held
    # it (0/1), its contacts are force closure (0/1), their Ferrari-Canny epsilon, the fingers
    # touching the object at the end of the hold.
    lifted: int | None = optional()
    force_closure: int | None = optional()
    ferrari_canny: float | None = optional()
    fingers_in_contact: int | None = optional()
    # Issue 31 (loop.candidate_plans > 1; experiments.imagine): the chosen candidate's
    # predicted information gain (the share of V on the belief's surface it removes); a study's
    # (explore-study, reads the truth) rank correlation of predicted against realised gain over
    # the grasp's candidates, and the chosen one's realised gain.
    predicted_gain: float | None = optional()
    gain_rank: float | None = optional()
    realised_gain: float | None = optional()
    # Issue 33 (sensing.model; experiments.sensing): the object contacts a sensor read (every
    # one under "body"; under "pads" those on a pad's patch) and those only felt as a force;
    # without "body": the pads that read them (";"-joined, one name per contact), the unsensed
    # contacts localised from the wrist's wrench (sensing.unsensed "wrench") and the swept
    # free-space points observed outside ("free").
    sensed_contacts: int = column(0)
    unsensed_contacts: int = column(0)
    pads_touched: str | None = optional()
    localised_contacts: int | None = optional()
    free_points: int | None = optional()

    def row(self) -> dict[str, Any]:
        """The record as a results row; the optional columns it did not set are left out."""
        return {k: v for k, v in self.__dict__.items()
                if not (v is None and k in OPTIONAL_FIELDS)}


def _fields(kind: str | None) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(GraspRecord) if f.metadata.get("kind") == kind
                 or (kind == "result" and f.metadata.get("kind") != TIMING))


def record_fields() -> tuple[str, ...]:
    """The results.csv columns of a grasp, in field order (every field but the timings)."""
    return tuple(f.name for f in _fields("result"))


def timing_fields() -> tuple[str, ...]:
    """The phase-time fields (seconds): timings.csv and the run's timing file only."""
    return tuple(f.name for f in _fields(TIMING))


def phases() -> tuple[str, ...]:
    """The phases whose times the timing fields hold (``t_plan`` -> ``plan``)."""
    return tuple(name.removeprefix("t_") for name in timing_fields())


def figure_metrics() -> tuple[str, ...]:
    """The metrics of Fig. 4's panels and the paired tests (eps, omega)."""
    return tuple(f.name for f in _fields(METRIC) if f.metadata.get("figure"))


def extra_metrics() -> tuple[str, ...]:
    """The other metrics, tabulated per object beside the figure's (IoU, Chamfer, ...)."""
    return tuple(f.name for f in _fields(METRIC) if not f.metadata.get("figure"))


def metric_labels() -> dict[str, str]:
    """Each metric's name in the report."""
    return {f.name: str(f.metadata["label"]) for f in _fields(METRIC)}


OPTIONAL_FIELDS = frozenset(f.name for f in dataclasses.fields(GraspRecord)
                            if f.metadata.get("optional"))
"""The columns results.csv holds only when some run set them."""
RECORD_FIELDS = record_fields()
TIMING_FIELDS = timing_fields()
PHASES = phases()
METRICS = figure_metrics()
EXTRA_METRICS = extra_metrics()
METRIC_LABELS = metric_labels()

__all__ = ["EXTRA_METRICS", "METRICS", "METRIC_LABELS", "OPTIONAL_FIELDS", "PHASES",
           "RECORD_FIELDS", "TIMING_FIELDS", "GraspRecord", "column", "extra_metrics",
           "figure_metrics", "metric", "metric_labels", "optional", "phases", "record_fields",
           "timing", "timing_fields"]
