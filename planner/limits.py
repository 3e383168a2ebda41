"""Named limits of the ``planner`` package (bounded work, issue 18), in one place."""

#: Largest number of poses an evaluation (``planner evaluate``) may resample a path into.
MAX_EVAL_POSES = 200_000

#: Largest occlusion mask (poses x landmarks booleans) one evaluation may ask for, in bytes.

#: Largest number of edge samples one motion may be cut into at the validity resolution
#: (``1 / validity_resolution`` per bounds diagonal, times the rotation part).
MAX_EDGE_SAMPLES = 100_000

#: Largest result files ``planner evaluate`` reads (bytes): ``result.json``, ``path.csv``,
#: ``scenario.yaml``.
MAX_RESULT_FILE_BYTES = 256 * 2**20

#: Largest ``localization.json`` the 3D view reads (bytes). ``evaluate`` writes about 200 bytes
#: per pose, so :data:`MAX_EVAL_POSES` poses stay under 64 MiB; a bigger file is refused
#: before it is parsed (a compact JSON list of numbers takes ~16x its size as Python objects).
MAX_LOCALIZATION_FILE_BYTES = 64 * 2**20

#: Seconds past ``time_limit`` that planning plus post-processing (simplification,
#: reorientation, the reported path) may take: the post-processing runs against the deadline
#: ``time_limit + POSTPROCESS_SLACK_S`` and is skipped (recorded in ``stats``) once it is past.
POSTPROCESS_SLACK_S = 0.5

#: The names of the files a result folder holds (``PlanResult.save``, ``planner evaluate``).
RESULT_FILES = ("result.json", "path.csv", "scenario.yaml", "plan.png", "localization.json", "view.html")
#: Files of a trajectory result folder (:meth:`planner.trajectory.result.TrajectoryResult.save`).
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

#: Most poses ``planner export`` writes (the rows of ``path.csv`` / ``trajectory.csv``): a bag's one
#: ``nav_msgs/Path`` message holds them all (about 100 bytes a pose), and ROS tools load it whole.
MAX_EXPORT_POSES = 1_000_000

#: Files that later commands add to a run's result folder beside the run's own record
#: (``planner evaluate`` writes ``localization.json``, with ``--localizer colmap`` also the two TUM
#: trajectories, ``planner view DIR`` writes ``view.html``): recognized as ours by their content
#: (:func:`planner.results.result.check_out_folder`), never by name alone.
COMPANION_FILES = ("localization.json", "localization_estimated.tum", "localization_true.tum", "view.html")

#: Seconds a writer into a result folder (``run``/``optimize --out``, ``evaluate``) waits for the
#: lock held by another writer into a folder of the same parent before it is refused (one line).
OUT_LOCK_TIMEOUT_S = 60.0

#: Longest error line the CLI prints (characters); a longer one keeps its start and its end (the
#: cause) and loses the middle.
MAX_ERROR_LINE_CHARS = 1000

#: Largest number of B-spline control points a trajectory optimization may use
#: (``length / trajectory.control_spacing + 3``): the initial fit is a dense ``(4 n, n)``
#: least-squares problem (``O(n^2)`` bytes, ``O(n^3)`` time: 1000 points take about 3 s).
MAX_TRAJECTORY_CONTROL_POINTS = 1000

#: Largest number of cost samples (``length / trajectory.sample_spacing``) the optimizer
#: evaluates per cost call (each L-BFGS-B evaluation queries the field at all of them).
MAX_TRAJECTORY_COST_SAMPLES = 200_000

#: Largest number of reported samples (``length / trajectory.sample_spacing``) and of densely
#: checked poses (``length / trajectory.check_spacing``) of one optimized trajectory, each.
MAX_TRAJECTORY_SAMPLES = 1_000_000

#: Largest estimated working memory (bytes) of one trajectory optimization
#: (:func:`planner.trajectory.optimize.trajectory_budget`: the fit, the fine parametrization, the cost,
#: reported and checked samples).
MAX_TRAJECTORY_BYTES = 2**30

#: Pose-landmark pairs per chunk of the localization simulation (:func:`planner.evaluation.localization.simulate_localization`
#: processes ``max(1, LOCALIZATION_CHUNK_PAIRS // M)`` poses at a time): bounds its working memory
#: (under 2 kB per pair, :func:`planner.evaluation.localization.localization_bytes`) whatever the spacing.
LOCALIZATION_CHUNK_PAIRS = 2**15

#: Largest estimated working memory (bytes) of one evaluation (``planner evaluate``): the
#: per-pose arrays and records plus one chunk (:func:`planner.evaluation.evaluate.evaluation_bytes`).
MAX_EVAL_BYTES = 2 * 2**30

#: Largest number of pose-landmark pairs (poses x landmarks: the projections, measurements and
#: occlusion rays, vectorized) of one evaluation; bounds their time (the pose count bounds the
#: solver's, which is per pose: tens of ms each when tracking, ``init="previous"``).
MAX_EVAL_PAIRS = 200_000_000

#: The real localizer (:mod:`planner.evaluation.colmap_localizer`, ``evaluate --localizer colmap``):
#: a pose whose RANSAC PnP keeps fewer inliers than this is a failure (``too_few_inliers``).
COLMAP_MIN_INLIERS = 12
#: ... and one whose estimate is farther than this from the true pose (m, deg) is a failure
#: (``error_above_threshold``): a pose a robot would not trust.
COLMAP_MAX_POSITION_ERROR_M = 0.25
COLMAP_MAX_ROTATION_ERROR_DEG = 5.0
#: Lowe's ratio of the descriptor matching: best map point's distance below this times the second best.
LOWE_RATIO = 0.8
#: Image-descriptor x map-descriptor distances per chunk of the matcher: the float32 distances (4
#: bytes each) and the mask of the best point's descriptors (1) bound its working memory to
#: ~40 MiB whatever the image and the map.
MATCH_CHUNK_PAIRS = 2**23
#: Largest number of poses the real localizer is asked to localize along one path (each is a rendered
#: image, SIFT and matching: about a second or two on these CPUs); a smaller spacing is refused.
MAX_COLMAP_EVAL_POSES = 20_000

#: Largest ``planner.rewire_factor``: RRT*'s rewiring radius (or k) times 100 already connects
#: every new state to the whole tree; beyond it only the arithmetic grows.
MAX_REWIRE_FACTOR = 100.0
