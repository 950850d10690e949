"""Hostile input: every bad spec, YAML document and gains file is one line on stderr and exit 2.

Mutants are generated from the bundled examples and the JSON Schema of specs: every field the schema
knows (present in the example or not) gets text, a mapping, NaN, inf and (where the schema says it
cannot be negative) a negative; every mapping gets an unknown key; every required key is deleted;
every list is shortened. Mutants run in-process through ``servosynth.cli.main`` (fast); a handful run
through the real subprocess, and every command is shown to refuse them the same way.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from servosynth import cli, methods
from servosynth.spec import schema as _schema
from servosynth.spec_base import key_path
from tests.support import BUNDLED_EXAMPLES, LINEAR_EXAMPLES, example_data, run_cli

schema = cache(_schema)
EXAMPLES = BUNDLED_EXAMPLES + LINEAR_EXAMPLES + ("kim_robust",)
UNKNOWN = "zz_unknown"
TOP_LEVEL = set(schema()["properties"]) | {UNKNOWN}


# -- the schema, walked beside an example ---------------------------------------------------------


def _resolve(s):
    defs = schema().get("$defs", {})
    while isinstance(s, dict) and "$ref" in s:
        s = defs[s["$ref"].split("/")[-1]]
    return s if isinstance(s, dict) else {}


def _options(s) -> list[dict]:
    s = _resolve(s)
    for k in ("anyOf", "oneOf"):
        if k in s:
            return [o for q in s[k] for o in _options(q)]
    return [s]


def _free_text(s) -> bool:
    return any(o.get("type") == "string" and "enum" not in o and "const" not in o for o in _options(s))


def _takes_mapping(s) -> bool:
    return any(o.get("type") == "object" or "properties" in o or not o for o in _options(s))


def _non_negative(s) -> bool:
    nums = [o for o in _options(s) if o.get("type") in ("number", "integer")]
    return bool(nums) and all(o.get("minimum", -1) >= 0 or o.get("exclusiveMinimum", -1) >= 0 for o in nums)


def _integer(s) -> bool:
    return any(o.get("type") == "integer" for o in _options(s))


def _object_of(s, value, kind):
    """The object schema that ``value`` (a mapping) is validated against."""
    objs = [o for o in _options(s) if o.get("type") == "object" or "properties" in o]
    for o in objs:
        tag = o.get("properties", {}).get("model") or o.get("properties", {}).get("kind")
        if tag is not None and tag.get("const") in (value.get("model"), value.get("kind")):
            return o
    papers = [o for o in objs if o.get("title") == methods.get(kind).Paper.__name__]
    return papers[0] if papers else (objs[0] if objs else None)


def _items(s, i, value):
    for o in _options(s):
        if o.get("type") != "array":
            continue
        if "prefixItems" in o and i < len(o["prefixItems"]):
            return o["prefixItems"][i]
        its = o.get("items")
        if its is not None and isinstance(value, list) == any(
            q.get("type") == "array" for q in _options(its)
        ):
            return its
    return {}


@cache
def leaves(name: str) -> list[tuple[tuple, dict, object]]:
    """(path, schema, current value or None) of every field and list entry of an example."""
    data = example_data(name)
    kind = data["method"]["kind"]
    out = []

    def walk(value, s, path):
        if isinstance(value, dict):
            obj = _object_of(s, value, kind)
            if obj is None:
                return
            props, extra = obj.get("properties", {}), obj.get("additionalProperties")
            for k in list(props) + [k for k in value if k not in props]:
                sub = props.get(k, extra if isinstance(extra, dict) else {})
                out.append((path + (k,), sub, value.get(k)))
                if k in value:
                    walk(value[k], sub, path + (k,))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                sub = _items(s, i, v)
                out.append((path + (i,), sub, v))
                walk(v, sub, path + (i,))

    walk(data, schema(), ())
    return out


@cache
def mappings(name: str) -> list[tuple[tuple, dict]]:
    """(path, object schema) of every mapping in an example."""
    data = example_data(name)
    kind = data["method"]["kind"]
    out = [((), schema())]
    for path, s, v in leaves(name):
        if isinstance(v, dict) and _object_of(s, v, kind) is not None:
            out.append((path, _object_of(s, v, kind)))
    return out


# -- mutants --------------------------------------------------------------------------------------


def dotted(path: tuple) -> str:
    out = ""
    for p in path:
        out = key_path(out, p)
    return out


@dataclass(frozen=True)
class Mutant:
    example: str
    path: tuple
    kind: str
    value: object = None
    strict: bool = True
    """The spec must be refused (others may be valid: a negative matrix entry, a shorter list)."""

    @property
    def field(self) -> str:
        return dotted(self.path + ((UNKNOWN,) if self.kind == "unknown_key" else ()))

    def apply(self, data: dict) -> dict:
        node = data
        steps = self.path if self.kind == "unknown_key" else self.path[:-1]
        for p in steps:
            node = node[p]
        if self.kind == "unknown_key":
            node[UNKNOWN] = 1
        elif self.kind == "delete":
            del node[self.path[-1]]
        else:
            node[self.path[-1]] = copy.deepcopy(self.value)
        return data

    def data(self) -> dict:
        return self.apply(example_data(self.example))


def value_mutants(name, path, s, value):
    if not _free_text(s):
        yield Mutant(name, path, "text", "not-a-number")
    if not _takes_mapping(s):
        yield Mutant(name, path, "mapping", {"x": 1})
    yield Mutant(name, path, "nan", math.nan)
    yield Mutant(name, path, "inf", math.inf)
    if isinstance(value, bool) or not (value is None or isinstance(value, int | float)):
        return
    if value is not None or _non_negative(s):
        neg = -abs(value) - 1 if value is not None else (-2 if _integer(s) else -1.5)
        yield Mutant(name, path, "negative", neg, strict=_non_negative(s))


@cache
def mutants(name: str) -> tuple[Mutant, ...]:
    out = []
    data = example_data(name)
    for path, obj in mappings(name):
        out.append(Mutant(name, path, "unknown_key"))
        node = data
        for p in path:
            node = node[p]
        out += [Mutant(name, path + (r,), "delete") for r in obj.get("required", []) if r in node]
    for path, s, value in leaves(name):
        out += value_mutants(name, path, s, value)
        if isinstance(value, list) and value:
            out.append(Mutant(name, path, "shorten", value[:-1], strict=False))
    return tuple(out)


# -- running the command line in-process ----------------------------------------------------------


def main(*argv) -> tuple[int, list[str]]:
    """``servosynth ARGV`` in this process: (exit code, non-empty stderr lines)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, [ln for ln in err.getvalue().splitlines() if ln.strip()]


_KEY = r"""\[(?:\d+|'(?:[^'\\]|\\.)*'|"(?:[^"\\]|\\.)*")\]"""  # [3], ['a key'], ["it's"]


def field_of(line: str, source) -> str:
    """The field an error line names: ``servosynth: error: <source>: <field>: <problem>``."""
    head = f"servosynth: error: {source}: "
    assert line.startswith(head), line
    m = re.match(rf"((?:[A-Za-z_]\w*|{_KEY})(?:{_KEY}|\.[A-Za-z_]\w*)*): \S", line[len(head) :])
    assert m, f"no field named: {line}"
    return m.group(1)


def assert_refused(rc, lines, source, field=None):
    assert rc == 2, lines
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    named = field_of(lines[0], source)
    if field is None:
        assert named.startswith(tuple(TOP_LEVEL)), lines[0]
    else:
        assert named == field or named.startswith((field + ".", field + "[")) or field in lines[0], (
            field,
            lines[0],
        )


def write(tmp: Path, data, name="spec.yaml") -> Path:
    p = tmp / name
    p.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
    return p


# -- every mutant of every example ---------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", EXAMPLES)
def test_every_mutant_gets_one_line_naming_its_field(name, tmp_path):
    ms = mutants(name)
    kinds = {m.kind for m in ms}
    assert {"text", "mapping", "nan", "inf", "negative", "unknown_key", "delete", "shorten"} <= kinds
    accepted = []
    for m in ms:
        spec = write(tmp_path, m.data())
        rc, lines = main("check", spec)
        if m.strict:
            assert_refused(rc, lines, spec, m.field)
        elif rc == 0:
            accepted.append(m.field)
        else:
            assert_refused(rc, lines, spec)
    # what a valid spec may hold (a negative matrix entry or joint angle, fewer friction elements)
    assert all(not any(k in f for k in ("sample_time", "R", "gamma", "durations")) for f in accepted)


def test_mutant_counts_cover_every_example_and_the_paper_section():
    counts = {name: sum(m.strict for m in mutants(name)) for name in EXAMPLES}
    assert min(counts.values()) > 100, counts
    for name in BUNDLED_EXAMPLES:
        assert any(m.path[:1] == ("paper",) for m in mutants(name)), name
    fields = {m.field for m in mutants("kim_flexible_joint")}
    assert "paper.table1.L1.describing_function.omega" in fields


# -- property-based: hostile values, several at once, through every command ---------------------

HOSTILE_NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf])


def hostile_value(s):
    """A value no field of schema ``s`` accepts."""
    options = [HOSTILE_NUMBERS, st.lists(HOSTILE_NUMBERS, min_size=1, max_size=3)]
    if not _free_text(s):
        options.append(st.text(min_size=1, max_size=12).map(lambda t: "x" + t))
    if not _takes_mapping(s):
        options.append(
            st.dictionaries(st.text(min_size=1, max_size=6), st.integers(), min_size=1, max_size=2)
        )
    return st.one_of(options)


@dataclass(frozen=True)
class NewKey(Mutant):
    key: str = UNKNOWN

    @property
    def field(self) -> str:
        return dotted(self.path + (self.key,))

    def apply(self, data: dict) -> dict:
        node = data
        for p in self.path:
            node = node[p]
        node[self.key] = self.value
        return data


# keys YAML keeps as written (it folds line breaks such as U+0085 when it reads them back)
KEYS = st.text(
    st.characters(codec="utf-8", exclude_categories=("Cs", "Cc", "Zl", "Zp")), min_size=1, max_size=10
)


@st.composite
def hostile_specs(draw):
    """A hostile value at any field of an example, or a key of any name no mapping there knows."""
    name = draw(st.sampled_from(EXAMPLES))
    if draw(st.booleans()):
        fields = leaves(name)
        path, s, _ = fields[draw(st.integers(0, len(fields) - 1))]
        return Mutant(name, path, "hostile", draw(hostile_value(s)))
    maps = mappings(name)
    path, obj = maps[draw(st.integers(0, len(maps) - 1))]
    node = example_data(name)
    for p in path:
        node = node[p]
    known = set(obj.get("properties", {})) | set(node)
    key = draw(KEYS.filter(lambda k: k not in known and k != "<<"))
    return NewKey(name, path, "new_key", draw(st.one_of(st.integers(), st.text(max_size=5))), key=key)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("hostile")


_EXPLORE = os.environ.get("SERVOSYNTH_FUZZ")


def fuzz(n: int):
    """Hypothesis settings: ``n`` fixed examples in CI; ``SERVOSYNTH_FUZZ=5000`` explores afresh."""
    return settings(
        max_examples=int(_EXPLORE) if _EXPLORE else n,
        derandomize=not _EXPLORE,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )


@pytest.mark.slow
@fuzz(120)
@given(m=hostile_specs())
def test_property_hostile_value_anywhere(work, m):
    spec = write(work, m.data())
    rc, lines = main("check", spec)
    assert_refused(rc, lines, spec, m.field)


@pytest.mark.slow
@fuzz(120)
@given(data=st.data())
def test_property_several_mutations_at_once(work, data):
    """Two to four mutations together: one line, naming one of the mutated fields."""
    name = data.draw(st.sampled_from(EXAMPLES))
    strict = [m for m in mutants(name) if m.strict]
    chosen = data.draw(st.lists(st.integers(0, len(strict) - 1), min_size=2, max_size=4, unique=True))
    doc = example_data(name)
    applied = []
    for m in (strict[i] for i in chosen):
        try:
            m.apply(doc)
            applied.append(m)
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed its place
            pass
    if not applied:
        return
    spec = write(work, doc)
    rc, lines = main("check", spec)
    assert rc == 2 and len(lines) == 1, lines
    named = field_of(lines[0], spec)
    # the first problem found is one of the mutated fields, or a cross-field check over one of them
    assert any(
        named.startswith(m.field.split("[")[0]) or m.field.startswith(named) or m.field in lines[0]
        for m in applied
    ), (lines[0], [m.field for m in applied])


def _gains_file(tmp: Path, name: str) -> Path:
    from servosynth.spec import parse_spec

    spec = parse_spec(example_data(name))
    p = tmp / f"{name}.gains.json"
    p.write_text(json.dumps({"gains": dict.fromkeys(methods.get(spec.method.kind).gain_names(spec), 1.0)}))
    return p


def _command(cmd: str, spec: Path, gains: Path, tmp: Path) -> list:
    data = Path(__file__).parents[2] / "examples" / "discrepancy" / "run.csv"
    return {
        "check": ["check", spec],
        "synth": ["synth", spec, "--out", tmp / "out.json"],
        "verify": ["verify", spec, "--gains", gains, "--out", tmp / "out.json"],
        "tune-limit-cycle": ["tune-limit-cycle", spec, "--gains", gains, "--out", tmp / "out.json"],
        "report": ["report", spec, "--quick", "--gains", gains, "--out", tmp / "out.html"],
        "sweep": ["sweep", spec, "--gains", gains, "--vary", "friction_scale=0.5:1:2", "--out", tmp / "o.pq"],
        "diagnose": ["diagnose", spec, "--gains", gains, "--data", data, "--out", tmp / "out.json"],
    }[cmd]


COMMANDS = ("check", "synth", "verify", "tune-limit-cycle", "report", "sweep", "diagnose")


@pytest.mark.slow
@fuzz(60)
@given(data=st.data())
def test_property_every_command_refuses_a_mutant_before_computing(work, data):
    name = data.draw(st.sampled_from(EXAMPLES))
    strict = [m for m in mutants(name) if m.strict]
    m = strict[data.draw(st.integers(0, len(strict) - 1))]
    cmd = data.draw(st.sampled_from(COMMANDS))
    out = work / "cmd"
    out.mkdir(exist_ok=True)
    spec = write(out, m.data())
    before = spec.read_bytes()
    rc, lines = main(*_command(cmd, spec, _gains_file(work, name), out))
    assert_refused(rc, lines, spec, m.field)
    assert spec.read_bytes() == before
    assert not any(p.name.startswith("out") or p.suffix == ".pq" for p in out.iterdir())


@pytest.mark.slow
def test_a_handful_through_the_real_subprocess(tmp_path):
    """One mutant of each kind per bundled example, as a user runs them (exit code and stderr)."""
    seen, picked = set(), []
    for name in EXAMPLES:
        for m in mutants(name):
            if m.strict and (name, m.kind) not in seen:
                seen.add((name, m.kind))
                picked.append(m)
    for i, m in enumerate(picked[::3]):
        spec = write(tmp_path, m.data(), f"m{i}.yaml")
        res = run_cli("check" if i % 2 else "synth", spec)
        assert_refused(res.returncode, [ln for ln in res.stderr.splitlines() if ln.strip()], spec, m.field)


# -- wording of the reported cases ----------------------------------------------------------------


@pytest.mark.parametrize(
    "name, mutate, line",
    [
        (
            "kim_flexible_joint",
            lambda d: d["method"].update(R=math.nan),
            "method.R: must be a finite number, got nan",
        ),
        ("two_mass_drive", lambda d: d["plant"]["A"][2].pop(), "plant.A: rows must have equal length"),
        ("dc_motor_servo", lambda d: d["plant"].update(C=[0, 0]), "plant.C: is zero"),
        ("dc_motor_servo", lambda d: d["plant"].update(B=[[0, 1], [2, 3]]), "plant.B: must have 2 entries"),
        (
            "kim_flexible_joint",
            lambda d: d["method"].update(Q=[10, 0, "x", 0, 1, 1]),
            "method.Q[2]: must be a number",
        ),
        (
            "kim_flexible_joint",
            lambda d: d["paper"]["table1"]["L1"]["describing_function"].update(omega="fast"),
            "paper.table1.L1.describing_function.omega: must be a number, got 'fast'",
        ),
        ("kim_flexible_joint", lambda d: d["paper"]["gains"].update(K9=1.0), "paper.gains.K9: not a gain"),
        (
            "kim_flexible_joint",
            lambda d: d["plant"].update(parameters={"Jx": 1}),
            "plant.parameters.Jx: unknown",
        ),
        (
            "kim_flexible_joint",
            lambda d: d.update(verification={"computational_delay": 0.05}),
            "verification.computational_delay: must be below sample_time",
        ),
        (
            "kang_scara",
            lambda d: d["method"].update(computational_delay=0.01),
            "method.computational_delay: must be below sample_time",
        ),
        (
            "kang_scara",
            lambda d: d["method"]["task"]["durations"].pop(),
            "method.task.durations: one per move",
        ),
        ("kang_scara", lambda d: d["method"]["task"]["waypoints"][1].append(0.0), "method.task.waypoints[1]"),
        (
            "kang_scara",
            lambda d: d["plant"].update(payload_range=[3, 1]),
            "plant.payload_range: must be (lo, hi)",
        ),
        (
            "kang_scara",
            lambda d: d["method"].update(Q=[1, 1, -1, 1]),
            "method.Q: must be positive semidefinite",
        ),
        (
            "nikolic_rzryry",
            lambda d: d["plant"].update(start_pose=[0, math.nan, 0]),
            "plant.start_pose[1]: must be",
        ),
        (
            "nikolic_rzryry",
            lambda d: d["paper"]["pdf"]["K_I"].append(1.0),
            "paper.pdf.K_I: must have at most 4",
        ),
        (
            "two_mass_drive",
            lambda d: d["plant"]["friction"][0]["column"].__setitem__(1, -500.0),
            "plant.friction[0].column: entry 1 (the velocity_index) must be positive",
        ),
        ("dc_motor_servo", lambda d: d["method"].update(h=1000), "method.h: the delay line holds"),
        (
            "kim_flexible_joint",
            lambda d: d["paper"]["eq5"]["Phi"][1].pop(),
            "paper.eq5.Phi: rows must have equal length",
        ),
        ("kim_flexible_joint", lambda d: d["paper"]["eq5"]["Gamma"].pop(), "paper.eq5.Gamma: must have 4"),
        (
            "kang_scara",
            lambda d: d.update(verification={"saturation": 5.0}),
            "verification.saturation: method robust_deterministic does not read",
        ),
        (
            "nikolic_rzryry",
            lambda d: d.update(sample_time=0.001),
            "sample_time: method pid_pdf is continuous",
        ),
        (
            "dc_motor_servo",
            lambda d: d["plant"].update(model="lineer"),
            "plant.model: unknown model 'lineer'",
        ),
    ],
)
def test_messages_a_user_understands(name, mutate, line, tmp_path):
    data = example_data(name)
    mutate(data)
    spec = write(tmp_path, data)
    rc, lines = main("check", spec)
    assert rc == 2 and len(lines) == 1, lines
    assert f"{spec}: {line}" in lines[0], lines[0]
    assert "Input should" not in lines[0] and "inhomogeneous" not in lines[0]


def test_a_sample_time_that_aliases_a_plant_mode_warns_but_passes(tmp_path):
    data = example_data("two_mass_drive")
    data["sample_time"] = 0.01  # resonance 353 rad/s above pi/T = 314 rad/s
    spec = write(tmp_path, data)
    rc, lines = main("check", spec)
    assert rc == 0
    assert len(lines) == 1 and lines[0].startswith(f"servosynth: warning: {spec}: sample_time:"), lines
    assert "Nyquist" in lines[0]
    for name in EXAMPLES:  # the bundled sample times do not warn
        assert main("check", write(tmp_path, example_data(name))) == (0, [])


# -- YAML documents -------------------------------------------------------------------------------

NESTED = "plant: " + "[" * 10_000 + "]" * 10_000 + "\n"
ALIASES = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 10)}]\n" for p, c in zip("abcdef", "bcdefg", strict=True)
)


@pytest.mark.parametrize(
    "text, words",
    [
        (NESTED, "nested deeper than 64 levels"),
        ("".join("  " * i + f"k{i}:\n" for i in range(100)) + "  " * 100 + "v: 1\n", "nested deeper"),
        (ALIASES, "once its aliases are expanded"),
        ("sample_time: 0.05\nsample_time: 0.1\n", "key 'sample_time' appears twice"),
        ("name: " + "x" * (1 << 21) + "\n", "a spec is at most"),
        ("plant: {model: linear\n", "YAML syntax error at line"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("? [1, 2]\n: 3\n", "YAML syntax error"),
        ("", "empty spec"),
        (b"\xff\xfe\x00\x01", "cannot read"),
    ],
)
def test_yaml_documents_are_bounded(text, words, tmp_path):
    spec = tmp_path / "doc.yaml"
    if isinstance(text, bytes):
        spec.write_bytes(text)
    else:
        spec.write_text(text)
    rc, lines = main("check", spec)
    assert rc == 2 and len(lines) == 1 and words in lines[0], lines


def test_deep_yaml_through_the_subprocess(tmp_path):
    spec = tmp_path / "deep.yaml"
    spec.write_text(NESTED)
    res = run_cli("synth", spec)
    assert res.returncode == 2 and "nested deeper" in res.stderr and "Traceback" not in res.stderr


# -- gains files ----------------------------------------------------------------------------------

GAINS_EXAMPLES = ("kim_flexible_joint", "dc_motor_servo", "kang_scara", "nikolic_rzryry")


@cache
def gain_names(name: str) -> tuple[str, ...]:
    from servosynth.spec import parse_spec

    spec = parse_spec(example_data(name))
    return methods.get(spec.method.kind).gain_names(spec)


BAD_GAIN = st.one_of(
    HOSTILE_NUMBERS,
    st.just(10**400),
    st.text(max_size=8),
    st.none(),
    st.booleans(),
    st.lists(st.floats(), max_size=2),
    st.dictionaries(st.text(max_size=3), st.floats(), max_size=1),
)


@st.composite
def bad_gains_texts(draw):
    """(example, JSON text) of a gains file that is wrong in at least one way."""
    name = draw(st.sampled_from(GAINS_EXAMPLES))
    names = gain_names(name)
    gains = dict.fromkeys(names, 0.5)
    kind = draw(
        st.sampled_from(("bad value", "extra", "missing", "foreign", "not an object", "broken", "duplicate"))
    )
    if kind == "bad value":
        for k in draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True)):
            gains[k] = draw(BAD_GAIN)
    elif kind == "extra":
        gains[draw(st.text(min_size=1, max_size=6).filter(lambda k: k not in names))] = 1.0
    elif kind == "missing":
        for k in draw(st.lists(st.sampled_from(names), min_size=1, max_size=len(names), unique=True)):
            del gains[k]
    elif kind == "foreign":
        other = draw(st.sampled_from([n for n in GAINS_EXAMPLES if gain_names(n) != names]))
        gains = dict.fromkeys(gain_names(other), 0.5)
    if kind == "not an object":
        doc = draw(st.sampled_from([[1, 2], 3.0, "gains", None, {"gains": [0.5]}, {"gains": None}, {}]))
        return name, json.dumps(doc)
    text = json.dumps({"method": "x", "gains": gains})
    if kind == "broken":
        return name, text[: draw(st.integers(0, len(text) - 1))]
    if kind == "duplicate":
        k = json.dumps(names[0])
        return name, text.replace(f"{k}: 0.5", f"{k}: 0.5, {k}: 0.7", 1)
    return name, text


@pytest.mark.slow
@fuzz(150)
@given(case=bad_gains_texts())
def test_property_bad_gains_files_are_refused_by_verify(work, case):
    name, text = case
    d = work / "gains"
    d.mkdir(exist_ok=True)
    spec = write(d, example_data(name), f"{name}.yaml")
    gains = d / "gains.json"
    gains.write_text(text)
    out = d / "verify.json"
    rc, lines = main("verify", spec, "--gains", gains, "--out", out)
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"servosynth: error: {gains}"), lines[0]
    assert gains.read_text() == text and not out.exists()


@pytest.mark.parametrize("cmd", ("verify", "tune-limit-cycle", "report", "sweep", "diagnose"))
@pytest.mark.parametrize(
    "gains, words",
    [
        ({"K1": 1, "K2": 1, "K3": 1, "K4": 1, "K5": 1, "K6": math.nan}, "gains.K6: must be finite"),
        ({**{f"K{i}": 1 for i in range(1, 7)}, "K9": 1}, "gains.K9: not a gain"),
        ({f"K{i}": 1 for i in range(1, 6)}, "gains: missing K6"),
        ({"K1": 1, "K2": 1, "K3": 1, "K4": 1, "K5": 1, "K6": "1"}, "gains.K6: must be a number"),
    ],
)
def test_every_command_refuses_a_bad_gains_file(cmd, gains, words, tmp_path):
    spec = write(tmp_path, example_data("kim_flexible_joint"))
    g = tmp_path / "gains.json"
    g.write_text(json.dumps({"gains": gains}))
    rc, lines = main(*_command(cmd, spec, g, tmp_path))
    assert rc == 2 and len(lines) == 1 and words in lines[0], lines
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("out") or p.suffix == ".pq"]


def test_a_nan_gain_through_the_subprocess_is_exit_2_not_lapack(tmp_path):
    g = tmp_path / "gains.json"
    g.write_text('{"gains": {"K1": NaN, "K2": 1, "K3": 1, "K4": 1, "K5": 1, "K6": 1}}')
    spec = Path(__file__).parents[2] / "examples" / "kim_flexible_joint.yaml"
    res = run_cli("verify", spec, "--gains", g)
    assert res.returncode == 2 and "gains.K1: must be finite" in res.stderr and "DLASCL" not in res.stderr


@pytest.mark.parametrize(
    "argv, words",
    [
        (["verify"], "the following arguments are required"),
        (["sweep", "x.yaml", "--workers", "two"], "invalid int value: 'two'"),
        (["synthesise"], "invalid choice: 'synthesise'"),
    ],
)
def test_command_line_mistakes_are_one_line_too(argv, words):
    rc, lines = main(*argv)
    assert rc == 2 and len(lines) == 1 and words in lines[0], lines
