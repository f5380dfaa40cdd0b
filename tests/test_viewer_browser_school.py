"""A school in a real browser (headless Debian Chromium through playwright): four fish on screen,
the picker switched to fish3 in the page, one of its sliders moved, and only fish3's command changes.

One session on purpose (one server, one browser): each SwiftShader frame is expensive on 2 cores.
"""
import os
import re
import shutil
import tempfile
import time

import numpy as np
import pytest

pytest.importorskip("viser")
sync_api = pytest.importorskip("playwright.sync_api")

from robofish.assembly import load_layout  # noqa: E402
from robofish.web_viewer.app import ViewerApp  # noqa: E402
from robofish.web_viewer.measure import CHROMIUM, fish_count  # noqa: E402
from helpers import launch_browser, screenshot, wait_for  # noqa: E402  (tests/helpers.py)

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian chromium")]
FISH = ["fish1", "fish2", "fish3", "fish4"]


def commands(app):
    return {k: v[0] for k, v in app.sim.inputs().items()}


def test_school_in_the_browser(tmp_path):
    app = ViewerApp(load_layout("school"), port=0)
    app.set_playing(False)  # a still school: the screenshots compare like with like
    app.follow = False      # the camera below looks at the whole school, not the picked fish
    app.start()
    profile = tempfile.mkdtemp(prefix="robofish-chromium-")
    try:
        with sync_api.sync_playwright() as p:
            ctx = launch_browser(p, profile)
            page = ctx.new_page()
            page.goto(app.url)
            page.get_by_text("Connected").first.wait_for(timeout=60_000)
            client = wait_for(lambda: next(iter(app.server.get_clients().values()), None), 30, "the client")
            # --- four fish on screen, seen from above (viser's world is Z up; the school spans y = ±0.45 m)
            client.camera.position = (-0.6, -0.35, 1.6)  # the panel covers the right
            client.camera.look_at = (0.1, -0.35, 0.0)
            shot = tmp_path / "school.png"
            wait_for(lambda: fish_count(screenshot(page, shot)) == 4, 180,
                     f"four fish on screen ({shot})")
            app.scene.members[2].fish.visible = False  # fish3 gone: three left, so each blob was one fish
            wait_for(lambda: fish_count(screenshot(page, shot)) == 3, 180,
                     f"three fish once fish3 is hidden ({shot})")
            app.scene.members[2].fish.visible = True

            # --- the picker, in the page, to fish3: its sliders appear
            before = commands(app)
            picker_id = page.locator("label").filter(has_text=re.compile(r"^Fish$")).get_attribute("for")
            page.locator(f'[id="{picker_id}"]').click(timeout=120_000)
            page.get_by_role("option", name="fish3", exact=True).click(timeout=120_000)
            wait_for(lambda: app.prefix == "fish3", 30, "the server to pick fish3")
            slider_id = page.locator("label", has_text="fish3.P3 [deg]").get_attribute("for")
            thumb = page.locator(f'[id="{slider_id}"] [role="slider"]')
            thumb.wait_for(state="visible", timeout=60_000)
            assert not page.locator("label", has_text="fish1.P3 [deg]").is_visible()  # fish1's are hidden
            # --- moving the slider changes fish3's command, and no other fish's
            thumb.focus()
            page.keyboard.press("End")
            for _ in range(3):
                page.keyboard.press("ArrowLeft")
            wait_for(lambda: commands(app)["fish3.P3"] == 87.0, 30, "fish3.P3 to reach 87 deg in the simulator")
            after = commands(app)
            assert {k: v for k, v in after.items() if k != "fish3.P3"} == \
                {k: v for k, v in before.items() if k != "fish3.P3"}
            assert before["fish3.P3"] == 15.0  # the forward swim every fish starts with
            # --- reset from the page: every fish back at its start, fish3 keeps its command
            with app.lock:
                app._advance(1.0)  # (still paused) one second of swimming to undo
            assert app.sim.t > 0.9
            page.get_by_role("button", name="Reset", exact=True).click(timeout=120_000)
            wait_for(lambda: app.sim.t == 0.0, 60, f"the reset to arrive (t = {app.sim.t})")
            assert commands(app) == after
            for p_, y in zip(FISH, (-0.45, -0.15, 0.15, 0.45)):  # the lanes of school.yaml's init:
                np.testing.assert_allclose(app.sim.output(f"{p_}.body.position")[0], [0, y, 0], atol=1e-12)
            app.set_playing(True)
            frames, t = app.frames_published, app.frame.t
            wait_for(lambda: app.frames_published > frames + 10 and app.frame.t > t, 30, "streaming to go on")
            assert app._thread.is_alive() and app.error is None
            assert np.all(np.isfinite(app.frame.position))
            ctx.close()
    finally:
        app.stop()
        shutil.rmtree(profile, ignore_errors=True)
    assert not app._thread.is_alive()
