"""``mcpm trajectory``: write the paper's trajectory (or resample one) as CSV."""

from __future__ import annotations

from dynamics import paper_trajectory, read_trajectory_csv, write_trajectory_csv
from dynamics.trajectory import MAX_SAMPLES

from .common import check_output_file, input_files, option_type


def add_parser(sub):
    p = sub.add_parser("trajectory", help="write the paper's Eq. (27) trajectory as CSV")
    p.add_argument("--out", required=True, metavar="FILE", help="trajectory CSV to write (a "
                   "regular file, or a symbolic link to one, written through it; not the "
                   "--from file)")
    p.add_argument("--samples", type=option_type("--samples"), metavar="N",
                   help=f"resample to N uniform times (2 to {MAX_SAMPLES:,})")
    p.add_argument("--from", dest="source", metavar="FILE", help="start from this CSV instead")
    p.add_argument("--no-derivatives", action="store_true", help="write pose columns only")
    p.set_defaults(func=run)


def run(args) -> int:
    check_output_file(args.out, inputs=input_files(args))
    traj = read_trajectory_csv(args.source) if args.source else paper_trajectory()
    if args.samples is not None:
        traj = traj.resample(args.samples)
    write_trajectory_csv(traj, args.out, derivatives=not args.no_derivatives)
    return 0
