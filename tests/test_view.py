"""coforce view: the scene of a run on a viser server, seen in a real headless browser.

For one short run of each kind (the ``short_runs`` fixture), the viewer serves on a free port of
127.0.0.1, Debian's chromium opens it (driven through the DevTools protocol on loopback), and
the test checks from the page that the robots and the surface are drawn: the screenshot changes
when they are hidden. A screenshot is kept as ``test-artifacts/view-<kind>.png`` (or in
``$COFORCE_TEST_ARTIFACTS``). Each case is bounded in time; the server is stopped and chromium
killed by its pid."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser")

from coforce.results.scene import Poses, Scene, SceneForce, ScenePath, SceneRobot  # noqa: E402
from coforce.view import force_scale, frame_indices, open_view, save_html  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ART = Path(
    os.environ.get("COFORCE_TEST_ARTIFACTS", Path(__file__).resolve().parents[1] / "test-artifacts")
)
KINDS = {
    "liu-arimoto-explicit": "liu-arimoto",
    "cooperation-puma-explicit": "cooperation",
    "rigid-grasp-trapezoid": "rigid-grasp",
    "dual-puma-box-move": "arm-grasp",
}


# --------------------------------------------------------------------- the parts, no browser
def test_frames_at_most_50_per_second_first_and_last_kept():
    t = np.arange(0, 2.0005, 0.001)
    f = frame_indices(t, 50.0)
    assert f[0] == 0 and f[-1] == len(t) - 1
    gaps = np.diff(t[f])
    assert gaps.min() >= 0.02 - 1e-9
    assert len(f) <= 2.0 * 50 + 1
    assert gaps.max() < 0.03  # not thinner than needed
    slow = np.arange(0, 1.0, 0.1)  # sparser than 50 Hz: every sample is a frame
    assert list(frame_indices(slow)) == list(range(len(slow)))


@pytest.mark.parametrize("fmax", [0.7, 12.0, 350.0])
def test_force_scale_is_round_and_draws_the_largest_force_visible(fmax):
    F = SceneForce("f", "true", np.zeros((3, 3)), np.array([[0, 0, fmax], [0, 0, 0], [np.nan] * 3]))
    s = force_scale([F])
    mant = s / 10 ** np.floor(np.log10(s))
    assert round(mant, 9) in (1.0, 2.0, 5.0)
    assert 0.1 <= s * fmax <= 0.3


def _point_scene(K: int = 200) -> Scene:
    t = np.linspace(0.0, 1.0, K)
    p = np.stack([0.2 * t, np.zeros(K), np.zeros(K)], 1)
    robot = SceneRobot(
        "robot1", ("x", "y"), p[:, :2], np.eye(4), Poses(p, np.tile([1.0, 0, 0, 0], (K, 1)))
    )
    force = SceneForce("push", "measured", p, np.tile([0.0, 5.0, 0.0], (K, 1)), 0)
    return Scene(
        "points", t, robots=[robot], forces=[force], paths=[ScenePath("desired", p)], planar=True
    )


def test_view_moves_the_nodes_with_the_frames():
    from coforce.models.robot import Robot

    sc = _point_scene()
    puma = Robot.from_builtin("puma560")
    K = len(sc.t)
    q = np.zeros((K, 6))
    q[:, 0] = np.linspace(0.0, 1.0, K)
    base = np.eye(4)
    base[:3, 3] = (1.0, 0.0, 0.0)
    data = puma.new_data()
    tool = [base[:3, :3] @ puma.ee_position(data, qk) + base[:3, 3] for qk in q]
    sc.robots.append(
        SceneRobot(
            "robot2",
            ("j",) * 6,
            q,
            base,
            Poses(np.array(tool), np.tile([1.0, 0, 0, 0], (K, 1))),
            robot=puma,
        )
    )
    v = open_view(sc, port=0, autoplay=False)
    try:
        view = v.view
        assert v.url.startswith("http://127.0.0.1:") and v.port > 0
        groups = view.groups()
        assert {"robot1", "robot2", "forces", "paths"} <= set(groups)
        assert any("/visual/" in n for n in groups["robot2"])  # the PUMA's URDF visuals
        assert view.notes == []
        handles = v.server.scene._handle_from_node_name
        last = [n for n in groups["robot2"] if "/visual/" in n][-1]
        tool = handles["/robot2/tool"]
        view.show(0)
        p0, g0 = np.array(tool.position), np.array(handles[last].position)
        view.show(len(view.frames) - 1)
        p1, g1 = np.array(tool.position), np.array(handles[last].position)
        np.testing.assert_allclose(p1, sc.robots[1].tool.p[-1], atol=1e-6)
        assert np.linalg.norm(p1 - p0) > 0.05 and np.linalg.norm(g1 - g0) > 0.05
        # the force arrow starts at the point and is scale × F long
        arrows = np.asarray(handles["/forces/measured"].points)
        np.testing.assert_allclose(arrows[0, 0], sc.robots[0].tool.p[-1], atol=1e-6)
        np.testing.assert_allclose(
            np.linalg.norm(arrows[0, 1] - arrows[0, 0]), 5.0 * view.scale_m_per_n, rtol=1e-5
        )
        assert view.frame_at(0.5) == int(np.searchsorted(view.times, 0.5, "right") - 1)
    finally:
        v.close()


def test_save_html_is_one_file_with_the_recording(tmp_path):
    out = save_html(_point_scene(), tmp_path / "sub" / "view.html")
    text = out.read_text()
    assert out.stat().st_size > 100_000
    m = re.search(r'window.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', text)
    assert m and len(base64.b64decode(m.group(1))) > 1000
    assert not list(out.parent.glob("*.tmp"))


# --------------------------------------------------------------------- in the browser
class _Page:
    """Headless chromium on one URL, driven by the DevTools protocol (loopback only)."""

    def __init__(self, url: str, size=(900, 600)):
        from websockets.sync.client import connect

        self.tmp = tempfile.TemporaryDirectory(ignore_cleanup_errors=True)
        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                "--headless=new",
                "--no-sandbox",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={self.tmp.name}",
                f"--window-size={size[0]},{size[1]}",
                url,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # its own process group: its helpers are stopped with it
        )
        try:
            port, deadline = None, time.monotonic() + 20
            while port is None and time.monotonic() < deadline:
                m = re.search(
                    r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", self.proc.stderr.readline()
                )
                port = int(m.group(1)) if m else None
            assert port, "chromium did not start its DevTools endpoint"
            pages = []
            while not pages and time.monotonic() < deadline:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=5) as r:
                    pages = [t for t in json.load(r) if t["type"] == "page"]
            self.ws = connect(
                pages[0]["webSocketDebuggerUrl"], max_size=64 * 2**20, open_timeout=10
            )
            self.n, self.timeout = 0, 25.0  # software WebGL on a busy machine is slow
        except BaseException:
            self.close()
            raise

    def call(self, method: str, **params):
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=self.timeout))
            if msg.get("id") == self.n:
                assert "error" not in msg, msg
                return msg["result"]

    def eval(self, expr: str):
        return self.call("Runtime.evaluate", expression=expr, returnByValue=True)["result"].get(
            "value"
        )

    def shot(self) -> tuple[bytes, np.ndarray]:
        from PIL import Image

        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return png, np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)

    def close(self) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        with contextlib.suppress(ProcessLookupError):  # the group of the chromium we started
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        self.proc.stderr.close()
        self.tmp.cleanup()


def _settled(page: _Page, box, deadline: float, before=None) -> np.ndarray:
    """A screenshot of the 3-D view (box: rows, cols) once two in a row agree (and differ from
    ``before`` when given)."""
    prev = None
    while time.monotonic() < deadline:
        time.sleep(0.4)
        img = page.shot()[1][box]
        if prev is not None and np.array_equal(img, prev) and img.std() > 5:
            if before is None or not np.array_equal(img, before):
                return img
        prev = img
    raise AssertionError("the 3-D view did not settle in time")


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (Debian: apt-get install chromium)")
@pytest.mark.parametrize("scenario", list(KINDS))
def test_view_in_a_browser(short_runs, scenario):
    pytest.importorskip("PIL")
    pytest.importorskip("websockets")
    from coforce.kinds.scene import load_scene

    start = time.monotonic()
    deadline = start + 30.0  # the bound of one case
    scene = load_scene(short_runs[scenario])
    v = open_view(scene, port=0, autoplay=False)
    page = None
    try:
        assert v.host == "127.0.0.1"
        page = _Page(v.url)
        while not v.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert v.server.get_clients(), "the page did not connect to the viewer"
        size = page.eval(
            "JSON.stringify([...document.querySelectorAll('canvas')].map(c => [c.width, c.height]))"
        )
        assert any(w > 200 and h > 200 for w, h in json.loads(size)), size
        rows, cols = slice(150, 560), slice(0, 560)  # the 3-D view, left of the control panel
        box = (rows, cols)
        full = _settled(page, box, deadline)
        ART.mkdir(parents=True, exist_ok=True)
        (ART / f"view-{KINDS[scenario]}.png").write_bytes(page.shot()[0])
        groups = v.view.groups()
        robots = [r.name for r in scene.robots]
        assert robots and all(r in groups for r in robots)
        hidden = ["surfaces"] if scene.surfaces else []
        for g in robots + hidden:
            v.view.set_visible(g, False)
        bare = _settled(page, box, deadline, before=full)
        changed = np.abs(full - bare).sum(axis=2) > 30
        assert changed.sum() > 200, "hiding the robots changed next to nothing on the page"
        if scene.surfaces:  # the surface alone is drawn too
            for g in robots:
                v.view.set_visible(g, True)
            no_surface = _settled(page, box, deadline, before=bare)
            assert (np.abs(full - no_surface).sum(axis=2) > 30).sum() > 200
    finally:
        if page is not None:
            page.close()
        v.close()


# --------------------------------------------------------------------- the command
def _coforce(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    return subprocess.Popen(
        [sys.executable, "-c", "from coforce.cli import entry; entry()", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        **kw,
    )


def test_view_command_serves_until_ctrl_c(short_runs):
    proc = _coforce("view", str(short_runs["rigid-grasp-trapezoid"]), "--port", "0")
    try:
        line = proc.stdout.readline()
        m = re.fullmatch(r"coforce view: (http://127\.0\.0\.1:(\d+)) \(Ctrl-C to stop\)\n", line)
        assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
        with urllib.request.urlopen(m.group(1), timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130 and "coforce view: stopped" in err
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


def test_view_command_save_and_bad_input(short_runs, tmp_path):
    out = tmp_path / "view.html"
    p = _coforce("view", str(short_runs["liu-arimoto-explicit"]), "--save", str(out))
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    assert stdout.strip() == f"coforce view: wrote {out} (open it in a browser)"
    assert "__VISER_EMBED_DATA__" in out.read_text()
    for args, needle in (
        ([str(tmp_path / "nope")], "no such folder"),
        ([str(tmp_path)], "not a run folder"),
        ([str(tmp_path), "--port", "70000"], "--port must be 0..65535"),
    ):
        p = _coforce("view", *args)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_report_links_a_3d_playback(short_runs, tmp_path, capsys):
    """`coforce report` writes the 3-D playback of the runs it animates (figures/view.html, one
    self-contained file) and links it; a run without one says how to open the viewer."""
    import shutil

    from coforce.cli import main

    out = tmp_path / "out"
    for name in ("liu-arimoto-explicit", "rigid-grasp-trapezoid"):
        shutil.copytree(short_runs[name], out / name)
    from coforce.cli import _save_views

    _save_views(out, "default")  # what report and reproduce do before the report (no GIFs here)
    assert main(["report", str(out), "--animate", "none"]) == 0
    capsys.readouterr()
    view = out / "liu-arimoto-explicit" / "figures" / "view.html"
    assert view.is_file() and view.stat().st_size > 100_000
    assert "<html" in view.read_text(encoding="utf-8")[:2000].lower()
    report = (out / "report.html").read_text(encoding="utf-8")
    assert 'href="liu-arimoto-explicit/figures/view.html">3-D playback</a>' in report
    assert f"coforce view {out / 'rigid-grasp-trapezoid'}" in report
    assert not (out / "rigid-grasp-trapezoid" / "figures" / "view.html").exists()
