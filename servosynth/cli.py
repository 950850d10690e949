"""The ``servosynth`` command line: thin wrappers that load a spec, ask its method, write JSON.

Exit codes: 0 success; 1 design infeasible, solver stopped early or a requirement failed (the result is
still written with ``--out``); 2 bad input (one line naming the file or field); 3 internal error (a bug:
one line, ``SERVOSYNTH_DEBUG=1`` for the traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import operator
import os
import re
import sys
from pathlib import Path

from servosynth import __version__
from servosynth.errors import DesignFailure, InputError
from servosynth.io import check_output_path, load_design, load_spec_file, write_json
from servosynth.results import Outcome


def _method(spec):
    from servosynth import methods

    return methods.get(spec.method.kind)


def _stamp(args, result: dict) -> dict:
    from servosynth.io import spec_digest

    stamp = {"servosynth_version": __version__, "spec": str(args.spec), "spec_sha256": spec_digest(args.spec)}
    return {**stamp, **result}


def cmd_schema(args) -> int:
    from servosynth.spec import schema

    print(json.dumps(schema(), indent=2))
    return 0


def cmd_check(args) -> int:
    spec = load_spec_file(args.spec)
    print(f"{args.spec}: ok (plant {spec.plant.model}, method {spec.method.kind})")
    return 0


def cmd_synth(args) -> int:
    spec = load_spec_file(args.spec)
    if args.out:
        check_output_path(args.out, [args.spec])
    method = _method(spec)
    spec = _with_synth_options(args, spec, method)
    try:
        design = method.synth(spec)
    except DesignFailure as exc:
        if args.out:  # exit 1 still writes the result: here, what failed and that there is no design
            failed = {
                "method": spec.method.kind,
                "gains": {},
                "outcome": Outcome.INFEASIBLE.value,
                "success": False,
                "failure": one_line(exc),
            }
            write_json(args.out, _stamp(args, failed))
        raise
    print(method.summary(design))
    if args.out:
        write_json(args.out, _stamp(args, design.to_json()))
    if design.failure:
        print(f"servosynth: {design.outcome.value}: {design.failure}", file=sys.stderr)
    return design.outcome.exit_code


def _synth_options() -> dict[str, tuple]:
    """Every registered method's ``synth`` flags: flag -> (the option, the kinds declaring it)."""
    from servosynth import methods

    out: dict[str, tuple] = {}
    for kind, m in methods.methods().items():
        for o in m.synth_options:
            out.setdefault(o.flag, (o, []))[1].append(kind)
    return out


def _within_bounds(model, name: str, value) -> tuple[bool, float, float]:
    """Whether ``value`` meets the bounds pydantic holds the field to, and the bounds (±inf: none)."""
    lo, hi, ok = -math.inf, math.inf, True
    for c in model.model_fields[name].metadata:
        for attr, holds in (("ge", operator.ge), ("gt", operator.gt)):
            if getattr(c, attr, None) is not None:
                lo, ok = getattr(c, attr), ok and holds(value, getattr(c, attr))
        for attr, holds in (("le", operator.le), ("lt", operator.lt)):
            if getattr(c, attr, None) is not None:
                hi, ok = getattr(c, attr), ok and holds(value, getattr(c, attr))
    return ok, lo, hi


def _with_synth_options(args, spec, method):
    """The spec with the ``synth`` flags given applied to its method section (InputError naming the flag)."""
    for flag, (option, _) in _synth_options().items():
        value = getattr(args, option.field, None)
        if value is None:
            continue
        if option.field not in {o.field for o in method.synth_options}:
            raise InputError(flag, f"method {spec.method.kind!r} has no {option.feature}")
        ok, lo, hi = _within_bounds(type(spec.method), option.field, value)
        if not ok:
            raise InputError(flag, f"must be between {lo:g} and {hi:g}, got {value}")
        spec = spec.model_copy(update={"method": spec.method.model_copy(update={option.field: value})})
        try:
            method.check(spec)  # the override bypassed the spec's own validation
        except ValueError as exc:
            raise InputError(flag, str(exc)) from None
    return spec


def cmd_verify(args) -> int:
    spec = load_spec_file(args.spec)
    design = load_design(args.gains, spec, args.spec)
    if args.out:
        check_output_path(args.out, [args.spec, args.gains])
    method = _method(spec)
    result = method.verify(spec, design)
    print(method.verify_summary(result))
    if args.out:
        write_json(args.out, _stamp(args, result.to_json()))
    if not result.passed:
        failing = [k for k, r in result.requirements.items() if not r.passed]
        print("servosynth: requirement failed: " + ", ".join(failing), file=sys.stderr)
    return result.outcome.exit_code


def cmd_command(args) -> int:
    """A command a method declares (:class:`~servosynth.methods.base.Command`)."""
    spec = load_spec_file(args.spec)
    design = load_design(args.gains, spec, args.spec)
    check_output_path(args.out, [args.spec, args.gains])
    method = _method(spec)
    command = next((c for c in method.commands if c.name == args.command), None)
    if command is None:
        raise InputError(str(args.spec), f"method {spec.method.kind!r} has no {args.command} step")
    result = getattr(method, command.run)(spec, design)
    print(getattr(method, command.summary_name)(result))
    write_json(args.out, _stamp(args, result))
    if not result.get("success", True):
        print(
            f"servosynth: {args.command} failed: {result.get('status', 'see the result JSON')}",
            file=sys.stderr,
        )
        return 1
    return 0


def _method_commands() -> list:
    """The registered methods' extra commands, one per name, in registration order."""
    from servosynth import methods

    out = {}
    for m in methods.methods().values():
        for c in m.commands:
            out.setdefault(c.name, c)
    return list(out.values())


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, as every other bad input (exit 2)."""

    def error(self, message):
        self.exit(2, f"servosynth: error: {self.prog}: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The command line: the fixed commands, and the commands and flags the registered methods declare."""
    from servosynth import methods

    p = _Parser(
        prog="servosynth",
        description="Controller synthesis for robot joint servos: synthesise, verify, report.",
    )
    p.add_argument("--version", action="version", version=f"servosynth {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("schema", help="print the JSON Schema of spec files")
    s.set_defaults(func=cmd_schema)

    s = sub.add_parser("check", help="validate a spec without computing")
    s.add_argument("spec", type=Path)
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("synth", help="compute the controller gains of a spec")
    s.add_argument("spec", type=Path)
    s.add_argument("--out", type=Path, help="write the result as JSON to this file")
    for flag, (option, kinds) in _synth_options().items():
        s.add_argument(
            flag,
            type=option.type_in(methods.get(kinds[0]).Spec),
            dest=option.field,
            metavar=option.metavar,
            help=f"{option.help} ({', '.join(kinds)})",
        )
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("verify", help="simulate the real loop and check the requirements")
    s.add_argument("spec", type=Path)
    s.add_argument("--gains", type=Path, required=True, help="JSON written by synth, or {'gains': {...}}")
    s.add_argument("--out", type=Path)
    s.set_defaults(func=cmd_verify)

    for command in _method_commands():
        s = sub.add_parser(command.name, help=command.help)
        s.add_argument("spec", type=Path)
        s.add_argument("--gains", type=Path, required=True)
        s.add_argument("--out", type=Path, required=True)
        s.set_defaults(func=cmd_command)

    from servosynth import diagnose, report, sweep  # each registers its own subcommand

    report.add_parser(sub)
    sweep.add_parser(sub)
    diagnose.add_parser(sub)
    return p


def one_line(text: str) -> str:
    """``text`` on one line: control characters (a newline in a key, say) shown escaped."""
    return re.sub(r"[\x00-\x1f\x7f]", lambda m: repr(m.group())[1:-1], str(text))


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"servosynth: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except DesignFailure as exc:
        print(f"servosynth: design failed: {one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("servosynth: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not bad input: one line, traceback on request
        if os.environ.get("SERVOSYNTH_DEBUG"):
            raise
        print(
            f"servosynth: internal error: {type(exc).__name__}: {one_line(exc)} "
            "(a bug: please report it with the spec; SERVOSYNTH_DEBUG=1 prints the traceback)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
