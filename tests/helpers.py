"""Small assertions shared by several test files (imported as ``helpers``: tests/ is on sys.path)."""
import shutil
import time

import pytest

HAS_CC = bool(shutil.which("cc") or shutil.which("gcc"))
#: a test of the C backends or the native FMU: skipped where no C compiler is found
needs_cc = pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")


def wait_for(cond, timeout, what):
    """``cond()``'s first truthy value within ``timeout`` seconds, else an AssertionError naming ``what``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def one_line_error(capsys, argv, *expected):
    """Run the CLI on ``argv``: exit status 2, one ``robofish: error:`` line holding every ``expected``."""
    from robofish.cli import main as cli_main

    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("robofish: error: ") and "Traceback" not in err, err
    for text in expected:
        assert text in err, err
    return err


def launch_browser(playwright, profile):
    """Headless Debian Chromium as the browser tests use it: an 800 x 560 CSS-pixel view rendered at
    half resolution (a quarter of the pixels for SwiftShader's software WebGL to draw)."""
    from robofish.web_viewer.measure import CHROMIUM, FLAGS

    return playwright.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                          viewport={"width": 800, "height": 560}, device_scale_factor=0.5)


def screenshot(page, path):
    """A PNG of ``page`` (also written to ``path``) at one pixel per CSS pixel, with a deadline that a
    slow software renderer meets."""
    return page.screenshot(path=path, timeout=120_000, scale="css")
