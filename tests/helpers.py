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
