"""The ``pga-casadi`` command: export the inverse dynamics as C, or describe a robot.

::

    pga-casadi export --robot panda --order 2 --out build/ [--jacobians] [--no-compile]
    pga-casadi export --urdf arm.urdf --lock finger1 finger2 --order 1 --out build/
    pga-casadi export --robot panda --order 2 --parameters inertia,payload --out build/
    pga-casadi export --robot panda --order 2 --regressor --out build/
    pga-casadi info --robot panda

Other packages add subcommands through the entry point group ``pga_casadi.commands``: an entry
``name = "module:main"`` makes ``pga-casadi name ARGS`` call ``main(ARGS)`` (a list of strings,
returning the exit status). The planner declares ``study`` this way (:mod:`ocp.study.cli`),
so this module imports nothing of it; ``pga-casadi study --help`` lists its subcommands and
options.

Bad arguments print one line and exit with status 2 (argparse's convention); a failing C
compiler prints its command and output and exits with status 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points

from .codegen import OPTIMIZATION_LEVELS, CompilerError, export_c
from .dynamics import MAX_ORDER, inverse_dynamics
from .model import RobotModel
from .opcount import count
from .validation import check_order

#: the entry point group of the subcommands other packages add
COMMANDS_GROUP = "pga_casadi.commands"


def plugin_commands() -> dict[str, Callable[[list[str]], int]]:
    """The subcommands declared in the entry point group :data:`COMMANDS_GROUP`, by name
    (each loaded only when called; the first declaration of a name wins)."""
    commands: dict = {}
    for ep in entry_points(group=COMMANDS_GROUP):
        commands.setdefault(ep.name, ep)
    return {name: (lambda argv, ep=ep: ep.load()(argv)) for name, ep in commands.items()}


class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line ``pga-casadi: error: ...`` (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _order(text: str) -> int:
    try:
        return check_order(int(text), MAX_ORDER)
    except ValueError as exc:  # int() or check_order; argparse prints the message
        message = str(exc) if "order" in str(exc) else f"order must be an integer, got {text!r}"
        raise argparse.ArgumentTypeError(message) from None


def _add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--robot", metavar="NAME", help="example-robot-data robot, e.g. panda")
    source.add_argument("--urdf", metavar="PATH", help="URDF file of a serial robot")
    parser.add_argument(
        "--lock", metavar="JOINT", nargs="+", default=None,
        help="joints to lock at 0 (default for --robot panda: the two fingers)",
    )


def build_parser(plugins: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser of ``export`` and ``info``; ``plugins`` names the entry-point subcommands
    (listed in the help, parsed by their own ``main``)."""
    parser = _Parser(
        prog="pga-casadi",
        description="High-order inverse dynamics of serial robots in PGA: C export and info.",
    )
    names = ",".join(["export", "info", *plugins])
    commands = parser.add_subparsers(dest="command", required=True, metavar=f"{{{names}}}")

    export = commands.add_parser(
        "export", help="write C source, header, README and lib<name>.so",
        description="Export tau, tau', ..., tau^(K) as C code (and a shared library).",
    )
    _add_robot_arguments(export)
    export.add_argument("--order", type=_order, required=True, metavar="K",
                        help=f"derivative order of tau, 0..{MAX_ORDER}")
    export.add_argument("--out", required=True, metavar="DIR", help="output directory")
    export.add_argument("--name", default=None,
                        help="C function name (default: <robot>_inverse_dynamics)")
    export.add_argument("--jacobians", action="store_true",
                        help="also export <name>_jac: every output's Jacobian w.r.t. every input")
    export.add_argument("--no-compile", dest="compile", action="store_false",
                        help="write the sources only")
    export.add_argument("--opt-level", default="3", choices=[o[2:] for o in OPTIMIZATION_LEVELS],
                        help="optimisation level of the library build, cc -O<LEVEL> (default 3;"
                             " 0 compiles large models much faster: docs/export-to-c.md)")
    export.add_argument("--compiler", "--cc", dest="compiler", default=None, metavar="COMMAND",
                        help="C compiler command, may carry flags (default: $CC or cc)")
    export.add_argument("--split", action="store_true",
                        help="one C function per link and pass: long chains compile in seconds"
                             " at -O3, at some cost per call (docs/export-to-c.md)")

    export.add_argument("--parameters", default=None, metavar="LIST",
                        help="comma-separated run-time inputs of the C function: inertia (pi, 10n),"
                             " payload (10), gravity (3), armature (n); e.g. inertia,payload")
    export.add_argument("--payload-frame", default=None, metavar="FRAME",
                        help="frame the payload is fixed to (default: the last link's frame)")
    export.add_argument("--regressor", action="store_true",
                        help="export the regressor Y, dY, ... of tau instead (tau^(j) = Y^(j) pi)")

    info = commands.add_parser(
        "info", help="joints, types, lines L_i^0, masses, instruction counts",
        description="Describe a robot: joints, lines L_i^0, masses and the size of its model.",
    )
    _add_robot_arguments(info)
    info.add_argument("--order", type=_order, default=2, metavar="K",
                      help="count instructions for orders 0..K (default 2)")
    for name in plugins:
        commands.add_parser(name, help=f"see pga-casadi {name} --help", add_help=False)
    return parser


def _load(args, parser) -> RobotModel:
    try:
        if args.robot is not None:
            return RobotModel.from_example_robot_data(args.robot, locked_joints=args.lock)
        return RobotModel.from_urdf(args.urdf, locked_joints=args.lock or ())
    except (ValueError, OSError) as exc:
        parser.error(" ".join(str(exc).split()))  # exits with status 2
    raise AssertionError("unreachable")


def _info(args, parser) -> int:
    robot = _load(args, parser)
    print(robot.summary())
    print("\ninverse dynamics (casadi SX after cse): order, instructions, operations")
    for order in range(args.order + 1):
        fun = inverse_dynamics(robot, order)
        ops = count(fun)
        detail = ", ".join(f"{ops[k]} {k}" for k in ("mul", "add", "neg", "trig", "other") if ops[k])
        print(f"  order {order}: {fun.n_instructions():7d} instructions ({detail})")
    return 0


def _export(args, parser) -> int:
    robot = _load(args, parser)
    what = "regressor" if args.regressor else "inverse_dynamics"
    name = args.name or f"{_identifier(robot.name)}_{what}"
    try:
        result = export_c(
            robot, args.out, name=name, order=args.order, jacobians=args.jacobians,
            compile=args.compile, compiler=args.compiler, optimization=f"-O{args.opt_level}",
            split=args.split, parameters=args.parameters, payload_frame=args.payload_frame,
            regressor=args.regressor,
        )
    except CompilerError as exc:
        print(f"pga-casadi: compiler error: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        parser.error(str(exc))
    for path in (result.source, result.header, result.readme, result.library):
        if path is not None:
            print(path)
    for fn, sz in result.sizes.items():
        print(f"{fn}: sz_arg={sz.sz_arg} sz_res={sz.sz_res} sz_iw={sz.sz_iw} sz_w={sz.sz_w}")
    timing = f"code generation {result.codegen_seconds:.2f} s"
    if result.compile_seconds is not None:
        timing += f", compile (-O{args.opt_level}) {result.compile_seconds:.2f} s"
    print(timing)
    return 0


def _identifier(text: str) -> str:
    out = "".join(c if c.isalnum() else "_" for c in text).strip("_") or "robot"
    return out if out[0].isalpha() else "robot_" + out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pga-casadi``; returns the exit status (2 for bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    plugins = plugin_commands()
    if argv[:1] and argv[0] in plugins and argv[0] not in ("export", "info"):
        return plugins[argv[0]](argv[1:])
    parser = build_parser(sorted(plugins))
    try:
        args = parser.parse_args(argv)
        return _info(args, parser) if args.command == "info" else _export(args, parser)
    except SystemExit as exc:  # argparse exits; return its status for main(argv) callers
        return int(exc.code or 0)


if __name__ == "__main__":
    sys.exit(main())
