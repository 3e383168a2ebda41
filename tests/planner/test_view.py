"""The interactive 3D view (planner/view.py): content, decimation budget, errors, and a real
browser (headless Chromium; skipped with a reason when none is installed)."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest

pytest.importorskip("plotly")

from planner import plan  # noqa: E402
from planner.cli import build_parser, main  # noqa: E402
from planner.evaluate import evaluate_result_dir, localization_camera  # noqa: E402
from planner.localization import visible_landmarks  # noqa: E402
from planner.view import (  # noqa: E402
    VIEW_FILE,
    ViewBudget,
    build_figure,
    find_browser,
    render_html,
    run_browser,
    view_data,
    write_view,
)

SMALL = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 600, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: 150, validity_resolution: 0.02}
objective: {information_weight: 1.0, metric: trace}
"""

LAYERS = ("scene mesh", "landmarks", "path (trace)", "camera frustums", "camera at the selected pose",
          "landmarks seen at the selected pose", "best view directions", "start", "goal", "localization error (mm)")


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    """A planned, saved (with view.html) and evaluated result folder."""
    root = tmp_path_factory.mktemp("view")
    (root / "small.yaml").write_text(SMALL)
    r = plan(root / "small.yaml", seed=1)
    assert r.solved
    d = r.save(root / "plan", plot=False, view=True)
    assert (d / VIEW_FILE).is_file()  # PlanResult.save(view=True)
    evaluate_result_dir(d)
    write_view(d)  # again, now with the localization errors
    return d


def _names(fig):
    return [t.name for t in fig.data]


def test_html_self_contained_with_layers(result_dir):
    html = (result_dir / VIEW_FILE).read_text()
    assert not re.search(r"<script[^>]+src\s*=\s*[\"']?(https?:)?//", html), "a script is loaded from the network"
    assert "<link" not in html
    assert "Plotly.newPlot" in html and len(html) > 1_000_000  # plotly.js inlined (several MB)
    for name in LAYERS:
        assert f'"name":"{name}' in html, name
    assert '"sliders"' in html and "localization error" in html


def test_seen_landmarks_equal_visible_landmarks(result_dir):
    from planner.scenario import _world_and_field
    from scenes import load_scenario

    data = view_data(result_dir, field=False)
    world, _ = _world_and_field(load_scenario(result_dir / "scenario.yaml"), need_field=False)
    cam = localization_camera(load_scenario(result_dir / "scenario.yaml"))
    for j in (0, len(data.pose_index) // 2, len(data.pose_index) - 1):
        k = int(data.pose_index[j])
        t, R = data.positions[k:k + 1], data.rotations[k:k + 1]
        want = visible_landmarks(t, R, world.landmarks, cam, visible_mask=world.occlusion.visible(t, world.landmarks))
        np.testing.assert_array_equal(data.seen[j], np.flatnonzero(want[0]))
    # the slider step of a pose carries exactly those landmarks
    fig = build_figure(data)
    names = _names(fig)
    i_seen = names.index("landmarks seen at the selected pose")
    j = len(data.pose_index) // 2
    args = fig.layout.sliders[0].steps[j].args
    pos = list(args[2]).index(i_seen)
    xs = np.array(args[0]["x"][pos], dtype=float)
    np.testing.assert_allclose(np.sort(xs), np.sort(np.round(data.landmarks[data.seen[j], 0], 3)))
    # the localization error is there after evaluate
    assert data.pose_error is not None and np.isfinite(data.pose_error).any()
    assert "localization error" in args[1]["title.text"]


def test_warehouse_budget_and_size(tmp_path):
    budget = ViewBudget(max_landmarks=1000, max_frustums=5, max_slider_poses=2, max_field_cells=300)
    data = view_data("warehouse", budget=budget)
    assert len(data.landmarks) == 3000 and len(data.drawn_landmarks) <= 1000
    fig = build_figure(data, budget)
    drawn = sum(len(t.x) for t in fig.data if t.name.startswith("landmarks") and "selected" not in t.name)
    assert drawn <= 1000
    field = [t for t in fig.data if t.name.startswith("field at z")][0]
    assert 0 < len(field.x) <= 300 and len(data.field_positions) <= 300
    assert len(fig.layout.sliders[0].steps) <= 2
    out = tmp_path / "wh.html"
    out.write_text(render_html(data, budget))
    # the default budget on the same scene: under 20 MB
    default = write_view("warehouse", tmp_path / "wh_default.html")
    assert default.stat().st_size < 20e6 and out.stat().st_size < default.stat().st_size
    html = default.read_text()
    for name in ("scene mesh", "landmarks: shelf", "start", "goal", "best view directions"):
        assert f'"name":"{name}' in html


def test_scenario_view_cli(tmp_path, capsys):
    out = tmp_path / "room.html"
    assert main(["view", "room", "--out", str(out), "--no-field"]) == 0
    assert out.is_file() and "room" in capsys.readouterr().out
    html = out.read_text()
    assert '"name":"start"' in html and '"name":"goal"' in html and '"name":"path' not in html


def test_bad_input_names_the_path(tmp_path, capsys):
    empty = tmp_path / "not_a_result"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=re.escape(str(empty / "result.json"))):
        write_view(empty)
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    with pytest.raises(ValueError, match=re.escape(str(txt))):
        write_view(txt)
    for src in (empty, txt, tmp_path / "missing.yaml"):
        capsys.readouterr()
        assert main(["view", str(src)]) == 1
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and str(src) in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("foo: 1\n")
    assert main(["view", str(bad)]) == 1
    assert capsys.readouterr().err.count("\n") == 1
    with pytest.raises(ValueError, match="out_path"):
        write_view("room", tmp_path / "x.png")
    with pytest.raises(ValueError, match="budget.max_landmarks"):
        ViewBudget(max_landmarks=0)


def test_plotly_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    with pytest.raises(ImportError, match=re.escape(".[view]")):
        write_view("room", "x.html")


def test_cli_arguments():
    a = build_parser().parse_args(["view", "DIR", "--open", "--out", "a.html", "--z", "1.5"])
    assert a.command == "view" and a.open and a.out == "a.html" and a.z == 1.5
    assert build_parser().parse_args(["run", "room", "--out", "o", "--view"]).view


PROBE = """<script>
window.__errs = [];
window.addEventListener('error', function (e) { window.__errs.push('error: ' + (e.message || e)); });
window.addEventListener('unhandledrejection', function (e) { window.__errs.push('rejection: ' + e.reason); });
(function () { var ce = console.error; console.error = function () {
  window.__errs.push('console.error: ' + Array.prototype.map.call(arguments, String).join(' '));
  ce.apply(console, arguments); }; })();
window.addEventListener('load', function () { setTimeout(function () {
  var gd = document.querySelector('.js-plotly-plot'), out = {};
  try {
    var steps = gd.layout.sliders[0].steps, s = steps[steps.length - 1];   // move the slider to its end
    Plotly.update(gd, s.args[0], s.args[1], s.args[2]);
    var sc = gd._fullLayout.scene._scene;
    out = {traces: gd._fullData.map(function (t) { return t.name; }),
           legend: document.querySelectorAll('.legend .traces').length,
           canvases: document.querySelectorAll('canvas').length,
           webgl: !!(sc && sc.glplot), title: gd._fullLayout.title.text};
  } catch (e) { window.__errs.push('probe: ' + e); }
  out.errors = window.__errs;
  var pre = document.createElement('pre'); pre.id = 'view-probe'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
}, 2000); });
</script>"""


@pytest.mark.skipif(find_browser() is None, reason="no chromium on PATH (apt-get install chromium; .ci/run installs it)")
def test_real_browser_renders_without_errors(result_dir, tmp_path):
    from PIL import Image

    html = (result_dir / VIEW_FILE).read_text()
    probed = tmp_path / "probed.html"
    probed.write_text(html.replace("<head>", "<head>" + PROBE, 1))
    png = tmp_path / "shot.png"
    # one run: the DOM (with the probe's report) on stdout and a screenshot at the end of the time budget
    res = run_browser(probed.resolve().as_uri(), "--dump-dom", f"--screenshot={png}", window_size=(1200, 800),
                      budget_ms=10000)
    m = re.search(r'<pre id="view-probe">(.*?)</pre>', res.stdout, re.S)
    assert m, f"the page did not finish (exit {res.returncode}): {res.stderr[-500:]}"
    import html as html_mod

    probe = json.loads(html_mod.unescape(m.group(1)))
    assert probe["errors"] == [], probe["errors"]  # no JavaScript error, also after moving the slider
    assert probe["webgl"] and probe["canvases"] >= 1
    assert probe["legend"] >= 8
    for name in ("scene mesh", "path (trace)", "camera at the selected pose"):
        assert name in probe["traces"]
    assert "localization error" in probe["title"]

    assert png.is_file(), res.stderr[-500:]
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape[:2] == (800, 1200)
    white = np.all(img >= 245, axis=2)
    assert white.mean() < 0.95, f"the page is nearly blank ({100 * white.mean():.0f} % white)"
    # the 3D area (right of the legend, above the slider) holds the drawing: many distinct colours
    scene = img[150:600, 300:1050].reshape(-1, 3)
    colours = {tuple(c) for c in (scene // 16).tolist()}
    assert len(colours) >= 40, len(colours)
    # the legend (left) is drawn: dark text on white
    assert np.mean(np.all(img[120:450, 0:250] < 100, axis=2)) > 0.005
    assert np.mean(~np.all(scene >= 245, axis=1)) > 0.2


def test_run_view_without_plotly_is_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    assert main(["run", "room", "--out", str(tmp_path / "o"), "--view", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ".[view]" in err and not (tmp_path / "o").exists()


def test_worst_case_page_within_budget(result_dir):
    """A scene at every default limit (50,000 triangles, 100,000 landmarks all seen at every
    slider pose, 2,500 field cells, a long path) still gives a page under 20 MB."""
    import dataclasses

    budget = ViewBudget()
    base = view_data(result_dir, budget=budget, field=False)
    rng = np.random.default_rng(0)
    n_tri, n_lm, n_cells, K = budget.max_triangles, 100_000, budget.max_field_cells, 5_000
    lm = rng.uniform(0, 50, (n_lm, 3))
    t = np.cumsum(rng.uniform(0, 0.02, (K, 3)), axis=0)
    P = len(base.pose_index)
    big = dataclasses.replace(
        base, triangles=rng.uniform(0, 50, (n_tri, 3, 3)), triangle_textured=rng.random(n_tri) < 0.5, landmarks=lm,
        landmark_labels=np.array(["a", "b"], dtype=object)[rng.integers(0, 2, n_lm)],
        drawn_landmarks=np.arange(0, n_lm, n_lm // budget.max_landmarks), positions=t,
        rotations=np.broadcast_to(np.eye(3), (K, 3, 3)).copy(), information=rng.random(K),
        arc_length=np.linspace(0, 100, K), pose_index=np.linspace(0, K - 1, P).astype(int),
        seen=[np.arange(n_lm)] * P, field_positions=rng.uniform(0, 50, (n_cells, 3)),
        field_axes=np.tile([1.0, 0, 0], (n_cells, 1)), field_value=rng.random(n_cells), field_z=1.0,
        field_metric="trace",
    )  # fmt: skip
    fig = build_figure(big, budget)
    seen = fig.data[[t.name for t in fig.data].index("landmarks seen at the selected pose")]
    assert len(seen.x) <= budget.max_seen_landmarks
    assert sum(len(t.x) for t in fig.data if t.name.startswith("landmarks:")) <= budget.max_landmarks
    assert len(fig.data[[t.name for t in fig.data].index("path (trace)")].x) <= budget.max_path_points
    size = len(render_html(big, budget).encode())
    assert size < 20e6, f"{size / 1e6:.1f} MB"
