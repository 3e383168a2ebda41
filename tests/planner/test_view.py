"""The interactive 3D view (planner/view.py): content, decimation budget, errors, and a real
browser (headless Chromium; skipped with a reason when none is installed)."""

from __future__ import annotations

import json
import os
import re
import sys

import numpy as np
import pytest

pytest.importorskip("plotly")

from planner import plan  # noqa: E402
from planner.cli import build_parser, main  # noqa: E402
from planner.evaluation.evaluate import evaluate_result_dir, localization_camera  # noqa: E402
from planner.evaluation.localization import visible_landmarks  # noqa: E402
from planner.presentation.view import (  # noqa: E402
    VIEW_FILE,
    ViewBudget,
    add_view,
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
def planned(tmp_path_factory):
    """``(folder, PlanResult)`` of the small scenario, planned once for the module."""
    root = tmp_path_factory.mktemp("view")
    (root / "small.yaml").write_text(SMALL)
    r = plan(root / "small.yaml", seed=1)
    assert r.solved
    return root, r


@pytest.fixture(scope="module")
def result_dir(planned):
    """A planned, saved (with view.html) and evaluated result folder."""
    root, r = planned
    d = r.save(root / "plan", plot=False, extra=add_view)
    assert (d / VIEW_FILE).is_file()  # PlanResult.save(extra=add_view)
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
    from planner.api import world_and_field as _world_and_field
    from planner.worlds import load_scenario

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
@pytest.mark.slow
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


@pytest.mark.slow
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


# ------------------------------------------------------------------------------------------------
# Hostile result folders: what `evaluate` refuses, `view` refuses too; user strings are escaped
# ------------------------------------------------------------------------------------------------

#: Markup in every user-controlled string: a link, a style, an image with a handler.
MARKUP = '<a href="http://x">L</a><b style="color:red">B</b><img src=x onerror=alert(1)>'


def _esc(s):
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _copy_result(src, dst):
    import shutil

    shutil.copytree(src, dst)
    (dst / VIEW_FILE).unlink(missing_ok=True)
    return dst


def _view_cli_error(capsys, d):
    """``python -m planner view d``'s exit status and stderr (the CLI's main, in process)."""
    capsys.readouterr()
    code = main(["view", str(d), "--no-field"])
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def markup_dir(planned):
    """A result folder of the small plan whose scenario name, and result.json's planner and
    metric names, hold :data:`MARKUP` (result.json is the run's record, not digest-checked);
    evaluated, so its localization.json is this run's."""
    import dataclasses

    root, r = planned
    name = "room " + MARKUP
    r2 = dataclasses.replace(r, name=name, scenario={**r.scenario, "name": name})
    d = r2.save(root / "markup", plot=False)
    evaluate_result_dir(d)
    meta = json.loads((d / "result.json").read_text())
    meta.update(planner="rrt " + MARKUP, metric="trace " + MARKUP)
    (d / "result.json").write_text(json.dumps(meta))
    return d


def _markup_data(markup_dir):
    """The markup folder's ViewData with every landmark's surface label holding markup too."""
    import dataclasses

    data = view_data(markup_dir, field=False)
    labels = np.array(["wall " + MARKUP, "floor " + MARKUP], dtype=object)[np.arange(len(data.landmarks)) % 2]
    return dataclasses.replace(data, landmark_labels=labels)


def test_markup_in_user_strings_is_escaped(markup_dir):
    import html as html_mod

    data = _markup_data(markup_dir)
    assert data.name == "room " + MARKUP and data.summary["planner"] == "rrt " + MARKUP
    fig = build_figure(data)
    esc = _esc(MARKUP)
    title = fig.layout.title.text
    assert title.startswith(f"<b>room {esc}</b>: plan (rrt {esc}, length ")
    assert f"min trace {esc} " in title and "<a" not in title and "<img" not in title
    names = _names(fig)
    assert f"landmarks: wall {esc}" in names and f"landmarks: floor {esc}" in names
    assert f"path (trace {esc})" in names
    path = fig.data[names.index(f"path (trace {esc})")]
    assert path.marker.colorbar.title.text == f"path: trace {esc}"
    assert all(f"trace {esc} " in t for t in path.text)
    for step in fig.layout.sliders[0].steps:
        assert "<a" not in step.args[1]["title.text"] and "<a" not in step.label
    html = render_html(data)
    assert f"<title>room {html_mod.escape(MARKUP)}: 3D view</title>" in html
    # plotly writes "<" as \u003c in its JSON: no user "<" reaches the page, only escaped text
    for raw in (r"\u003ca href", r"\u003cb style", r"\u003cimg"):
        assert raw not in html, raw
    assert html.count(r'&lt;a href=\"http:\u002f\u002fx\"&gt;L&lt;\u002fa&gt;') >= 4  # and "/" as \u002f


DOM_PROBE = """<script>
window.addEventListener('load', function () { setTimeout(function () {
  var gd = document.querySelector('.js-plotly-plot'), out = {};
  var t = document.querySelector('.gtitle');
  out.title = t ? t.textContent : null;
  out.legend = Array.prototype.map.call(document.querySelectorAll('.legendtext'),
                                        function (e) { return e.textContent; });
  out.links = Array.prototype.filter.call(document.querySelectorAll('a'), function (a) {
    return (a.getAttribute('href') || a.getAttribute('xlink:href') || '').indexOf('http://x') >= 0; }).length;
  out.images = document.querySelectorAll('img').length;
  var pre = document.createElement('pre'); pre.id = 'view-probe'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
}, 2000); });
</script>"""


@pytest.mark.skipif(find_browser() is None, reason="no chromium on PATH (apt-get install chromium; .ci/run installs it)")
@pytest.mark.slow
def test_markup_not_injected_in_browser(markup_dir, tmp_path):
    """The live page's DOM (headless Chromium, --dump-dom): no link, no injected style, no image
    from the user's strings; the title and the legend show them as literal text."""
    import html as html_mod

    page = tmp_path / "markup.html"
    page.write_text(render_html(_markup_data(markup_dir)).replace("<head>", "<head>" + DOM_PROBE, 1))
    res = run_browser(page.resolve().as_uri(), "--dump-dom", window_size=(1200, 800), budget_ms=8000)
    dom = res.stdout
    m = re.search(r'<pre id="view-probe">(.*?)</pre>', dom, re.S)
    assert m, f"the page did not finish (exit {res.returncode}): {res.stderr[-500:]}"
    probe = json.loads(html_mod.unescape(m.group(1)))
    assert not re.search(r'<a\b[^>]*href="http://x"', dom), "a link from a user string is in the DOM"
    assert not re.search(r'<[a-zA-Z][^<>]*style="[^"]*(?:color|fill): ?red', dom), "a user string's style in the DOM"
    assert not re.search(r"<img\b", dom), "an image from a user string is in the DOM"
    assert probe["links"] == 0 and probe["images"] == 0
    assert probe["title"].startswith(f"room {MARKUP}: plan (rrt {MARKUP}, length "), probe["title"]
    assert f"landmarks: wall {MARKUP}" in probe["legend"] and f"path (trace {MARKUP})" in probe["legend"]
    assert f"<title>room {_esc(MARKUP)}: 3D view</title>" in dom  # a text node: quotes stay as they are


@pytest.mark.parametrize("name, edit", [
    ("path.csv", lambda text: text.replace("\n", "\n" + text.splitlines()[1].replace("1", "2", 1) + "\n", 1)),
    ("path.csv", lambda text: text[:-1] + "5\n"),
    ("scenario.yaml", lambda text: text.replace("landmarks:", "landmarks:  ", 1)),
    ("scenario.yaml", lambda text: text + "# edited\n"),
])  # fmt: skip
def test_edited_result_file_refused(result_dir, tmp_path, capsys, name, edit):
    d = _copy_result(result_dir, tmp_path / "edited")
    (d / name).write_text(edit((d / name).read_text()))
    with pytest.raises(ValueError, match=re.escape(f"{d / name} does not match result.json")):
        view_data(d, field=False)
    code, err = _view_cli_error(capsys, d)
    assert code == 1 and err.startswith("error: ") and err.count("\n") == 1 and str(d / name) in err


LOCALIZATION_CASES = {
    "not JSON": ("{not json", "not valid JSON (line 1, column 2)"),
    "not an object": ("[1, 2]", "not a localization.json written by `evaluate` (not an object)"),
    "per_pose a list": ('{"run_id": RUN, "per_pose": [1]}', "per_pose must be an object"),
    "positions a string": ('{"run_id": RUN, "per_pose": {"positions": "abc"}}', "per_pose.positions must be a list"),
    "positions not numbers": ('{"run_id": RUN, "per_pose": {"positions": [[0, "1", 2]], "position_error_m": [0.1]}}',
                              "per_pose.positions[0] must be [x, y, z] of finite numbers"),
    "a huge integer": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1%s, 2]], "position_error_m": [0.1]}}'
                       % ("0" * 400),
                       "per_pose.positions[0] must be [x, y, z] of finite numbers"),
    "a position of two": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1]], "position_error_m": [0.1]}}',
                          "per_pose.positions[0] must be [x, y, z] of finite numbers"),
    "errors missing": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1, 2]]}}',
                       "per_pose.position_error_m must be a list of 1 numbers"),
    "errors too few": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1, 2], [0, 1, 3]], "position_error_m": [0.1]}}',
                       "per_pose.position_error_m must be a list of 2 numbers"),
    "error a string": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1, 2]], "position_error_m": ["x"]}}',
                       "per_pose.position_error_m[0] must be a finite number or null"),
    "unknown status": ('{"run_id": RUN, "per_pose": {"positions": [[0, 1, 2]], "position_error_m": [null], '
                       '"status": ["<b>bad</b>"]}}', "per_pose.status[0] must be one of"),
    "not UTF-8": (b'{"run_id": "\xff"}', "not UTF-8 text (byte 12)"),
    "nested too deeply": ("[" * 100_000, "nested too deeply"),
}  # fmt: skip


@pytest.mark.parametrize("case", LOCALIZATION_CASES)
def test_malformed_localization_is_one_line(result_dir, tmp_path, capsys, case):
    text, message = LOCALIZATION_CASES[case]
    d = _copy_result(result_dir, tmp_path / "loc")
    run_id = json.loads((d / "result.json").read_text())["run_id"]
    loc = d / "localization.json"
    if isinstance(text, bytes):
        loc.write_bytes(text)
    else:
        loc.write_text(text.replace("RUN", json.dumps(run_id)))
    with pytest.raises(ValueError, match=re.escape(f"localization: {loc}: {message}")):
        view_data(d, field=False)
    code, err = _view_cli_error(capsys, d)
    assert code == 1 and err == f"error: {err[7:].splitlines()[0]}\n" and f"localization: {loc}: {message}" in err


@pytest.mark.slow
def test_localization_file_limits(result_dir, tmp_path, capsys):
    """A localization.json over the size limit, or a FIFO / device in its place, is refused by
    its size or kind before it is read (a subprocess under the hostile-input limits)."""
    from planner.limits import MAX_LOCALIZATION_FILE_BYTES
    from tests.helpers import run_bounded

    d = _copy_result(result_dir, tmp_path / "big")
    loc = d / "localization.json"
    with open(loc, "r+b") as fh:
        fh.truncate(MAX_LOCALIZATION_FILE_BYTES + 1)
    code, err = _view_cli_error(capsys, d)
    assert code == 1 and err == (f"error: localization: {loc} is {MAX_LOCALIZATION_FILE_BYTES + 1} bytes, "
                                 f"more than the limit {MAX_LOCALIZATION_FILE_BYTES}\n")  # fmt: skip
    fifo = _copy_result(result_dir, tmp_path / "fifo_src")
    (fifo / "localization.json").unlink()
    os.mkfifo(fifo / "localization.json")
    dev = _copy_result(result_dir, tmp_path / "dev")
    (dev / "localization.json").unlink()
    (dev / "localization.json").symlink_to("/dev/zero")
    code = (f"import sys; from planner.cli import main; "
            f"sys.exit(main(['view', {str(fifo)!r}, '--no-field']) + 10 * main(['view', {str(dev)!r}, '--no-field']))")
    res = run_bounded(code)
    assert res.returncode == 11, res.stderr[-2000:]
    lines = res.stderr.strip().splitlines()
    assert lines == [f"error: localization: {fifo / 'localization.json'} is a FIFO, not a regular file",
                     f"error: localization: {dev / 'localization.json'} is a character device, not a regular file"]


RESULT_JSON_CASES = {
    "not JSON": (lambda m: "{", "result.json is not valid JSON (line 1, column 2)"),
    "not an object": (lambda m: "[1]", "not a result.json written by the planner (not an object)"),
    "n_poses a string": (lambda m: json.dumps({**m, "n_poses": "x"}), "n_poses must be an integer >= 0"),
    "n_poses off": (lambda m: json.dumps({**m, "n_poses": m["n_poses"] + 1}), "truncated, or from another run"),
    "path_length a string": (lambda m: json.dumps({**m, "path_length": "abc"}),
                             "path_length must be a number or null, got str"),
    "information_min a list": (lambda m: json.dumps({**m, "information_min": [1]}),
                               "information_min must be a number or null, got list"),
    "path_length a huge integer": (lambda m: json.dumps({**m, "path_length": 10**400}),
                                   "path_length must be a number within the float range"),
    "planner a list": (lambda m: json.dumps({**m, "planner": ["<a>"]}), "planner must be a string or null, got list"),
    "metric a number": (lambda m: json.dumps({**m, "metric": 3}), "metric must be a string or null, got int"),
    "files not digests": (lambda m: json.dumps({**m, "files": [1]}), "files must map file names to SHA-256 digests"),
    "nested too deeply": (lambda m: "[" * 100_000, "result.json is nested too deeply"),
}  # fmt: skip


@pytest.mark.parametrize("case", RESULT_JSON_CASES)
def test_malformed_result_json_is_one_line(result_dir, tmp_path, capsys, case):
    edit, message = RESULT_JSON_CASES[case]
    d = _copy_result(result_dir, tmp_path / "res")
    (d / "result.json").write_text(edit(json.loads((d / "result.json").read_text())))
    with pytest.raises(ValueError, match=re.escape(message)):
        view_data(d, field=False)
    code, err = _view_cli_error(capsys, d)
    assert code == 1 and err.startswith("error: ") and err.count("\n") == 1 and message in err
    assert str(d) in err


def test_stale_localization_not_rendered(planned, result_dir, tmp_path, caplog):
    """An evaluation of another run (left beside a new run's result.json) is not drawn: the page
    shows the plan without localization errors and a warning names the file."""
    _, r = planned
    d = r.save(tmp_path / "rerun", plot=False)  # the same plan, saved again: a new run id
    loc = d / "localization.json"
    loc.write_bytes((result_dir / "localization.json").read_bytes())
    old = json.loads(loc.read_text())["run_id"]
    new = json.loads((d / "result.json").read_text())["run_id"]
    assert old != new
    with caplog.at_level("WARNING", logger="planner.presentation.view"):
        data = view_data(d, field=False)
    assert data.evaluated_positions is None and data.pose_error is None and data.pose_status is None
    assert [r.getMessage() for r in caplog.records if r.name == "planner.presentation.view"] == [
        f"{loc} ignored: it is of run {old}, not of this plan's run {new} (left from an earlier run); "
        f"rerun `python -m planner evaluate {d}`"]
    html = render_html(data)
    assert "localization error" not in html
    # the same file with this run's id is drawn
    loc.write_text(loc.read_text().replace(old, new))
    assert view_data(d, field=False).pose_error is not None


@pytest.mark.slow
def test_scenario_source_must_be_a_regular_file(tmp_path):
    """A FIFO or a device given as the scenario is refused by its kind, not opened (the old
    loader blocked on a FIFO); in a subprocess under the hostile-input limits."""
    from tests.helpers import run_bounded

    fifo = tmp_path / "s.yaml"
    os.mkfifo(fifo)
    dev = tmp_path / "z.yaml"
    dev.symlink_to("/dev/zero")
    code = (f"import sys; from planner.cli import main; "
            f"sys.exit(main(['view', {str(fifo)!r}]) + 10 * main(['view', {str(dev)!r}]))")
    res = run_bounded(code, timeout=30)
    assert res.returncode == 11, res.stderr[-2000:]
    assert res.stderr.strip().splitlines() == [f"error: source: {fifo} is a FIFO, not a regular file",
                                               f"error: source: {dev} is a character device, not a regular file"]


def test_default_out_path_of_a_hostile_name():
    """A scenario's name makes the default file name: no folder part, no markup characters."""
    from types import SimpleNamespace

    from planner.presentation.view import default_out_path

    sc = SimpleNamespace(name='../../etc/<b style="x">n</b>', scene="builtin")
    assert str(default_out_path(sc)) == "view_.._.._etc__b_style__x__n__b_.html"
    assert str(default_out_path(SimpleNamespace(name="room_2.v1", scene="builtin"))) == "view_room_2.v1.html"


@pytest.mark.slow
def test_module_cli_malformed_localization_one_line(result_dir, tmp_path):
    """``python -m planner view DIR`` in its own process: exit 1, one line on stderr naming the file."""
    import subprocess

    from tests.helpers import ROOT

    d = _copy_result(result_dir, tmp_path / "cli")
    loc = d / "localization.json"
    loc.write_text('{"run_id": ' + json.dumps(json.loads((d / "result.json").read_text())["run_id"])
                   + ', "per_pose": {"positions": [[0, 1, 2]], "status": ["ok"]}}')  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-m", "planner", "view", str(d), "--no-field"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr == f"error: localization: {loc}: per_pose.position_error_m must be a list of 1 numbers\n"
    assert not (d / VIEW_FILE).exists()


def test_a_users_file_is_never_overwritten(result_dir, tmp_path, capsys):
    """``view`` replaces a 3D view of ours (``DIR/view.html`` again) but never a user's file at
    its output path (one line, exit 1, the file untouched)."""
    from planner.cli import main

    own = tmp_path / "again.html"
    own.write_bytes((result_dir / VIEW_FILE).read_bytes())
    assert main(["view", str(result_dir), "--out", str(own), "--no-field"]) == 0
    notes = tmp_path / "notes.html"
    notes.write_text("<html><title>my notes</title></html>\n")
    capsys.readouterr()
    assert main(["view", str(result_dir), "--out", str(notes), "--no-field"]) == 1
    err = capsys.readouterr().err
    assert err == (f"error: out_path: {notes} exists and is not a 3D view written by the planner; it is never "
                   "overwritten: give another file\n")
    assert notes.read_text() == "<html><title>my notes</title></html>\n"
