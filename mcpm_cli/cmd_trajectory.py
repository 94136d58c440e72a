"""``mcpm trajectory``: write the paper's trajectory (or resample one) as CSV."""

from __future__ import annotations

from dynamics import paper_trajectory, read_trajectory_csv, write_trajectory_csv


def add_parser(sub):
    p = sub.add_parser("trajectory", help="write the paper's Eq. (27) trajectory as CSV")
    p.add_argument("--out", required=True, metavar="FILE")
    p.add_argument("--samples", type=int, help="resample to this many samples")
    p.add_argument("--from", dest="source", metavar="FILE", help="start from this CSV instead")
    p.add_argument("--no-derivatives", action="store_true", help="write pose columns only")
    p.set_defaults(func=run)


def run(args) -> int:
    traj = read_trajectory_csv(args.source) if args.source else paper_trajectory()
    if args.samples:
        if args.samples < 2:
            from .common import UsageError

            raise UsageError("--samples must be >= 2")
        traj = traj.resample(args.samples)
    write_trajectory_csv(traj, args.out, derivatives=not args.no_derivatives)
    return 0
