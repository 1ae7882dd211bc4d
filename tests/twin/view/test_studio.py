"""The MuJoCo Studio web viewer fed by the twin: the panel's overlay, the served page,
and (marked ``browser``) the page in headless Chromium."""

import contextlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin
from kilotwin.twin.view.scene import Overlay, Trails
from kilotwin.twin.view.sources import Frame, LiveSource, RecordedSource
from kilotwin.twin.view.studio import (
    START_AFTER_FRAMES,
    Control,
    Playback,
    TwinFrame,
    TwinPanel,
    next_speedup,
    serve,
)


def _frame(xy, trails=None):
    return Frame(12.5, xy, np.zeros(len(xy)), np.ones((len(xy), 4)), "left", "running", trails)


def _snap(frame, playing=True, speedup=10.0):
    return TwinFrame(frame, 0.0, 600.0, False, playing, speedup, (), "t")


def _panel(sc):
    panel = TwinPanel(Overlay.of(sc), 0.016, 0.5)
    sent = []
    panel.viewer = SimpleNamespace(
        extra_geoms=[], camera=mujoco.MjvCamera(), model=object(), send_to_sim=sent.append
    )
    return panel, sent


def test_panel_turns_a_frame_into_overlay_geoms_and_follows_with_the_tracking_camera():
    sc = builtin("straight", 2, 2)
    panel, _ = _panel(sc)
    xy = np.array([[0.4, 1.0], [0.45, 1.0], [0.4, 1.05], [0.45, 1.05]])
    panel.on_frame(_snap(_frame(xy)))
    assert len(panel.viewer.extra_geoms) == 4 + 1  # discs and the finish line
    cam = panel.viewer.camera
    np.testing.assert_allclose(cam.lookat[:2], xy.mean(axis=0))
    assert cam.distance == 0.5 and cam.elevation == -75.0
    assert cam.type == mujoco.mjtCamera.mjCAMERA_TRACKING and cam.trackbodyid == 0
    cam.distance = 0.9  # the user zooms: the next frame keeps it
    com = np.array([[0.42, 1.02], [0.5, 1.1]])
    paths = np.stack([xy, xy + 0.1], axis=1)  # (4 modules, 2 points, 2)
    panel.on_frame(_snap(_frame(xy + 0.1, Trails(com, paths))))
    assert cam.distance == 0.9
    assert len(panel.viewer.extra_geoms) == 4 + 1 + 4 * 1 + 1  # + 1 segment per trail
    panel.set_follow(False)
    assert cam.type == mujoco.mjtCamera.mjCAMERA_FREE


def test_the_tracked_world_body_is_the_robots_com_late_in_a_circle():
    """Follow tracks body 0, whose subtree CoM the display model computes: the robot's."""
    source = LiveSource(builtin("circle", 2, 2).replace(duration_s=200.0))
    source.advance(150.0)  # late in the circle, far from the start
    world = source.trial.world
    assert np.hypot(*(world.com_xy_m() - source.trails().com_m[0])) > 0.2
    np.testing.assert_allclose(source.data.subtree_com[0, :2], world.com_xy_m(), atol=0.005)


def test_a_live_trial_waits_paused_until_a_browser_connects_then_plays():
    source = LiveSource(builtin("straight", 2, 2).replace(duration_s=10.0, controller="open-loop"))
    playback = Playback(speedup=20.0)
    for _ in range(3):
        playback.apply(source, 0.1)
    assert source.time_s == 0.0 and not playback.playing
    playback.on_control(Control(connected=True))
    playback.apply(source, 0.1)
    assert source.time_s == pytest.approx(2.0)  # 0.1 s of wall clock at x20


def test_step_pause_speed_and_restart_from_the_page():
    sc = builtin("straight", 2, 2).replace(duration_s=10.0)
    source, playback = LiveSource(sc), Playback(speedup=10.0)
    playback.on_control(Control(connected=True))
    playback.apply(source, 0.05)
    t = source.time_s
    assert t == pytest.approx(0.5)
    playback.on_control(Control(step=True))  # one co-simulation step, and paused
    playback.apply(source, 0.05)
    assert source.time_s == pytest.approx(t + sc.cosim_step_s) and not playback.playing
    playback.apply(source, 0.05)
    assert source.time_s == pytest.approx(t + sc.cosim_step_s)
    playback.on_control(Control(playing=True, speedup=next_speedup(10.0, True)))
    playback.apply(source, 0.05)
    assert playback.speedup == 20.0 and source.time_s == pytest.approx(t + sc.cosim_step_s + 1.0)
    xy = source.frame().xy_m
    playback.on_control(Control(restart=True, playing=False))
    playback.apply(source, 0.05)
    assert source.time_s == 0.0 and source.status == "running"
    assert len(source.trails().com_m) == 1  # the trail starts again
    source.advance(t + sc.cosim_step_s + 1.0)  # the same trial again, to the bit
    np.testing.assert_array_equal(source.frame().xy_m, xy)


def test_speed_steps_are_bounded():
    assert next_speedup(10.0, False) == 5.0 and next_speedup(7.0, True) == 10.0
    assert next_speedup(500.0, True) == 500.0 and next_speedup(0.1, False) == 0.1


def test_keys_as_in_mujocos_viewer_and_the_first_gui_starts_the_trial():
    panel, sent = _panel(builtin("straight", 2, 2))
    assert panel.controls_from_keys(lambda k: True) == []  # nothing shown yet
    panel.latest = _snap(_frame(np.zeros((4, 2))), playing=True, speedup=10.0)
    assert panel.controls_from_keys(lambda k: k == "Space") == [Control(playing=False)]
    assert panel.controls_from_keys(lambda k: k == "RightArrow") == [Control(step=True)]
    assert panel.controls_from_keys(lambda k: k == "Backspace") == [Control(restart=True)]
    assert panel.controls_from_keys(lambda k: k == "Minus") == [Control(speedup=5.0)]
    assert panel.controls_from_keys(lambda k: k == "Equal") == [Control(speedup=20.0)]
    for _ in range(START_AFTER_FRAMES - 1):
        panel.first_gui()
    assert sent == []  # the browser has not drawn yet
    panel.first_gui()
    panel.first_gui()
    assert sent == [Control(connected=True)]  # once


def test_seek_events_move_the_replay_clock(tmp_path):
    run(builtin("circle", 2, 2).replace(duration_s=6.0), tmp_path / "run")
    source, playback = RecordedSource(tmp_path / "run"), Playback(speedup=1.0)
    playback.on_control(Control(connected=True))
    playback.on_control(Control(t_s=4.0, playing=False))
    playback.apply(source, 0.1)
    assert source.time_s == 4.0 and playback.playing is False
    k = int(np.searchsorted(source.t_s, 4.0, "right"))
    playback.on_control(Control(step=True))
    playback.apply(source, 0.1)
    assert source.time_s == source.t_s[k]  # the next recorded sample
    assert source.frame().trails.com_m.shape == (k + 2, 2)
    playback.on_control(Control(restart=True))
    playback.apply(source, 0.1)
    assert source.time_s == source.start_s


def _serving(source, playback):
    urls, stop = [], threading.Event()
    thread = threading.Thread(
        target=serve,
        args=(source,),
        kwargs=dict(on_ready=urls.append, stop=stop, playback=playback),
    )
    thread.start()
    for _ in range(600):
        if urls or not thread.is_alive():
            break
        time.sleep(0.1)
    return urls, stop, thread


def test_serve_answers_with_studios_page_and_the_model_and_waits_for_a_browser():
    source = LiveSource(builtin("straight", 2, 2).replace(duration_s=5.0, controller="open-loop"))
    playback = Playback(speedup=50.0)
    urls, stop, thread = _serving(source, playback)
    try:
        assert urls and re.fullmatch(r"http://localhost:\d+/", urls[0])
        page = urllib.request.urlopen(urls[0], timeout=30).read().decode()
        assert "web_client.js" in page
        model = urllib.request.urlopen(urls[0] + "model", timeout=30).read()
        assert len(model) > 1000  # the display model's MJB bundle
        time.sleep(1.0)
        assert source.time_s == 0.0  # served, no browser: paused at the start
        playback.on_control(Control(connected=True))  # as TwinPanel.first_gui sends it
        for _ in range(600):  # the live trial runs to its end while served
            if source.finished:
                break
            time.sleep(0.1)
        assert source.finished and source.time_s == pytest.approx(5.0)
    finally:
        stop.set()
        thread.join(timeout=60)
    assert not thread.is_alive()


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _a_scene(image: np.ndarray) -> bool:
    """More than 50 colours: a rendered scene, not a blank or loading page."""
    return len(np.unique(image.reshape(-1, 3), axis=0)) > 50


def _changed(a: np.ndarray, b: np.ndarray, pixels: int = 100) -> bool:
    """More than ``pixels`` pixels differ."""
    return int((np.abs(a - b).max(axis=2) > 0).sum()) > pixels


# Screenshots the docs show (docs/view.md), written by the browser tests when
# KILOTWIN_DOC_IMAGES=1 (`KILOTWIN_DOC_IMAGES=1 python3 -m pytest -m browser`).
DOC_IMAGES = Path(__file__).parents[3] / "docs" / "img"


def _doc_image(path: Path, name: str) -> None:
    if os.environ.get("KILOTWIN_DOC_IMAGES") == "1":
        shutil.copyfile(path, DOC_IMAGES / name)


@contextlib.contextmanager
def _view_page(tmp_path, *view_args):
    """`kilotwin view ARGS` in a subprocess, its printed URL open in headless Chromium.

    Yields (page, shoot, printed): ``shoot(name=None)`` takes a screenshot as an (h, w, 3)
    int array (kept as ``name`` in docs/img, see :func:`_doc_image`); ``printed`` is the
    list of lines the command printed so far, each with the monotonic time it came.
    """
    from PIL import Image
    from playwright.sync_api import sync_playwright

    browser_path = _chromium()
    if browser_path is None:
        pytest.fail("no chromium on PATH (.ci/run installs Debian's chromium)")
    cmd = [sys.executable, "-m", "kilotwin", "view", *view_args]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    printed: list[tuple[float, str]] = []
    try:
        url = None
        for line in proc.stdout:
            printed.append((time.monotonic(), line))
            found = re.search(r"kilotwin view: open (http://\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url is not None, "kilotwin view printed no URL"

        def drain() -> None:  # keep the pipe drained, and the lines
            for line in proc.stdout:
                printed.append((time.monotonic(), line))

        threading.Thread(target=drain, daemon=True).start()
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=browser_path,
                args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
            )
            page = browser.new_page(viewport={"width": 800, "height": 600})
            printed.append((time.monotonic(), "(test) page opened"))
            page.goto(url)
            page.wait_for_selector("canvas", timeout=120_000)
            count = iter(range(10_000))

            def shoot(name: str | None = None) -> np.ndarray:
                path = tmp_path / f"shot{next(count)}.png"
                page.screenshot(path=str(path))
                if name is not None:
                    _doc_image(path, name)
                return np.asarray(Image.open(path).convert("RGB")).astype(int)

            yield page, shoot, printed
            browser.close()
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def _until_drawn(shoot, changing: bool) -> list[np.ndarray]:
    """Screenshots every 3 s until the page shows a scene (and, if ``changing``, two in a
    row differ), for at most 240 s; the canvas holds everything, there is no DOM to ask."""
    shots = [shoot()]
    for _ in range(80):
        time.sleep(3.0)
        shots.append(shoot())
        if _a_scene(shots[-2]) and (not changing or _changed(shots[-2], shots[-1])):
            break
    return shots


def _press(page, key: str) -> None:
    """A key pressed with the pointer over the scene (where Studio takes the keyboard)."""
    page.mouse.move(600, 300)
    time.sleep(0.3)
    page.keyboard.press(key)


def _until(shoot, holds, tries: int = 15) -> bool:
    """Whether two screenshots 2 s apart satisfy ``holds(a, b)`` within ``tries`` pairs."""
    a = shoot()
    for _ in range(tries):
        time.sleep(2.0)
        b = shoot()
        if holds(a, b):
            return True
        a = b
    return False


def _scene_changes(a, b) -> int:
    """Pixels of the scene (right of the panel, above the bar) that change by > 60 of 255."""
    return int((np.abs(a[:490, 350:] - b[:490, 350:]).max(axis=2) > 60).sum())


@pytest.mark.browser
def test_kilotwin_view_waits_for_the_page_then_plays_and_space_pauses(tmp_path):
    """`kilotwin view` on a 2 x 2 circle, opened in Debian's Chromium by Playwright: the
    trial starts at t = 0 once the page is open, moves, and Space pauses and plays it."""
    args = ["circle", "--size", "2x2", "--speedup", "10"]  # 2199 s: a long time playing
    with _view_page(tmp_path, *args) as (page, shoot, printed):
        shots = _until_drawn(shoot, changing=True)
        assert _a_scene(shots[-2]), "the page shows no scene"
        assert _changed(shots[-2], shots[-1]), "the page did not change between screenshots"
        time.sleep(3.0)  # trails grow
        shoot("view_live.png")
        # Keys reach the page's UI with its frames: seconds late in software WebGL here
        _press(page, "Space")
        paused = _until(shoot, lambda a, b: _scene_changes(a, b) < 200)
        shoot("view_paused.png")
        _press(page, "Space")
        playing = _until(shoot, lambda a, b: _scene_changes(a, b) > 2000)
    lines = [line for _, line in printed]
    opened = next(t for t, line in printed if line.startswith("(test) page opened"))
    started = [t for t, line in printed if "playing from t = 0 s" in line]
    assert started and started[0] > opened, lines  # paused at t = 0 until the page is open
    assert paused, "Space did not pause the trial"
    assert playing, "Space did not play the trial again"


@pytest.mark.browser
def test_the_replay_slider_moves_a_recorded_trial(tmp_path):
    """A record replayed almost frozen (0.001 s per s) changes when the slider is clicked."""
    run(builtin("circle", 2, 2).replace(duration_s=40.0), tmp_path / "run")
    with _view_page(tmp_path, str(tmp_path / "run"), "--speedup", "0.001") as (page, shoot, _):
        shots = _until_drawn(shoot, changing=False)
        time.sleep(6.0)  # the panel is drawn once the controlling UI is up
        still = [shoot(), None]
        time.sleep(2.0)
        still[1] = shoot()
        # the right end of the slider along the bottom (800 x 600 page, Studio 4.1's font)
        page.mouse.move(785, 548)
        time.sleep(1.0)  # the pointer reaches the page's UI first, then the press
        page.mouse.down()
        time.sleep(1.0)
        page.mouse.up()
        moved = still[1]
        for _ in range(15):  # the click reaches the UI with its (slow) frames
            time.sleep(2.0)
            moved = shoot()
            if _scene_changes(still[1], moved) > 2000:
                break
        shoot("view_replay.png")

    assert _a_scene(shots[-1])
    frozen, jumped = _scene_changes(*still), _scene_changes(still[1], moved)
    assert frozen < 2000, "the replay is not frozen"
    assert jumped > 2000 and jumped > 10 * frozen, "the slider did not move the replay"
