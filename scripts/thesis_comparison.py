"""Regenerate docs/thesis-comparison.md: chapter 5 of the thesis against the catalogue and revised benches.

Usage: python scripts/thesis_comparison.py [--out docs/thesis-comparison.md] [--check]
(``--check`` exits 1 when the page on disk differs from what the benches give now).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from loadsim.analysis.thesis import comparison_markdown
from loadsim.profiles.library import profiles_dir

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "thesis-comparison.md")
    parser.add_argument("--check", action="store_true", help="compare with the page on disk instead of writing it")
    args = parser.parse_args(argv)
    benches = profiles_dir() / "benches"
    page = comparison_markdown(benches / "metu-2014.yaml", benches / "metu-2014-revised.yaml")
    if args.check:
        same = args.out.is_file() and args.out.read_text(encoding="utf-8") == page
        print(f"{args.out}: {'up to date' if same else 'out of date; regenerate it'}")
        return 0 if same else 1
    args.out.write_text(page, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
