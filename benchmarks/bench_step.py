"""``python benchmarks/bench_step.py [...]``: the same as ``python -m rgsiam bench [...]`` (rgsiam.bench), with
its argument checks and one-line errors."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgsiam.cli import main as cli_main  # noqa: E402


def main(argv=None) -> int:
    """``python -m rgsiam bench`` with ``argv`` (default: this script's arguments)."""
    return cli_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
