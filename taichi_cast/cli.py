"""`taichi-cast` command line: run, bench.

Every error a user can fix is printed as one paragraph and exits with code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .errors import TaichiCastError
from .runtime import ARCHES


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="taichi-cast",
                                description="SPH simulation of casting: mould filling on Taichi.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="simulate a case file and write frames + run.json")
    r.add_argument("case", help="case file (.toml)")
    r.add_argument("--out", default=None, help="output folder (default renders/<case name>)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case key, e.g. --set sph.spacing=0.02 (repeatable)")
    r.add_argument("--end-time", type=_positive_float, default=None, help="simulated seconds")
    r.add_argument("--arch", choices=ARCHES, default="cpu")
    r.add_argument("--quiet", action="store_true", help="no progress bar")

    b = sub.add_parser("bench", help="particle-steps per second on a standard 3D dam break")
    b.add_argument("--particles", type=_positive_int, default=100_000, help="fluid particles")
    b.add_argument("--steps", type=_positive_int, default=100, help="timed steps")
    b.add_argument("--warmup", type=int, default=20, help="untimed steps after the first")
    b.add_argument("--support-ratio", type=_positive_float, default=None,
                   help="support radius in units of dx (default 2 x smoothing_ratio = 2.6)")
    b.add_argument("--arch", choices=ARCHES, default="cpu")
    b.add_argument("--thermal", action="store_true",
                   help="A356 in an H13 die: time the conduction pass and the heat-only stage too")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def cmd_run(args) -> int:
    from .case import load_case
    from .runner import run_case

    case = load_case(args.case, args.set)
    out = Path(args.out) if args.out else Path("renders") / case.name
    m = run_case(case, out, arch=args.arch, end_time=args.end_time, quiet=args.quiet)
    if not args.quiet:
        print(f"{case.name}: {m['steps']} steps to t = {m['simulated_time']:.4g} s, "
              f"{m['particles']['total']} particles, {m['wall_s']:.1f} s; "
              f"{m['frames']} frames in {out / 'frames'}")
        sol = m["solidification"]
        if sol.get("heat_only_since_s") is not None:
            print(f"  heat-only stage from t = {sol['heat_only_since_s']:.4g} s "
                  f"({sol['heat_only_reason']})")
        if sol.get("time_to_full_solidification_s") is not None:
            c = ", ".join(f"{v:.4g}" for v in sol["last_to_freeze"]["centroid_m"])
            print(f"  all melt solid at t = {sol['time_to_full_solidification_s']:.4g} s; "
                  f"last to freeze around ({c}) m")
    return 0


def cmd_bench(args) -> int:
    from .bench import run_bench

    if args.support_ratio is not None and not 1.8 <= args.support_ratio <= 5.0:
        raise TaichiCastError(f"--support-ratio {args.support_ratio} is outside 1.8..5.0 "
                              f"(support radius in units of dx; 2 is the common choice).")
    res = run_bench(particles=args.particles, steps=args.steps, warmup=args.warmup,
                    support_ratio=args.support_ratio, arch=args.arch, thermal=args.thermal)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v:.4g}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


def main(argv=None) -> int:
    # stdout carries results (--json); Taichi's import banner would land there
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    args = build_parser().parse_args(argv)
    try:
        return {"run": cmd_run, "bench": cmd_bench}[args.command](args)
    except TaichiCastError as err:
        print(f"taichi-cast: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("taichi-cast: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
