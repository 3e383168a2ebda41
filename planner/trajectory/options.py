"""The trajectory optimizer's options (``trajectory:``), beside the optimizer they configure.

The section is the options: :class:`TrajectoryOptions` is both the YAML schema of the
``trajectory:`` keys (:mod:`scenes.schema`) and what
:func:`planner.trajectory.optimize.optimize_problem` takes. ``init`` chooses from the registry
of initial guesses, :data:`planner.trajectory.inits.INITS`.
"""

from __future__ import annotations

from dataclasses import dataclass

from field.limits import MIN_ACCELERATION, MIN_SPACING, MIN_SPEED, MIN_TRAJECTORY_SPACING
from scenes.schema import check_fields, parse_spec, replace_spec
from scenes.schema import spec_field as _f

from .inits import INITS

__all__ = ["TrajectoryOptions", "SECTION"]

#: The YAML section of the options (the prefix of their keys in messages).
SECTION = "trajectory"


@dataclass(frozen=True)
class TrajectoryOptions:
    """The trajectory optimizer's options: the scenario's ``trajectory:`` section itself
    (:func:`planner.trajectory.optimize.optimize_problem`, :func:`planner.optimize_trajectory`).

    Built in Python, from data (:meth:`from_dict`) or changed (:meth:`replace`), they are
    validated as the YAML is, by the same declarations (``ScenarioError`` naming the
    ``trajectory.*`` key).
    """

    init: str = _f("rrtstar", kind="str", choices=INITS,
                   doc="Initial guess: the RRT* solution of the scenario, the straight line start -> goal, or the "
                       "lattice max-min path (planner.trajectory.maximin: the widest path of the field metric).")
    max_speed: float = _f(1.0, kind="float", gt=0.0, ge=MIN_SPEED, le=100.0, unit="m/s", doc="Speed limit of the body origin.")
    max_acceleration: float = _f(1.0, kind="float", gt=0.0, ge=MIN_ACCELERATION, le=1000.0, unit="m/s^2",
                                 doc="Acceleration limit of the body origin.")
    control_spacing: float = _f(0.5, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                                doc="Spacing of the B-spline control points along the initial guess.")
    sample_spacing: float = _f(0.1, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                               doc="Spacing of the cost samples along the initial guess.")
    check_spacing: float = _f(0.05, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                              doc="Spacing of the dense collision check of the result.")
    clearance: float = _f(0.1, kind="float", ge=0.0, unit="m",
                          doc="Extra clearance beyond the robot's radius + margin below which the collision cost acts.")
    distance_pitch: float = _f(0.1, kind="float", gt=0.0, ge=MIN_SPACING, unit="m",
                               doc="Node spacing of the scene's distance field.")
    smoothness_weight: float = _f(1.0, kind="float", ge=0.0,
                                  doc="Weight of the integrated squared jerk (1 = the minimum-jerk straight line).")
    yaw_smoothness_weight: float = _f(0.01, kind="float", ge=0.0, doc="Weight of the integrated squared yaw jerk.")
    information_weight: float = _f(30.0, kind="float", ge=0.0,
                                   doc="Weight of the mean threshold potential of the information (objective.threshold or the planner "
                                       "default) along the samples.")
    min_information_weight: float = _f(20.0, kind="float", ge=0.0,
                                       doc="Weight of the soft maximum of the shaped deficits (the soft minimum information).")
    information_gain_weight: float = _f(50.0, kind="float", ge=0.0,
                                        doc="Weight of the mean log gain above zero, ``-mean log(1 + max(m, 0) / |threshold|)``: "
                                            "keeps raising the information where the threshold potential is already 0.")
    collision_weight: float = _f(1000.0, kind="float", ge=0.0,
                                 doc="Weight of the squared clearance deficit (per m^2, summed over samples).")
    limit_weight: float = _f(10.0, kind="float", ge=0.0, doc="Weight of the speed and acceleration limit penalties.")
    max_iterations: int = _f(200, kind="int", gt=0, le=100_000, doc="L-BFGS-B iterations per round.")
    max_rounds: int = _f(3, kind="int", gt=0, le=20,
                         doc="L-BFGS-B rounds: while the trajectory's minimum information is below the "
                             "initial guess's, min_information_weight is multiplied by 4 and the optimization goes on "
                             "(1 = a single round).")

    def __post_init__(self):
        check_fields(self, SECTION)

    @classmethod
    def from_dict(cls, data):
        """Options from a mapping of ``trajectory:`` keys (missing keys: the defaults)."""
        return parse_spec(cls, dict(data), SECTION, ".")

    def replace(self, **changes):
        """A copy with ``changes`` (``trajectory:`` keys), validated (``ScenarioError`` naming the key)."""
        return replace_spec(self, changes, SECTION)
