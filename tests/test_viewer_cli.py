"""`robofish view` from the command line: bad input gives one line, Ctrl-C stops cleanly."""
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

pytest.importorskip("viser")

from robofish.cli import main  # noqa: E402


def test_bad_input_is_one_line(tmp_path, capsys):
    assert main(["view", "--replay", str(tmp_path / "nope.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"robofish: error: --replay {tmp_path / 'nope.csv'}: no such file"
    assert main(["view", "--cmd", "O3=200"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "O3 = 200 deg" in err and "[-90, 90]" in err
    assert main(["view", "--fps", "0"]) == 2
    assert "--fps 0" in capsys.readouterr().err


def test_ctrl_c_stops_cleanly(tmp_path):
    csv = tmp_path / "run.csv"
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=15", "--duration", "1", "--quiet",
                 "--out", str(csv)]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "robofish.cli", "view", "--port", "0", "--replay", str(csv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        url = None
        end = time.monotonic() + 120
        while time.monotonic() < end and url is None:
            line = proc.stderr.readline()
            m = re.search(r"open (http://\S+) in a browser", line)
            url = m.group(1) if m else None
            assert line or proc.poll() is None, "viewer exited early"
        assert url, "the viewer never printed its address"
        page = urllib.request.urlopen(url, timeout=30).read().decode()
        assert "<html" in page.lower()  # the viser client is served
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "robofish view: stopped" in err and "Traceback" not in err
