"""The ``pwaqr-drake`` command line."""

import argparse
import sys


def _reproduce(args):
    from .reproduce import markdown_table, reproduce

    rows = reproduce(args.out, quick=args.quick, experiments=args.only)
    print(markdown_table(rows))
    print(f"\nwrote {args.out}/report.md, {args.out}/results.json and the figures")
    return 0


def _vector(text):
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas: {text!r}")


#: ``synthesize`` prints the solver's iterations once a pass has run this many seconds.
PROGRESS_AFTER = 3.0


def _synthesize(args):
    from .fileio import load_system, save_result
    from .synthesis import synthesize_pl

    system = load_system(args.system)
    print(f"{system.name}: {system.pwa}")
    result = synthesize_pl(system.pwa, system.Q, system.R, method=args.method,
                           x0=args.x0, transitions=system.synthesis_transitions,
                           solver=args.solver, verbose=PROGRESS_AFTER)
    report = result.report
    print(f"{args.method} with {report.solver}: {report.solution_result} ({report.status}), "
          f"build {report.build_time:.3f} s, solve {report.solve_time:.3f} s")
    for record in report.passes:
        iterations = "" if record.iterations is None else f", {record.iterations} iterations"
        print(f"  {record.kind} pass: {record.status}{iterations}, {record.solve_time:.3f} s")
    print(result.message)
    for i, K in enumerate(result.K):
        print(f"K_{i} = {K.tolist()}")
    if result.success and args.x0 is not None:
        print(f"certified cost bound from x0: {result.cost_bound(args.x0):.6g}")
    save_result(args.out, result)
    print(f"wrote {args.out}")
    return 0 if result.success else 1


def _simulate(args):
    from .fileio import load_result, load_system

    system = load_system(args.system)
    saved = load_result(args.result)
    saved.check(system.pwa, system.Q, system.R)  # the bound printed below is for these
    law = saved.control_law(system.pwa)
    trajectory = system.pwa.simulate(args.x0, law, args.steps, system.Q, system.R)
    print(f"cost over {args.steps} steps: {trajectory.cost:.6g}")
    if saved.metadata["method"] != "stabilize":
        print(f"certified bound x0' P x0: {saved.cost_bound(system.pwa, args.x0):.6g}")
    print(f"final state: {trajectory.states[-1].tolist()}")
    print(f"modes visited: {sorted(set(trajectory.modes.tolist()))}")
    if args.plot:
        from matplotlib.figure import Figure

        figure = Figure(figsize=(7, 5))
        states, modes = figure.add_subplot(2, 1, 1), figure.add_subplot(2, 1, 2)
        states.plot(trajectory.states, marker=".")
        states.set(ylabel="x", title=f"{system.name}: {saved.metadata['method']} from {args.x0}")
        modes.step(range(len(trajectory.modes)), trajectory.modes, where="post")
        modes.set(xlabel="step", ylabel="mode")
        figure.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the documentation and the tests)."""
    parser = argparse.ArgumentParser(
        prog="pwaqr-drake",
        description="Certified piecewise-linear controllers for piecewise-affine systems "
                    "(Han & Tedrake, Humanoids 2017), on Drake.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    reproduce = commands.add_parser(
        "reproduce", help="run every experiment of the paper and print our numbers beside its",
        description="Run every experiment the package has; write report.md, results.json, "
                    "figures and Meshcat recordings to --out; print the table.")
    reproduce.add_argument("--out", default="results", help="output folder (default: results)")
    reproduce.add_argument("--quick", action="store_true",
                           help="shorter sweeps (minutes instead of tens of minutes)")
    reproduce.add_argument("--only", nargs="+", metavar="NAME",
                           help="run only these experiments")
    reproduce.set_defaults(run=_reproduce)

    synthesize = commands.add_parser(
        "synthesize", help="synthesize a certified controller for a system file",
        description="Read a PWA system from a YAML/JSON file (see pwaqr_drake.fileio), "
                    "synthesize a PL controller, check its certificate, and write the result. "
                    "Exit status 1 when the result is not certified.")
    synthesize.add_argument("system", help="system file (.yaml, .yml or .json)")
    synthesize.add_argument("--method", default="SDP2", help="SDP1..SDP4, SDP1*..SDP4* or "
                            "stabilize (default: SDP2)")
    synthesize.add_argument("--x0", type=_vector, help="initial state, e.g. --x0=-4,-5 "
                            "(SDP1/SDP4 and starred)")
    synthesize.add_argument("--solver", help="clarabel (default: the PyPI build), drake-clarabel, "
                            "scs, csdp or mosek")
    synthesize.add_argument("--out", default="result.npz", help="result file (default: result.npz)")
    synthesize.set_defaults(run=_synthesize)

    simulate = commands.add_parser(
        "simulate", help="simulate a saved controller on its system",
        description="Simulate the closed loop of a saved result from --x0; print the cost, "
                    "the certified bound and the modes visited.")
    simulate.add_argument("system", help="system file")
    simulate.add_argument("result", help="result file written by 'synthesize'")
    simulate.add_argument("--x0", type=_vector, required=True,
                          help="initial state, e.g. --x0=-4,-5 (use = before a minus sign)")
    simulate.add_argument("--steps", type=int, default=200, help="steps (default: 200)")
    simulate.add_argument("--plot", help="write a PNG of the states and modes")
    simulate.set_defaults(run=_simulate)
    return parser


def main(argv=None) -> int:
    """Entry point of the console script; bad input exits with status 2 and the reason."""
    from .errors import PwaqrValueError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except PwaqrValueError as error:
        parser.exit(2, f"pwaqr-drake: error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
