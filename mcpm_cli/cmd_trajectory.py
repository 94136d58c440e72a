"""``mcpm trajectory``: write the paper's trajectory (or resample one) as CSV."""

from __future__ import annotations

from dynamics import paper_trajectory, read_trajectory_csv, write_trajectory_csv

from .common import check_output_file, count


def add_parser(sub):
    p = sub.add_parser("trajectory", help="write the paper's Eq. (27) trajectory as CSV")
    p.add_argument("--out", required=True, metavar="FILE")
    p.add_argument("--samples", type=count(2), metavar="N",
                   help="resample to N uniform times (N >= 2)")
    p.add_argument("--from", dest="source", metavar="FILE", help="start from this CSV instead")
    p.add_argument("--no-derivatives", action="store_true", help="write pose columns only")
    p.set_defaults(func=run)


def run(args) -> int:
    check_output_file(args.out)
    traj = read_trajectory_csv(args.source) if args.source else paper_trajectory()
    if args.samples is not None:
        traj = traj.resample(args.samples)
    write_trajectory_csv(traj, args.out, derivatives=not args.no_derivatives)
    return 0
