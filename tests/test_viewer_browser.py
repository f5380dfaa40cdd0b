"""The viewer in a real browser: a real server and headless Debian Chromium through playwright.

One session on purpose (one server, one browser): each SwiftShader frame is expensive on 2 cores.
"""
import os
import shutil
import tempfile
import time

import numpy as np
import pytest

pytest.importorskip("viser")
sync_api = pytest.importorskip("playwright.sync_api")

from robofish.assembly import load_layout  # noqa: E402
from robofish.web_viewer.app import ViewerApp  # noqa: E402
from robofish.web_viewer.measure import fish_pixels  # noqa: E402
from robofish.web_viewer.scene import BODY_COLOR  # noqa: E402

from robofish.web_viewer.measure import CHROMIUM  # noqa: E402
from helpers import launch_browser, screenshot, wait_for  # noqa: E402  (tests/helpers.py)
pytestmark = [pytest.mark.browser, pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian chromium")]


def test_body_colour_is_what_the_pixel_check_looks_for():
    from io import BytesIO
    from PIL import Image
    for shade in (0.45, 0.7, 1.0):
        buf = BytesIO()
        Image.new("RGB", (10, 10), tuple(int(c * shade) for c in BODY_COLOR)).save(buf, "PNG")
        assert fish_pixels(buf.getvalue()) == 100
    for other in ((205, 195, 160), (255, 255, 255), (34, 139, 230), (70, 150, 220), (120, 120, 120),
                  (120, 40, 200), (230, 60, 40), (250, 190, 60)):
        buf = BytesIO()
        Image.new("RGB", (10, 10), other).save(buf, "PNG")
        assert fish_pixels(buf.getvalue()) == 0, other


def mean_yaw_rate(app, seconds):
    """dψ/dt [deg/s] over ``seconds`` of simulated time: the slope of a line fitted to every frame's
    yaw (a two-point difference picks up the tail beat's ±3° wiggle at whatever phase the frames hit)."""
    t0 = app.frame.t
    samples = {}
    deadline = time.monotonic() + 60
    while app.frame.t < t0 + seconds:
        assert time.monotonic() < deadline, f"{seconds} s of simulated time did not pass"
        samples[app.frame.t] = app.frame.channels["yaw"]
        time.sleep(0.01)
    t = np.array(sorted(samples))
    return float(np.polyfit(t, np.unwrap(np.radians([samples[k] for k in t])), 1)[0] * 180 / np.pi)


def reset_and_wait(app):
    """Restart the swim from rest, paused so that the check sees the reset whatever the machine's speed
    (a stepping thread at x4 can be past t = 0.5 s before a loaded test thread looks), then play on."""
    app.set_playing(False)
    app.reset()
    assert app.frame.t == 0.0 and app.sim.t == 0.0, (app.frame.t, app.sim.t)
    app.set_playing(True)


def test_browser_session(tmp_path):
    start = time.monotonic()
    app = ViewerApp(load_layout("robofish"), port=0).start()
    profile = tempfile.mkdtemp(prefix="robofish-chromium-")
    try:
        with sync_api.sync_playwright() as p:
            ctx = launch_browser(p, profile)
            page = ctx.new_page()
            page.goto(app.url)
            print(f'{time.monotonic() - start:6.1f} s: the page connect')
            # --- the page connects
            page.get_by_text("Connected").first.wait_for(timeout=60_000)
            wait_for(lambda: len(app.server.get_clients()) == 1, 30, "the server to see the client")
            print(f'{time.monotonic() - start:6.1f} s: the screenshot s')
            # --- the screenshot shows the fish: its orange is there, and goes when the fish is hidden
            shot = tmp_path / "view.png"
            wait_for(lambda: fish_pixels(screenshot(page, shot)) > 800, 180, f"the fish's colour on screen ({shot})")
            app.scene.fish.visible = False
            wait_for(lambda: fish_pixels(screenshot(page, shot)) < 50, 180, f"the fish's colour to go ({shot})")
            app.scene.fish.visible = True

            print(f'{time.monotonic() - start:6.1f} s: moving a slider')
            # --- moving a slider changes the simulated command
            slider_id = page.locator("label", has_text="P3 [deg]").get_attribute("for")
            thumb = page.locator(f'[id="{slider_id}"] [role="slider"]')
            thumb.focus()
            page.keyboard.press("End")
            for _ in range(3):
                page.keyboard.press("ArrowLeft")
            wait_for(lambda: app.sim.inputs()["P3"][0] == 87.0, 30, "P3 to reach 87 deg in the simulator")

            print(f'{time.monotonic() - start:6.1f} s: preset buttons')
            # --- preset buttons change the motion: the yaw rate flips sign between the two turns
            app.set_speed(4.0)
            page.get_by_role("button", name="Turn left").click(timeout=120_000)
            wait_for(lambda: app.sim.inputs()["O3"][0] == -30.0, 30, "the Turn left preset to arrive")
            assert app.sim.inputs()["P3"][0] == 15.0
            reset_and_wait(app)  # from rest (keeps the commands): the P3 = 87 deg swim before must not linger
            left = mean_yaw_rate(app, 8.0)  # the model's left turn: about -1.2 deg/s over 1-9 s
            page.get_by_role("button", name="Turn right").click(timeout=120_000)
            wait_for(lambda: app.sim.inputs()["O3"][0] == 30.0, 30, "the Turn right preset to arrive")
            reset_and_wait(app)
            right = mean_yaw_rate(app, 8.0)
            print(f"turn left {left:+.2f} deg/s, turn right {right:+.2f} deg/s")
            assert left < -0.3 and right > 0.3, (left, right)

            print(f'{time.monotonic() - start:6.1f} s: two clients')
            # --- two clients at once; one leaving harms nothing
            second = ctx.new_page()
            second.set_viewport_size({"width": 640, "height": 560})  # two software-WebGL tabs are slow
            second.goto(app.url)
            second.get_by_text("Connected").first.wait_for(timeout=60_000)
            wait_for(lambda: len(app.server.get_clients()) == 2, 30, "two clients")
            second.get_by_role("button", name="Forward").click(timeout=120_000)
            wait_for(lambda: app.sim.inputs()["O3"][0] == 0.0, 30, "the second tab's preset to arrive")
            wait_for(lambda: page.locator(f'[id="{slider_id}"] [role="slider"]').get_attribute("aria-valuenow")
                     == "15", 30, "the first tab's slider to follow the second tab's preset")
            second.close()
            wait_for(lambda: len(app.server.get_clients()) == 1, 30, "the closed tab to be dropped")
            frames, t = app.frames_published, app.frame.t
            wait_for(lambda: app.frames_published > frames + 10 and app.frame.t > t, 30, "streaming to go on")
            assert app._thread.is_alive() and app.error is None
            ctx.close()
    finally:
        app.stop()
        shutil.rmtree(profile, ignore_errors=True)
    assert not app._thread.is_alive()
