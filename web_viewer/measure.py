"""Measure the viewer while it streams to a headless Chromium: pose updates per second sent by the
server, frames per second the browser renders, and the CPU load of each side.

    python -m robofish.web_viewer.measure [--seconds 20] [--clients 1] [--screenshot docs/viewer.png]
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


def _cpu_seconds(pids) -> float:
    total = 0.0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--clients", type=int, default=1)
    ap.add_argument("--screenshot", help="also save a screenshot (PNG) of the first tab")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    server = subprocess.Popen([sys.executable, "-m", "robofish.cli", "view", "--port", "0", "--stats", "--cmd", "f=1",
                               "P3=15", "O3=30"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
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
            time.sleep(10)  # the environment map and first frames
            if args.screenshot:
                close = pages[0].locator(".mantine-Notification-closeButton")
                if close.count():
                    close.first.click()
                time.sleep(3)
                pages[0].screenshot(path=args.screenshot)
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
