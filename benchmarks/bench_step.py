"""``python benchmarks/bench_step.py [...]``: the same as ``python -m rgsiam bench [...]`` (rgsiam.bench)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgsiam.bench import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
