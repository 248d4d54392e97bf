"""3D replays of robot runs: Meshcat live (localhost) and a self-contained ``replay.html``.

Every robot experiment records its SceneGraph (illustration role: robot, human, floor) with a
``MeshcatVisualizer`` and saves the animation with ``Meshcat.StaticHtml()``: one HTML file
with the viewer's JavaScript and all geometry inlined, which opens in any browser without a
server or network. Live viewing (``meshcat_live``) serves the same scene on
``http://localhost:7000`` (the next free port) while the simulation runs.

Typical use::

    replay = add_replay_recorder(builder, scene_graph)        # before builder.Build()
    ...simulate...
    save_replay(replay, results.path("replay.html"))

:func:`verify_replay_html` opens a saved file in headless Chromium and reports JavaScript
errors and what the page's scene contains (used by the tests; CI installs Debian
``chromium``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from dnnism_drake.errors import ConfigError, check_positive


def start_meshcat(*, port: int | None = None, show_stats: bool = False):
    """Starts a Meshcat server bound to localhost only; returns the ``Meshcat`` object.

    Args:
        port: TCP port (None: the first free one from 7000).
        show_stats: show the realtime-rate plot in the browser.
    """
    from pydrake.geometry import Meshcat, MeshcatParams

    return Meshcat(MeshcatParams(host="localhost", port=port, show_stats_plot=bool(show_stats)))


@dataclasses.dataclass
class ReplayHandles:
    """What :func:`add_replay_recorder` added.

    Attributes:
        meshcat: the ``Meshcat`` server (localhost).
        visualizer: the ``MeshcatVisualizer`` system (publishes every ``publish_period``).
        live: True if frames are also sent to connected browsers while recording.
    """

    meshcat: object
    visualizer: object
    live: bool = False

    @property
    def url(self) -> str:
        return self.meshcat.web_url()


def add_replay_recorder(builder, scene_graph, *, meshcat=None, publish_period: float = 1.0 / 32.0,
                        live: bool = False, camera_position=(2.2, 1.6, 1.5), camera_target=(0.0, -0.3, 0.5),
                        name: str = "replay") -> ReplayHandles:
    """Adds a ``MeshcatVisualizer`` that records the scene for :func:`save_replay`.

    Args:
        builder: the ``DiagramBuilder`` holding ``scene_graph``.
        scene_graph: the SceneGraph to draw (illustration role).
        meshcat: an existing ``Meshcat``; None starts one on localhost (:func:`start_meshcat`).
        publish_period: animation frame period in s (1/32 s keeps a 2 s run to 65 frames; each
            frame is a publish event in the simulation).
        live: also update connected browsers while simulating (otherwise poses are only
            recorded; faster).
        camera_position, camera_target: initial viewpoint of the replay (world, m).
        name: system name of the visualizer.
    """
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

    period = check_positive("add_replay_recorder", "publish_period", publish_period)
    if meshcat is None:
        meshcat = start_meshcat()
    params = MeshcatVisualizerParams(publish_period=period)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    visualizer.set_name(name)
    meshcat.SetCameraPose(list(map(float, camera_position)), list(map(float, camera_target)))
    visualizer.StartRecording(set_transforms_while_recording=bool(live))
    return ReplayHandles(meshcat=meshcat, visualizer=visualizer, live=bool(live))


def save_replay(handles: ReplayHandles, path: str | Path) -> Path:
    """Stops the recording, publishes it and writes the self-contained HTML to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handles.visualizer.StopRecording()
    handles.visualizer.PublishRecording()
    path.write_text(handles.meshcat.StaticHtml(), encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- headless check

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")

#: Flags for a quiet, offline, sandbox-free headless run (containers run as root).
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
    "--disable-default-apps", "--mute-audio", "--window-size=400,300",
    # WebGL on the CPU (SwiftShader); without it Chromium >= 137 refuses software WebGL for
    # a page and three.js fails to create its renderer. The page is our own file.
    "--enable-unsafe-swiftshader",
)

_HEAD_PROBE = """<script>
window.__replay_errors = [];
window.addEventListener('error', function (e) {
  window.__replay_errors.push('error: ' + e.message + ' @' + (e.filename || '') + ':' + (e.lineno || ''));
});
window.addEventListener('unhandledrejection', function (e) {
  window.__replay_errors.push('unhandled rejection: ' + (e.reason && e.reason.message ? e.reason.message : e.reason));
});
(function () {
  var orig = console.error;
  console.error = function () {
    window.__replay_errors.push('console.error: ' + Array.prototype.map.call(arguments, String).join(' '));
    return orig.apply(console, arguments);
  };
})();
</script>"""

_TAIL_PROBE = """<script>
setTimeout(function () {
  var r = {errors: window.__replay_errors, viewer: typeof viewer !== 'undefined', meshes: 0,
           webgl: false, tracks: 0, duration: 0, paths: []};
  try {
    viewer.scene.traverse(function (o) { if (o.isMesh) { r.meshes += 1; } });
    r.webgl = !!(viewer.renderer && viewer.renderer.getContext());
    if (viewer.animator) { r.tracks = viewer.animator.actions.length; r.duration = viewer.animator.duration; }
    var vis = viewer.scene.getObjectByName('visualizer');
    if (vis) { vis.children.forEach(function (c) { r.paths.push(c.name); }); }
  } catch (e) { r.errors.push('probe: ' + e); }
  var pre = document.createElement('pre');
  pre.id = 'replay-probe';
  pre.textContent = JSON.stringify(r);
  document.body.appendChild(pre);
}, %(delay_ms)d);
</script>"""


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on PATH (or ``$CHROMIUM``), else None."""
    env = os.environ.get("CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in CHROMIUM_NAMES:
        exe = shutil.which(name)
        if exe:
            return exe
    return None


def verify_replay_html(path: str | Path, *, chromium: str | None = None, timeout: float = 120.0,
                       settle_ms: int = 500) -> dict:
    """Loads a replay HTML file in headless Chromium and reports what happened.

    A copy of the page gets two probes: one at the top of ``<head>`` that records uncaught
    errors, unhandled promise rejections and ``console.error`` calls, and one at the end of
    ``<body>`` that, ``settle_ms`` (virtual time) after loading, writes a JSON summary into the
    DOM; ``chromium --dump-dom`` returns it. The original file is not modified.

    Returns:
        ``{"errors": [...], "viewer": bool, "meshes": int, "webgl": bool, "tracks": int,
        "duration": float, "paths": [...]}``: JS errors, whether the Meshcat viewer exists, the
        number of meshes in its scene, whether WebGL is up, the number of animation tracks and
        the animation length (s), and the names under ``/drake/visualizer``.

    Raises:
        ConfigError: no Chromium found, or the file does not exist.
        RuntimeError: Chromium failed or produced no probe output.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"verify_replay_html: {str(path)!r} does not exist")
    exe = chromium or find_chromium()
    if exe is None:
        raise ConfigError("verify_replay_html: no Chromium found (Debian: apt-get install chromium)")
    html = path.read_text(encoding="utf-8")
    if "<head>" not in html or "</body>" not in html:
        raise RuntimeError(f"{path}: not an HTML page with <head> and </body>")
    html = html.replace("<head>", "<head>" + _HEAD_PROBE, 1)
    i = html.rfind("</body>")
    html = html[:i] + _TAIL_PROBE % {"delay_ms": int(settle_ms)} + html[i:]
    with tempfile.TemporaryDirectory(prefix="replay-check-") as tmp:
        page = Path(tmp) / "page.html"
        page.write_text(html, encoding="utf-8")
        profile = Path(tmp) / "profile"
        profile.mkdir()
        cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
               f"--virtual-time-budget={int(settle_ms) + 1000}", "--dump-dom", page.as_uri()]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"verify_replay_html: chromium did not finish within {timeout} s") from None
    m = re.search(r'<pre id="replay-probe">(.*?)</pre>', proc.stdout, re.S)
    if m is None:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(f"verify_replay_html: no probe output (chromium exit {proc.returncode}); "
                           f"stderr tail:\n{tail}")
    import html as html_lib

    return json.loads(html_lib.unescape(m.group(1)))


def main(argv=None) -> int:
    """``python -m dnnism_drake.analysis.replay FILE.html``: prints the headless check."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m dnnism_drake.analysis.replay replay.html", file=sys.stderr)
        return 2
    report = verify_replay_html(argv[0])
    print(json.dumps(report, indent=2))
    return 0 if not report["errors"] and report["meshes"] > 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
