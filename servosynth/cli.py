"""The ``servosynth`` command line: thin wrappers that load a spec, call a method, write JSON."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from servosynth import __version__
from servosynth.errors import DesignFailure, InputError
from servosynth.io import check_output_path, load_json, write_json


def _method(spec):
    from servosynth import methods

    return methods.module_for(spec.method.kind)


def _load(path):
    from servosynth.spec import load_spec

    return load_spec(path)


def _write(out, result, inputs):
    if out:
        check_output_path(out, inputs)
        write_json(out, result)


def cmd_schema(args) -> int:
    from servosynth.spec import schema

    print(json.dumps(schema(), indent=2))
    return 0


def cmd_check(args) -> int:
    spec = _load(args.spec)
    print(f"{args.spec}: ok (plant {spec.plant.model}, method {spec.method.kind})")
    return 0


def cmd_synth(args) -> int:
    spec = _load(args.spec)
    if args.out:
        check_output_path(args.out, [args.spec])
    mod = _method(spec)
    result = mod.synth(spec)
    result = {"servosynth_version": __version__, "spec": str(args.spec), **result}
    print(mod.summary(result))
    failure = getattr(mod, "failed", lambda r: None)(result)
    _write(args.out, result, [args.spec])
    if failure:
        raise DesignFailure(failure)
    return 0


def _gains(path) -> dict:
    data = load_json(path)
    if "gains" not in data or not isinstance(data["gains"], dict):
        raise InputError(str(path), 'expected a "gains" object (the JSON that synth writes)')
    for k, v in data["gains"].items():
        if not isinstance(v, int | float) or isinstance(v, bool):
            raise InputError(f"{path}: gains.{k}", "must be a number")
    return data


def cmd_verify(args) -> int:
    spec = _load(args.spec)
    gains = _gains(args.gains)
    if args.out:
        check_output_path(args.out, [args.spec, args.gains])
    mod = _method(spec)
    if not hasattr(mod, "verify"):
        raise InputError(str(args.spec), f"method {spec.method.kind!r} has no verify step")
    result = mod.verify(spec, gains)
    result = {"servosynth_version": __version__, "spec": str(args.spec), **result}
    print(mod.verify_summary(result))
    _write(args.out, result, [args.spec, args.gains])
    if not result["passed"]:
        failing = [k for k, r in result.get("requirements", {}).items() if not r.get("pass", True)]
        print("failed requirements: " + (", ".join(failing) or "see above"), file=sys.stderr)
        return 1
    return 0


def cmd_action(args) -> int:
    spec = _load(args.spec)
    gains = _gains(args.gains)
    check_output_path(args.out, [args.spec, args.gains])
    mod = _method(spec)
    actions = getattr(mod, "ACTIONS", {})
    if args.command not in actions:
        raise InputError(str(args.spec), f"method {spec.method.kind!r} has no {args.command} step")
    run, summarise = actions[args.command]
    result = run(spec, gains)
    result = {"servosynth_version": __version__, "spec": str(args.spec), **result}
    print(summarise(result))
    write_json(args.out, result)
    return 0 if result.get("success", True) else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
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
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("verify", help="simulate the real loop and check the requirements")
    s.add_argument("spec", type=Path)
    s.add_argument("--gains", type=Path, required=True, help="JSON written by synth, or {'gains': {...}}")
    s.add_argument("--out", type=Path)
    s.set_defaults(func=cmd_verify)

    s = sub.add_parser("tune-limit-cycle", help="readjust gains to shrink the friction limit cycle")
    s.add_argument("spec", type=Path)
    s.add_argument("--gains", type=Path, required=True)
    s.add_argument("--out", type=Path, required=True)
    s.set_defaults(func=cmd_action)

    from servosynth import report, sweep  # each registers its own subcommand

    report.add_parser(sub)
    sweep.add_parser(sub)

    from servosynth import diagnose  # replay a measured run, name the missing effect

    diagnose.add_parser(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"servosynth: error: {exc}", file=sys.stderr)
        return 2
    except DesignFailure as exc:
        print(f"servosynth: design failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("servosynth: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not bad input: one line, traceback on request
        if os.environ.get("SERVOSYNTH_DEBUG"):
            raise
        print(
            f"servosynth: internal error: {type(exc).__name__}: {exc} "
            "(set SERVOSYNTH_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
