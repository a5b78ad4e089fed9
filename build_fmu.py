"""Build every fjedr FMU (controller per DOF count, one plant per model) and regenerate docs/fmu.md.

    python build_fmu.py [--out build/fmu] [--docs docs/fmu.md | --no-docs]

The build logic is :func:`fjedr.build.fmu_build.build_all`.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fjedr.build.fmu_build import DEFAULT_DOCS, DEFAULT_OUT, BuildError, build_all  # noqa: E402
from fjedr.core.params import ParamError  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output directory (default: build/fmu/)")
    ap.add_argument("--docs", default=str(DEFAULT_DOCS), help="port reference to regenerate (default: docs/fmu.md)")
    ap.add_argument("--no-docs", action="store_true", help="do not regenerate the port reference")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        paths = build_all(args.out, docs=None if args.no_docs else args.docs)
    except (ParamError, BuildError) as exc:
        print(f"build_fmu: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    print(f"built {len(paths)} FMUs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
