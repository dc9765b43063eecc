"""The ``pwaqr-drake`` command line.

Exit status (:data:`EXIT_STATUS`): 0 certified or done, 1 not certified, 2 bad usage or
input, 3 a file that cannot be read or written, 130 interrupted (Ctrl-C). Output paths are
checked before any work, so that a long solve is never lost to a mistyped folder; a user
error prints one line ``pwaqr-drake: error: ...`` and no traceback.
"""

import argparse
import re
import sys
import textwrap
from pathlib import Path


def _reproduce(args):
    from .reproduce import markdown_table, reproduce

    executor, close = _executor(args.dask)
    try:
        where = _where_it_ran(executor, args.dask)
        rows = reproduce(args.out, full=args.full, experiments=args.only, executor=executor)
    finally:
        close()
    print(markdown_table(rows))
    print(f"\nwrote {args.out}/report.md, {args.out}/results.json and the figures")
    print(where)
    return 0


def _executor(scheduler):
    """``(client or None, close)`` for ``--dask``: None runs serially."""
    if scheduler is None:
        return None, lambda: None
    from .experiments.sweep import dask_client

    return dask_client(scheduler)


def _where_it_ran(client, scheduler):
    """The line saying where the independent parts ran: in this process, or on which Dask
    scheduler with how many workers."""
    if client is None:
        return "ran serially in this process (--dask runs the independent parts on Dask)"
    workers = len(client.scheduler_info().get("workers", {}))
    cluster = ("a local Dask cluster of this machine" if scheduler == "local"
               else "the Dask cluster")
    return (f"ran the independent parts on {cluster}: scheduler {client.scheduler.address}, "
            f"{workers} worker process(es)")


def _vector(text):
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas: {text!r}")


#: Options whose value is a vector (:func:`_vector`), which may start with a minus sign.
VECTOR_OPTIONS = ("--x0",)

#: A negative number starts a value, not an option: ``-3,2``, ``-.5``.
_NEGATIVE = re.compile(r"-\.?\d")


def _attach_negative_vectors(argv):
    """``--x0 -3,2`` as ``--x0=-3,2``: argparse reads a token that starts with ``-`` as an
    option unless it is a single negative number, so ``-3,2`` would leave ``--x0`` without
    its argument."""
    joined, tokens = [], iter(argv)
    for token in tokens:
        if token == "--":       # everything after it is positional
            joined += [token, *tokens]
            break
        if token in VECTOR_OPTIONS:
            value = next(tokens, None)
            if value is not None and _NEGATIVE.match(value):
                joined.append(f"{token}={value}")
            else:       # argparse reports a missing value itself
                joined += [token] if value is None else [token, value]
        else:
            joined.append(token)
    return joined


def _image_path(text):
    """A file name whose suffix matplotlib writes (else it would fail after the simulation)."""
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    if Path(text).suffix.lstrip(".").lower() not in kinds:
        raise argparse.ArgumentTypeError(f"{text!r}: give an image file name ending in one of "
                                         f"{', '.join('.' + kind for kind in kinds)}")
    return text


def _experiment(name):
    from .errors import OptionError
    from .reproduce import experiment_name

    try:
        return experiment_name(name)
    except OptionError as error:
        raise argparse.ArgumentTypeError(str(error))


#: The measured wall time of ``reproduce`` at each size (``--help``), on a 2-core machine
#: shared with other jobs; the full one is the sum of the experiments' full times.
DEFAULT_TIME = ("55 s measured beside one other job (4 min 51 s and 5 min 45 s under a load "
                "average of 8, before the complementarity benchmarks joined)")
FULL_TIME = ("about 1 h 55 min: about 35 min for the others plus about 78 min for "
             "push_envelope's four layouts")

#: ``synthesize`` prints the solver's iterations once a pass has run this many seconds.
PROGRESS_AFTER = 3.0


def _synthesize(args):
    from .fileio import load_system
    from .result_file import save_result
    from .synthesis.pl import synthesize_pl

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
    if not result.success:
        # An uncertified law must not be picked up later as a controller.
        print(f"not certified: {args.out} not written")
        return 1
    save_result(args.out, result)
    print(f"wrote {args.out}")
    if args.x0 is not None:
        print(_bound_line("certified cost bound from x0", lambda: result.cost_bound(args.x0)))
    return 0


def _bound_line(label, bound):
    """``label: value``, or why there is no certified bound (x0 outside the certified region)."""
    from .errors import OutsideDomainError

    try:
        return f"{label}: {bound():.6g}"
    except OutsideDomainError as error:
        return f"no certified cost bound: {error}"


def _simulate(args):
    from .fileio import load_system
    from .result_file import load_result
    from .model.simulation import simulate_closed_loop

    system = load_system(args.system)
    saved = load_result(args.result)
    saved.check(system.pwa, system.Q, system.R)  # the bound printed below is for these
    law = saved.control_law(system.pwa)
    trajectory = simulate_closed_loop(system.pwa, law, args.x0, args.steps, system.Q, system.R)
    print(f"cost over {args.steps} steps: {trajectory.cost:.6g}")
    if saved.metadata["method"] != "stabilize":
        print(_bound_line("certified bound x0' P x0",
                          lambda: saved.cost_bound(system.pwa, args.x0)))
    print(f"final state: {trajectory.states[-1].tolist()}")
    print(f"modes visited: {sorted(set(trajectory.modes.tolist()))}")
    if args.plot:
        from .plotting import trajectory_figure

        figure = trajectory_figure(trajectory, system.pwa.num_modes,
                                   f"{system.name}: {saved.metadata['method']} closed loop "
                                   f"from x0 = {args.x0}",
                                   state_names=system.state_names,
                                   input_names=system.input_names)
        figure.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0


#: The exit status of each outcome, as ``--help`` and the README state it.
EXIT_STATUS = {
    "certified or done": 0,
    "not certified (synthesize)": 1,
    "bad usage or input (a bad option, file content or value)": 2,
    "a file that cannot be read or written": 3,
    "interrupted (Ctrl-C; reproduce first writes the report of what finished)": 130,
}

_WIDTH = 79

_EPILOG = "exit status:\n" + "\n".join(f"  {code:<3} {what}" for what, code in EXIT_STATUS.items())


def _experiments_epilog():
    from .reproduce import EXPERIMENTS

    def item(text, indent, more):
        # Not at hyphens: a name such as "contact-aware" stays one word.
        return textwrap.fill(text, width=_WIDTH, initial_indent=indent,
                             subsequent_indent=" " * more, break_on_hyphens=False)

    lines = []
    for name, experiment in EXPERIMENTS.items():
        lines += [item(experiment.summary, f"  {name:<15} ", 18),
                  item(f"quick (the default): {experiment.quick}", " " * 18 + "- ", 20),
                  item(f"--full: {experiment.full} ({experiment.full_time})", " " * 18 + "- ",
                       20)]
    return ("experiments (in the order they run), at each size:\n" + "\n".join(lines)
            + "\n\n" + _EPILOG)


def _wrapped(text):
    """A description wrapped here, as the formatter keeps the epilogs' line breaks."""
    return textwrap.fill(text, width=_WIDTH)


def _x0_help():
    from .synthesis.methods import METHODS

    needs = [name for name, method in METHODS.items() if method.needs_x0]
    return (f"initial state, e.g. --x0 -4,-5 or --x0=-4,-5; required by {', '.join(needs)} "
            "(their objective bounds the cost from it), refused by the other methods")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the documentation and the tests).

    Each command records, as defaults, the options naming files it writes
    (``output_files``: the folder must exist) and folders it writes into (``output_folders``:
    created if missing); :func:`main` checks them before any work.
    """
    from .experiments.progress import HEARTBEAT_SECONDS
    from .reproduce import EXPERIMENTS

    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="pwaqr-drake", formatter_class=formatter, epilog=_EPILOG,
        description=_wrapped("Certified piecewise-linear controllers for piecewise-affine "
                             "systems (Han & Tedrake, Humanoids 2017), on Drake."))
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    reproduce = commands.add_parser(
        "reproduce", help="run every experiment and print our numbers beside the paper's",
        formatter_class=formatter, epilog=_experiments_epilog(),
        description=_wrapped("Run every experiment the package has; write report.md, "
                             "results.json, figures and Meshcat recordings to --out; print the "
                             f"table. The quick size (the default) takes {DEFAULT_TIME}, --full "
                             f"{FULL_TIME}; every experiment prints its stage at least every "
                             f"{HEARTBEAT_SECONDS:g} s. Ctrl-C writes the report of the "
                             "experiments that finished."))
    reproduce.add_argument("--out", default="results",
                           help="output folder, created if missing (default: results)")
    sizes = reproduce.add_mutually_exclusive_group()
    sizes.add_argument("--full", action="store_true",
                       help=f"the long sweeps instead of the quick size ({FULL_TIME})")
    sizes.add_argument("--quick", action="store_true",
                       help="the quick size, the default")
    reproduce.add_argument("--only", nargs="+", metavar="NAME", type=_experiment,
                           help=f"run only these experiments: {', '.join(EXPERIMENTS)}")
    reproduce.add_argument("--dask", metavar="SCHEDULER",
                           help="run the independent parts (cart-pole recovery rows, box "
                                "Valkyrie pushes, wall systems, MPC comparisons) on a Dask "
                                "cluster: a scheduler address "
                                "such as tcp://host:8786, or 'local' for a cluster of this "
                                "machine's cores (needs pip install '.[dask]')")
    reproduce.set_defaults(run=_reproduce, output_files=(), output_folders=("out",))

    synthesize = commands.add_parser(
        "synthesize", help="synthesize a certified controller for a system file",
        formatter_class=formatter, epilog=_EPILOG,
        description=_wrapped("Read a PWA system from a YAML/JSON file (see pwaqr_drake.fileio), "
                             "synthesize a PL controller, check its certificate, and write the "
                             "result if it is certified (otherwise write nothing and exit "
                             "with status 1)."))
    synthesize.add_argument("system", help="system file (.yaml, .yml or .json)")
    synthesize.add_argument("--method", default="SDP2", help="SDP1..SDP4, SDP1*..SDP4* or "
                            "stabilize (default: SDP2)")
    synthesize.add_argument(VECTOR_OPTIONS[0], type=_vector, help=_x0_help())
    synthesize.add_argument("--solver", help="clarabel (default: the PyPI build), drake-clarabel, "
                            "scs, csdp or mosek")
    synthesize.add_argument("--out", default="result.npz",
                            help="result file; its folder must exist (default: result.npz)")
    synthesize.set_defaults(run=_synthesize, output_files=("out",), output_folders=())

    simulate = commands.add_parser(
        "simulate", help="simulate a saved controller on its system",
        formatter_class=formatter, epilog=_EPILOG,
        description=_wrapped("Simulate the closed loop of a saved result from --x0; print the "
                             "cost, the certified bound and the modes visited."))
    simulate.add_argument("system", help="system file")
    simulate.add_argument("result", help="result file written by 'synthesize'")
    simulate.add_argument(VECTOR_OPTIONS[0], type=_vector, required=True,
                          help="initial state, e.g. --x0 -4,-5 or --x0=-4,-5")
    simulate.add_argument("--steps", type=int, default=200, help="steps (default: 200)")
    simulate.add_argument("--plot", type=_image_path, help="write a PNG of the states, inputs and modes (until the "
                          "motion settles); its folder must exist")
    simulate.set_defaults(run=_simulate, output_files=("plot",), output_folders=())
    return parser


def _check_outputs(args):
    """Every output path of the command writable, before any work (FileAccessError)."""
    from .fileio import check_writable, check_writable_folder

    for option in args.output_files:
        if getattr(args, option) is not None:
            check_writable(getattr(args, option), f"--{option} file")
    for option in args.output_folders:
        check_writable_folder(getattr(args, option), f"--{option} folder")


def _fail(status, message):
    print(f"pwaqr-drake: {message}", file=sys.stderr)
    sys.exit(status)


def main(argv=None) -> int:
    """Entry point of the console script; returns or exits with a status of
    :data:`EXIT_STATUS`, a user error as one line on stderr.

    Parameters
    ----------
    argv : sequence of str, optional
    """
    from .errors import PwaqrValueError
    from .fileio import FileAccessError
    from .reproduce import ReproductionInterrupted

    parser = build_parser()
    args = parser.parse_args(_attach_negative_vectors(sys.argv[1:] if argv is None else argv))
    try:
        _check_outputs(args)
        return args.run(args)
    except (FileAccessError, OSError) as error:
        _fail(3, f"error: {error}")
    except PwaqrValueError as error:
        _fail(2, f"error: {error}")
    except ReproductionInterrupted as stop:
        _fail(130, f"interrupted during {stop.experiment}; wrote the partial report of "
                   f"{len(stop.finished)} finished experiment(s) to {stop.out_dir}/report.md")
    except KeyboardInterrupt:
        _fail(130, "interrupted")


if __name__ == "__main__":
    sys.exit(main())
