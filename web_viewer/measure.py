"""Measure the viewer while it streams to a headless Chromium: pose updates per second sent by the
server, frames per second the browser renders, and the CPU load of each side.

    python -m robofish.web_viewer.measure [--seconds 20] [--clients 1] [--screenshot docs/viewer.png]
    python -m robofish.web_viewer.measure --assembly robofish-waypoints --cmd --paused --plain \
        --screenshot docs/sensors-control-viewer.png
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TICK = os.sysconf("SC_CLK_TCK")
PANEL_WIDTH = 340  # viser's control panel on the right


def fish_pixels(png: bytes) -> int:
    """Pixels of the fish's orange (lit anywhere from shadow to highlight) in the 3D view of a
    screenshot: not the GUI panel, the software-WebGL notice or the axes gizmo."""
    return int(_fish_mask(png).sum())


def fish_count(png: bytes, min_pixels: int = 60) -> int:
    """How many separate orange bodies a screenshot shows (of at least ``min_pixels`` each; a fin
    drawn over a body may cut it, so nearby pieces join first)."""
    from scipy import ndimage

    mask = ndimage.binary_dilation(_fish_mask(png), iterations=4)
    labels, n = ndimage.label(mask)
    sizes = ndimage.sum(mask, labels, range(1, n + 1))
    return int((sizes >= min_pixels).sum())


def _fish_mask(png: bytes):
    from io import BytesIO

    import numpy as np
    from PIL import Image
    img = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)
    if img.shape[1] > PANEL_WIDTH + 100:
        img = img[:, 80:img.shape[1] - PANEL_WIDTH].copy()
        img[:200, :260] = 255
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 90) & (r - g > 0.25 * r) & (g - b > 0.15 * r) & (r - b > 0.5 * r)


def _cpu_seconds(pids) -> float:
    total = 0.0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat", encoding='utf-8') as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / TICK  # utime + stime
        except (OSError, IndexError, ValueError):
            pass  # a process that just ended
    return total


def _pids_with(text: str) -> list[int]:
    """Processes whose command line mentions ``text`` (our unique profile directory)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/cmdline", "rb") as fh:
                    if text.encode() in fh.read():
                        out.append(int(d))
            except OSError:
                pass
    return out


RAF_COUNTER = """() => new Promise(done => {
  let n = 0; const t0 = performance.now();
  function tick() { n++; if (performance.now() - t0 < 5000) requestAnimationFrame(tick);
                   else done(n / ((performance.now() - t0) / 1000)); }
  requestAnimationFrame(tick); })"""


def _save_small_png(png: bytes, path: str) -> None:
    """Half size, 128-colour palette: a README screenshot well under 300 KB."""
    from io import BytesIO

    from PIL import Image
    img = Image.open(BytesIO(png)).convert("RGB")
    img = img.resize((img.width * 3 // 4, img.height * 3 // 4), Image.LANCZOS)
    img.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    print(f"wrote {path} ({os.path.getsize(path) // 1024} KB)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--clients", type=int, default=1)
    ap.add_argument("--screenshot", help="also save a screenshot (PNG) of the first tab")
    ap.add_argument("--assembly", default="robofish", help="assembly to view (default robofish)")
    ap.add_argument("--cmd", nargs="*", default=["f=1", "P3=15", "O3=30"], metavar="K=V",
                    help="commands (default f=1 P3=15 O3=30; give --cmd alone for the viewer's own start)")
    ap.add_argument("--paused", action="store_true", help="start the viewer paused (a screenshot of t = 0)")
    ap.add_argument("--plain", action="store_true", help="without the force arrows and body axes")
    ap.add_argument("--wait", type=float, default=3.0, help="seconds (wall) to let the fish swim before the screenshot (default 3)")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    server = subprocess.Popen([sys.executable, "-m", "robofish.cli", "view", args.assembly, "--port", "0", "--stats",
                               *(["--cmd", *args.cmd] if args.cmd else []),
                               *([] if args.plain else ["--forces", "--axes"]), *(["--paused"] if args.paused else [])],
                              stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        url = None
        while url is None:
            line = server.stderr.readline()
            if not line and server.poll() is not None:
                raise SystemExit("the viewer exited")
            m = re.search(r"open (http://\S+) in a browser", line)
            url = m.group(1) if m else None
        profile = tempfile.mkdtemp(prefix="robofish-measure-")
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                       args=FLAGS, viewport={"width": 1200, "height": 760})
            pages = []
            for _ in range(args.clients):
                page = ctx.new_page()
                page.goto(url)
                page.get_by_text("Connected").first.wait_for(timeout=60_000)
                pages.append(page)
            end = time.monotonic() + 180  # software WebGL needs a while for the first lit frames
            while fish_pixels(pages[0].screenshot(timeout=120_000)) < 2000 and time.monotonic() < end:
                time.sleep(1)
            if args.screenshot:
                close = pages[0].locator(".mantine-Notification-closeButton")
                if close.count():
                    close.first.click()
                time.sleep(args.wait)
                _save_small_png(pages[0].screenshot(timeout=120_000), args.screenshot)
            browser = _pids_with(profile)
            s0, b0, w0 = _cpu_seconds([server.pid]), _cpu_seconds(browser), time.perf_counter()
            fps = pages[0].evaluate(RAF_COUNTER)
            time.sleep(max(0.0, args.seconds - 5))
            s1, b1, w1 = _cpu_seconds([server.pid]), _cpu_seconds(browser), time.perf_counter()
            ctx.close()
        server.send_signal(2)
        _, err = server.communicate(timeout=30)
    finally:
        if server.poll() is None:
            server.kill()
    wall = w1 - w0
    print(f"server: CPU {100 * (s1 - s0) / wall:.0f} % of one core over {wall:.0f} s")
    print(f"browser (headless Chromium, SwiftShader software WebGL, {args.clients} tab(s)): "
          f"{fps:.1f} rendered frames/s, CPU {100 * (b1 - b0) / wall:.0f} % of one core")
    rates = re.findall(r"([\d.]+) frames/s", err)
    print(f"pose updates sent (server --stats over the run): {', '.join(rates) or 'n/a'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
