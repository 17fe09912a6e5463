"""Run the `muaori` command as a user does, in a subprocess (or through its main() here)."""
import json
import subprocess
import sys


def muaori(*args, timeout=120, check_json=False, status=0):
    """The finished process; with check_json, its stdout as JSON after checking that it
    exited with `status` (0 done, 1 a fault or a missed result, ...)."""
    result = subprocess.run([sys.executable, "-m", "muaori_ros.cli", *map(str, args)],
                            capture_output=True, text=True, timeout=timeout)
    if check_json:
        assert result.returncode == status, result.stderr
        return json.loads(result.stdout)
    return result


def muaori_here(*args):
    """`muaori ARGS` run through the CLI's own main() in this process, as a finished process
    (args, returncode, stdout, stderr): for a test that has seen the command run as a
    subprocess once and checks more of its refusals and help, without paying the
    interpreter's start and the imports again for each. The process-wide settings main()
    makes (warnings, logging of warnings, a root log handler) are put back; help is wrapped
    at the width a subprocess writing to a pipe gets."""
    import contextlib
    import io
    import logging
    import os
    import warnings
    from unittest import mock
    from muaori_ros.cli import main
    argv = [str(a) for a in args]
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    stdout, stderr = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stdout(stdout), \
            contextlib.redirect_stderr(stderr), \
            mock.patch.dict(os.environ, {"COLUMNS": os.environ.get("COLUMNS", "80")}):
        try:
            status = main(argv)
        except SystemExit as exc:        # argparse: --help (0), a usage error (2)
            status = exc.code if isinstance(exc.code, int) else 1
        finally:
            logging.captureWarnings(False)
            root.handlers[:], root.level = handlers, level   # basicConfig's, if it added one
    return subprocess.CompletedProcess([sys.executable, "-m", "muaori_ros.cli", *argv], status,
                                       stdout.getvalue(), stderr.getvalue())
