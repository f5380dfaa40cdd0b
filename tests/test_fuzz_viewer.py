"""Fuzz the viewer: 20 websocket clients (loopback) connect at random times, move every GUI control
at random (in range, out of range, NaN, buttons and menus), then leave, some politely, some by
dropping the connection.  The server keeps stepping and serving throughout, and a client that
connects afterwards still steers the fish.  Nothing here depends on the machine's speed: progress is
counted in frames and simulated time, awaited with generous deadlines, never as a rate over a
wall-clock window."""
from __future__ import annotations

import asyncio
import math
import random
import time

import pytest

viser = pytest.importorskip("viser")
websockets = pytest.importorskip("websockets")
msgpack = pytest.importorskip("msgspec.msgpack")

from robofish.assembly import load_layout  # noqa: E402
from robofish.web_viewer.app import ViewerApp  # noqa: E402

pytestmark = pytest.mark.slow

CLIENTS, SEED, STORM_SECONDS = 20, 11, 6.0


def _controls(app):
    """(uuid, kind, options) of every GUI input: sliders and numbers, checkboxes, buttons, menus."""
    out = []
    for uuid, handle in app.server.gui._gui_input_handle_from_uuid.items():
        impl = handle._impl
        if impl.is_button:
            out.append((uuid, "button", None))
        elif isinstance(impl.value, bool):
            out.append((uuid, "bool", None))
        elif isinstance(impl.value, (int, float)):
            out.append((uuid, "number", (getattr(impl.props, "min", None), getattr(impl.props, "max", None))))
        elif isinstance(impl.value, str) and getattr(impl.props, "options", None):
            out.append((uuid, "menu", tuple(impl.props.options)))
    return out


def _random_update(rng, control):
    uuid, kind, extra = control
    if kind == "button":
        value = True
    elif kind == "bool":
        value = rng.random() < 0.5
    elif kind == "menu":
        value = rng.choice(extra)
    else:
        lo, hi = extra
        lo = -100.0 if lo is None else lo
        hi = 100.0 if hi is None else hi
        value = rng.choice([rng.uniform(lo, hi)] * 6 + [lo - 10.0, hi + 10.0, math.nan, math.inf, -1e308])
    return msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})


#: a browser announces its camera first; viser counts a client as connected (and runs its callbacks) after it
CAMERA = msgpack.encode({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [-0.35, -0.5, 0.12],
                         "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 560, "image_width": 800,
                         "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, -1.0]})


async def _connect(url):
    ws = await websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=30)
    await ws.send(CAMERA)
    return ws


async def _drain(ws):
    try:
        async for _ in ws:
            pass
    except websockets.ConnectionClosed:
        pass


async def _client(url, controls, rng, stats):
    await asyncio.sleep(rng.uniform(0.0, STORM_SECONDS * 0.6))
    ws = await _connect(url)
    stats["connected"] += 1
    stats["now"] += 1
    stats["most_at_once"] = max(stats["most_at_once"], stats["now"])
    reader = asyncio.ensure_future(_drain(ws))
    try:
        end = time.monotonic() + rng.uniform(1.0, STORM_SECONDS * 0.4)
        while time.monotonic() < end:
            await ws.send(_random_update(rng, rng.choice(controls)))
            stats["updates"] += 1
            await asyncio.sleep(rng.uniform(0.0, 0.3))
    finally:
        if rng.random() < 0.5:
            await ws.close()
        else:
            ws.transport.abort()  # a tab that is killed, not closed
        reader.cancel()
        stats["now"] -= 1


async def _storm(url, controls):
    rng = random.Random(SEED)
    stats = {"connected": 0, "updates": 0, "now": 0, "most_at_once": 0}
    await asyncio.wait_for(asyncio.gather(*(_client(url, controls, random.Random(rng.random()), stats)
                                            for _ in range(CLIENTS))), STORM_SECONDS + 60)
    return stats


async def _steer_until(url, uuid, value, applied, timeout=30.0):
    """A new client moves one control (again every half second) until ``applied()`` or the timeout."""
    ws = await _connect(url)
    reader = asyncio.ensure_future(_drain(ws))
    try:
        end = time.monotonic() + timeout
        while not applied() and time.monotonic() < end:
            await ws.send(msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}))
            await asyncio.sleep(0.5)
    finally:
        await ws.close()
        reader.cancel()


def _wait_for(condition, timeout: float = 120.0) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` passes (a deadline, not a rate)."""
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        time.sleep(0.05)
    return condition()


def test_twenty_random_clients_and_the_viewer_keeps_serving():
    app = ViewerApp(load_layout("robofish-tail-only"), port=0, backend="numpy").start()
    try:
        url = app.url.replace("http://", "ws://")
        controls = _controls(app)
        assert {k for _, k, _ in controls} >= {"button", "number", "bool", "menu"}
        stats = asyncio.run(_storm(url, controls))
        assert stats["connected"] == CLIENTS and stats["updates"] > 50, stats  # 231 here (a floor, not a rate)
        assert stats["most_at_once"] >= 5, stats  # they overlapped
        assert app._thread.is_alive()
        # every client is gone (also the dropped ones), and frames kept coming
        assert _wait_for(lambda: not app.server.get_clients(), 60), \
            f"{len(app.server.get_clients())} clients still listed"
        # the storm may have paused it or slowed it down: play; frames keep coming, however slow the machine
        app.set_playing(True)
        app.set_speed(1.0)
        frames = app.frames_published
        assert _wait_for(lambda: app.frames_published >= frames + 10), (frames, app.frames_published)
        f = app.sliders["f"]._impl.uuid
        asyncio.run(_steer_until(url, f, 1.25, lambda: app.sim.inputs()["f"][0] == 1.25, timeout=120))
        assert app.sim.inputs()["f"][0] == 1.25, (app.sim.inputs(), app.sliders["f"].value)
        t0 = app.frame.t

        def advancing():
            # viser runs GUI callbacks on a thread pool: on a loaded machine a storm client's Pause or
            # Step click can still land after its connection is gone, so play again until time moves
            if not app.playing:
                app.set_playing(True)
            return app.frame.t > t0 + 0.05
        assert _wait_for(advancing), ("the simulation no longer advances", app.error, app.sim.failed)
        assert app.error is None and not app.sim.failed.any()
    finally:
        app.stop()
