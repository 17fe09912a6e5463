"""Run the `muaori` command as a user does, in a subprocess."""
import json
import subprocess
import sys


def muaori(*args, timeout=120, check_json=False):
    result = subprocess.run([sys.executable, "-m", "muaori_ros.cli", *map(str, args)],
                            capture_output=True, text=True, timeout=timeout)
    if check_json:
        assert result.returncode == 0, result.stderr
        return json.loads(result.stdout)
    return result
