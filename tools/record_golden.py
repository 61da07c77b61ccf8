"""Record the metrics of every shipped scenario at a short duration (tests/golden_metrics.json).

Run from a checkout: ``python tools/record_golden.py [OUT_DIR]``. The golden-metrics test
(tests/test_golden_metrics.py) runs the same scenarios with the same durations and compares
every metric to this file. The durations are chosen to keep the test short (about a minute).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from coforce.kinds.pipeline import run_scenario  # noqa: E402
from golden import DURATIONS, comparable  # noqa: E402


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
    golden = {}
    for name, dur in DURATIONS.items():
        t0 = time.perf_counter()
        r = run_scenario(name, out_dir=out, duration_s=dur, figures=False)
        golden[name] = {"duration_s": dur, "status": r.status, "metrics": comparable(r.metrics)}
        print(f"{name}: {r.status} {time.perf_counter() - t0:.1f} s", flush=True)
    path = Path(__file__).resolve().parents[1] / "tests" / "golden_metrics.json"
    path.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
