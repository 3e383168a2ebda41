"""Named limits of the ``planner`` package (bounded work, issue 18), in one place."""

#: Largest number of poses an evaluation (``planner evaluate``) may resample a path into.
MAX_EVAL_POSES = 200_000

#: Largest occlusion mask (poses x landmarks booleans) one evaluation may ask for, in bytes.
MAX_EVAL_MASK_BYTES = 2 * 2**30

#: Largest number of edge samples one motion may be cut into at the validity resolution
#: (``1 / validity_resolution`` per bounds diagonal, times the rotation part).
MAX_EDGE_SAMPLES = 100_000

#: Largest result files ``planner evaluate`` reads (bytes): ``result.json``, ``path.csv``,
#: ``scenario.yaml``.
MAX_RESULT_FILE_BYTES = 256 * 2**20

#: Seconds past ``time_limit`` that planning plus post-processing (simplification,
#: reorientation, the reported path) may take: the post-processing runs against the deadline
#: ``time_limit + POSTPROCESS_SLACK_S`` and is skipped (recorded in ``stats``) once it is past.
POSTPROCESS_SLACK_S = 0.5

#: The names of the files a result folder holds (``PlanResult.save``, ``planner evaluate``).
RESULT_FILES = ("result.json", "path.csv", "scenario.yaml", "plan.png", "localization.json", "view.html")
#: Files of a trajectory result folder (:meth:`planner.trajectory.TrajectoryResult.save`).
TRAJECTORY_FILES = ("result.json", "trajectory.csv", "scenario.yaml", "trajectory.png")
#: Every file of a run of either kind: what a new run into an old folder removes when it does not write it.
RUN_FILES = tuple(dict.fromkeys((*RESULT_FILES, *TRAJECTORY_FILES)))

#: The information objective is degenerate (an error) when the metric's spread over random
#: valid poses is at most this fraction of its largest magnitude (or the metric is 0 there).
DEGENERATE_RTOL = 1e-9

#: Largest tilt (deg) of a start or goal attitude, away from a pure rotation about world +z,
#: accepted by the level-body spaces (``xyz_yaw``, ``xyz_best_yaw``); a larger tilt is refused
#: naming the key (it would silently become its yaw). 0.01 deg absorbs a quaternion written with
#: four or five decimals.
YAW_TILT_TOL_DEG = 0.01

#: Two start and goal positions closer than this (m) are the same position: with different
#: attitudes that is a pure rotation, which the planner refuses (it plans translations).
SAME_POSITION_TOL = 1e-9
