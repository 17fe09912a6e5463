"""How long `muaori states` takes, by design size, against the 1-module design as baseline.

Usage: python bench/states.py    (prints a table, writes bench/results/states.json)
"""
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench.common import best_time, print_table, write_results  # noqa: E402
from muaori_ros.commands.states import describe_states  # noqa: E402
from muaori_ros.model.actuator import Actuator  # noqa: E402
from muaori_ros.model.design import parse_design  # noqa: E402
from muaori_ros.model.library import load_library  # noqa: E402

DESIGNS = {
    "1 module (baseline)": "[3//1]",
    "2 modules, paper": "[2//3;4//6]",
    "3 modules, paper": "[4\\\\2;3//6;4\\\\2]",
    "15 modules, 3 groups": "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//", "3//6"] * 3) + "]",
}


def main() -> None:
    library = load_library()
    rows = []
    for name, text in DESIGNS.items():
        actuator = Actuator(parse_design(text), library)
        compute = best_time(lambda: describe_states(actuator), repeats=7)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "muaori_ros.cli", "states", text, "--json"],
                       check=True, capture_output=True)
        cli = time.perf_counter() - start
        rows.append({"design": name, "modules": len(actuator.design),
                     "states": actuator.diagram.n_states, "compute_ms": compute * 1e3,
                     "cli_wall_s": cli})
    base = rows[0]["compute_ms"]
    for row in rows:
        row["vs_baseline"] = row["compute_ms"] / base
    print_table(rows, [("design", ""), ("modules", "d"), ("states", "d"), ("compute_ms", ".2f"),
                       ("vs_baseline", ".1f"), ("cli_wall_s", ".2f")])
    print(f"results: {write_results('states', rows)}")


if __name__ == "__main__":
    main()
