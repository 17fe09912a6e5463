"""Run the `muaori` command as a user does, in a subprocess."""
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
