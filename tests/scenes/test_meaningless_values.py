"""Parseable but physically meaningless scenario values are refused with their YAML key and value
(the schema of scenes/scenario.py and the public field API); nothing silently plans nonsense."""

import json
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import PointCloudInformation, QuadraticVisibility
from field.limits import MAX_COORDINATE, MAX_HALF_FOV, MAX_SIGMA, MIN_HALF_FOV, MIN_SIGMA
from field.visibility import ConeVisibility
from planner.worlds import PlanScenario as Scenario
from planner.worlds import scenario_from_dict
from scenes import ScenarioError
from tests.helpers import run_bounded
from tests.scenes.test_scenes_scenario import MINIMAL, _with, iter_schema  # the schema tests' minimal scenario


def _error(d, check_world=False):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(d, check_world=check_world)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(exc.value.path)
    return msg


PINHOLE = {"model": "pinhole", "fx": 300.0, "fy": 300.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}

# (key, value, regex of the whole message); each value was accepted (or failed with an
# unrelated key or a traceback later) before the fix
CASES = [
    ("camera.half_fov_deg", 1e-4,
     r"^camera\.half_fov_deg: must be in \[2\.0, 178\.0\] deg \(the quadratic visibility fit is ill-conditioned "
     r"outside\), got 0\.0001$"),
    ("camera.half_fov_deg", 179.9999, r"^camera\.half_fov_deg: must be in \[2\.0, 178\.0\] deg .*got 179\.9999$"),
    ("camera.pixel_noise", 1e-200, r"^camera\.pixel_noise: must be >= 1e-06, got 1e-200$"),
    ("camera.pixel_noise", 1e6, r"^camera\.pixel_noise: must be <= 100\.0, got 1000000\.0$"),
    ("camera.focal_length_px", 1e200, r"^camera\.focal_length_px: must be <= 10000000\.0, got 1e\+200$"),
    ("camera.focal_length_px", 1e-200, r"^camera\.focal_length_px: must be >= 1\.0, got 1e-200$"),
    ("camera.max_range", 1e-300, r"^camera\.max_range: must be >= 0\.001, got 1e-300$"),
    ("camera.max_range", 1e300, r"^camera\.max_range: must be <= 4000000\.0, got 1e\+300$"),
    ("camera.min_range", 1e300, r"^camera\.min_range: must be <= 4000000\.0, got 1e\+300$"),
    ("field.max_range", 1e-300, r"^field\.max_range: must be >= 0\.001, got 1e-300$"),
    ("field.voxel_size", 1e-300, r"^field\.voxel_size: must be >= 0\.001, got 1e-300$"),
    ("landmarks.scale", 1e300, r"^landmarks\.scale: must be <= 1000000\.0, got 1e\+300$"),
    ("landmarks.scale", 1e-300, r"^landmarks\.scale: must be >= 1e-06, got 1e-300$"),
    ("scene.scale", 1e300, r"^scene\.scale: must be <= 1000000\.0, got 1e\+300$"),
    ("start.position", [1e300, 1.0, 1.5], r"^start\.position\[0\]: must be <= 1000000\.0, got 1e\+300$"),
    ("goal.position", [1.0, -1e7, 1.5], r"^goal\.position\[1\]: must be >= -1000000\.0, got -10000000\.0$"),
    ("goal.yaw_deg", 1e300, r"^goal\.yaw_deg: must be <= 3600\.0, got 1e\+300$"),
    ("scene.solids", [[[0.0, 0.0, 0.0], [1e300, 1.0, 1.0]]],
     r"^scene\.solids\[0\]\[1\]\[0\]: must be <= 1000000\.0, got 1e\+300$"),
    ("trajectory.max_speed", 1e-300, r"^trajectory\.max_speed: must be >= 0\.001, got 1e-300$"),
    ("trajectory.max_acceleration", 1e-300, r"^trajectory\.max_acceleration: must be >= 0\.001, got 1e-300$"),
    ("trajectory.control_spacing", 1e-300, r"^trajectory\.control_spacing: must be >= 1e-06, got 1e-300$"),
    ("trajectory.sample_spacing", 5e-324, r"^trajectory\.sample_spacing: must be >= 1e-06, got 5e-324$"),
    ("trajectory.check_spacing", 1e-300, r"^trajectory\.check_spacing: must be >= 1e-06, got 1e-300$"),
    ("trajectory.distance_pitch", 1e-300, r"^trajectory\.distance_pitch: must be >= 0\.001, got 1e-300$"),
    ("objective.threshold", 1e300, r"^objective\.threshold: must be <= 1e\+250, got 1e\+300$"),
    ("objective.threshold", -1e300, r"^objective\.threshold: must be >= -1e\+250, got -1e\+300$"),
    ("planner.min_information", -1e300, r"^planner\.min_information: must be >= -1e\+250, got -1e\+300$"),
    ("camera", dict(PINHOLE, fx=1e200), r"^camera\.fx: must be <= 10000000\.0, got 1e\+200$"),
    ("camera", dict(PINHOLE, fx=1e6, fy=1e6),
     r"^camera\.fx: the pinhole's half field of view 0\.0183 deg must be in \[2\.0, 178\.0\] deg \(the quadratic "
     r"visibility fit is ill-conditioned outside\)"),
    ("camera", dict(PINHOLE, cx=1e300), r"^camera\.cx: must be <= 10000000\.0, got 1e\+300$"),
]


@pytest.mark.parametrize("key, value, pattern", CASES, ids=[f"{k}={v!r}"[:50] for k, v, _ in CASES])
def test_meaningless_value_is_refused_naming_its_key(key, value, pattern):
    msg = _error(_with(MINIMAL, key, value))
    assert re.search(pattern, msg), msg


def test_field_box_beyond_the_coordinate_bound():
    d = _with(_with(MINIMAL, "field.lower", [-1e300, 0.0, 0.0]), "field.upper", [6.0, 6.0, 3.0])
    assert re.search(r"^field\.lower\[0\]: must be >= -1000000\.0, got -1e\+300$", _error(d))


def test_transform_translation_beyond_the_coordinate_bound(tmp_path):
    lm = tmp_path / "lm.txt"
    lm.write_text("1 1 1\n2 2 2\n")
    t = [[1.0, 0.0, 0.0, 1e300], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    d = _with(_with(MINIMAL, "landmarks", {"source": "file", "file": str(lm), "transform": t}), "name", "t")
    assert re.search(r"^landmarks\.transform\[0\]\[3\]: translation must be within \+-1000000\.0 m, got 1e\+300$",
                     _error(d))


def test_sigma_from_pixel_noise_and_focal_length_in_range():
    # both values inside their own ranges, their ratio outside the bearing-noise range
    d = _with(_with(MINIMAL, "camera.pixel_noise", 1e-6), "camera.focal_length_px", 1e7)
    assert re.search(r"^camera\.pixel_noise: the bearing noise pixel_noise / focal_length_px = 1e-13 rad must be in "
                     r"\[1e-09, 3\.14159\] rad", _error(d))


def test_values_inside_the_ranges_still_load():
    for key, value in [("camera.half_fov_deg", 2.0), ("camera.half_fov_deg", 178.0), ("camera.max_range", 0.001),
                       ("field.voxel_size", 1e-3), ("trajectory.max_speed", 1e-3), ("objective.threshold", -1e250),
                       ("camera.pixel_noise", 1e-6), ("camera.focal_length_px", 1e7)]:
        assert isinstance(scenario_from_dict(_with(MINIMAL, key, value), check_world=False), Scenario), key


# ----------------------------------------------------------------------------- the field API
LM = np.array([[1.0, 1.0, 1.0], [2.0, 1.5, 1.0]])


BUILD_CASES = [
    (dict(sigma=1e-200), r"^sigma: must be in \[1e-09, 3\.14159\] rad \(1 / sigma\^2 finite and normal\), got 1e-200$"),
    (dict(sigma=1e200), r"^sigma: must be in \[1e-09, 3\.14159\] rad .*got 1e\+200$"),
    (dict(max_range=1e-300), r"^max_range: must be in \[0\.001, 4000000\.0\] m or None, got 1e-300$"),
    (dict(min_range=1e300), r"^min_range: must be in \[0, 4000000\.0\] m, got 1e\+300$"),
    (dict(voxel_size=1e-300), r"^voxel_size: must be >= 0\.001 m, got 1e-300$"),
    (dict(landmarks=[[1e300, 0.0, 0.0]]),
     r"^landmarks\[0\]: coordinates must be within \+-1000000\.0 m, got \[1e\+300, 0\.0, 0\.0\]$"),
    (dict(upper=[1e300, 3.0, 3.0]),
     r"^upper: coordinates must be within \+-1000000\.0 m, got \[1e\+300, 3\.0, 3\.0\]$"),
]

_BUILD_CODE = """
import json
from field import InformationField, QuadraticVisibility
out = []
for kwargs in {cases!r}:
    args = dict(landmarks=[[1.0, 1.0, 1.0], [2.0, 1.5, 1.0]], lower=[0.0, 0.0, 0.0], upper=[3.0, 3.0, 3.0],
                voxel_size=1.0, visibility=QuadraticVisibility.from_fov(0.8), sigma=0.01)
    args.update(kwargs)
    try:
        InformationField.build(**args)
        out.append("built")
    except ValueError as exc:
        out.append(str(exc))
print(json.dumps(out))
"""


def test_field_build_refuses_meaningless_arguments():
    # in a bounded subprocess: before the fix max_range=1e-300 did not return (landmark buckets)
    r = run_bounded(_BUILD_CODE.format(cases=[k for k, _ in BUILD_CASES]), timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    messages = json.loads(r.stdout.strip().splitlines()[-1])
    for (kwargs, pattern), msg in zip(BUILD_CASES, messages, strict=True):
        assert re.search(pattern, msg), (kwargs, msg)


@pytest.mark.parametrize("half_fov", [1e-6, math.pi - 1e-6])
def test_visibility_models_refuse_an_ill_conditioned_fov(half_fov):
    pattern = (r"^half_fov: must be in \[0\.0349066, 3\.10669\] rad \(2\.0 to 178\.0 deg; the quadratic visibility "
               r"fit is ill-conditioned outside\)")
    with pytest.raises(ValueError, match=pattern):
        QuadraticVisibility.from_fov(half_fov)
    with pytest.raises(ValueError, match=pattern):
        ConeVisibility(half_fov=half_fov)


def test_pointcloud_refuses_meaningless_sigma_and_landmarks():
    with pytest.raises(ValueError, match=r"^sigma: must be in \[1e-09, 3\.14159\] rad"):
        PointCloudInformation(LM, sigma=1e-200)
    with pytest.raises(ValueError, match=r"^landmarks\[1\]: coordinates must be within \+-1000000\.0 m"):
        PointCloudInformation([[0.0, 0.0, 0.0], [0.0, 0.0, -2e6]], sigma=0.01)


def test_fit_conditioning_at_the_stated_limits():
    """The stated range is where the fit's condition number stays below 5e3 (measured here)."""
    def cond(alpha):
        c = math.cos(alpha)
        return np.linalg.cond(np.array([[1.0, -1.0, 1.0], [c * c, c, 1.0], [1.0, 1.0, 1.0]]))

    assert cond(MIN_HALF_FOV) < 5e3 and cond(MAX_HALF_FOV) < 5e3
    assert cond(0.5 * MIN_HALF_FOV) > 1e4 and cond(math.pi - 0.5 * (math.pi - MAX_HALF_FOV)) > 1e4
    assert 0.0 < MIN_SIGMA**2 and math.isfinite(1.0 / MIN_SIGMA**2) and MAX_SIGMA**2 > 0.0
    assert MAX_COORDINATE == 1e6


# ----------------------------------------------------------------------------- property
NUMERIC = [(k, m) for k, m, _ in iter_schema() if m["kind"] in ("float", "int", "vec3")
           and k not in ("field.lower", "field.upper")]  # those two only in pairs (above)
EXTREME = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-200, 1e-4, 179.9999, 1e6 + 1.0, 1e200, 1e300,
                     -1e300, 1.7976931348623157e308]),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(item=st.sampled_from(NUMERIC), x=EXTREME, index=st.integers(0, 2), as_int=st.booleans())
def test_extreme_numbers_give_a_scenario_or_one_line_error_naming_the_key(item, x, index, as_int):
    key, m = item
    if m["kind"] == "vec3":
        value = [1.0, 1.0, 1.5]
        value[index] = x
    elif m["kind"] == "int" and as_int and math.isfinite(x):
        value = int(x)
    else:
        value = x
    try:
        s = scenario_from_dict(_with(MINIMAL, key, value), check_world=False)
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg
        assert exc.path == key or exc.path.startswith(key + "["), (key, value, msg)
        assert msg.startswith(exc.path + ": ")
        return
    assert isinstance(s, Scenario)
    sigma = s.camera.sigma()
    assert MIN_SIGMA <= sigma <= MAX_SIGMA and math.isfinite(1.0 / sigma**2)
    assert MIN_HALF_FOV <= s.camera.half_fov() <= MAX_HALF_FOV
    for p in (s.start.position, s.goal.position):
        assert all(abs(c) <= MAX_COORDINATE for c in p)
