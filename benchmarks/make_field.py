"""Write maps/field.yaml: a 200 x 224 m field with a 10 x 8 grid of the dd ring (two nested
D's, maps/dd.yaml), 5,924 wall segments, for scale runs (`wallsim bench engine`).

    .venv/bin/python benchmarks/make_field.py [--columns 10 --rows 8] [--out maps/field.yaml]

The rings are lab/field_map.py's: 10 m apart side to side, 8 m top to bottom; the start
region is the whole field, 1 m from the arena.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lab.field_map import COLUMNS, ROWS, field_yaml  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--columns", type=int, default=COLUMNS)
    parser.add_argument("--rows", type=int, default=ROWS)
    parser.add_argument("--name", default="field")
    parser.add_argument("--out", type=Path, default=ROOT / "maps" / "field.yaml")
    args = parser.parse_args()
    args.out.write_text(field_yaml(args.columns, args.rows, name=args.name), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
