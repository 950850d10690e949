"""--out of synth, verify, sweep and tune-limit-cycle: written whole or not at all, never on an input.

Runs in this process through :func:`servosynth.cli.main` (the command line's parser and dispatcher),
so that ``os.replace`` can be made to fail as a full disk would. Each command computes on a cheap spec
(one IPOPT start; for tune-limit-cycle a plant whose friction levels are zero, so nothing to tune).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from servosynth.cli import main
from tests.support import example_data

PREVIOUS = "previous result\n"


@pytest.fixture
def inputs(spec_file, tmp_path):
    """(spec, frictionless spec, eq (11) gains file) in ``tmp_path``."""
    data = example_data("kim_flexible_joint")
    data["method"]["n_starts"] = 1
    spec = spec_file(data, "spec.yaml")
    data["plant"]["parameters"] = {"Fm": 0.0, "F": 0.0}
    nofric = spec_file(data, "nofric.yaml")
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"gains": data["paper"]["gains"]}))
    return spec, nofric, gains


def _argv(command: str, spec: Path, nofric: Path, gains: Path, out: Path) -> list[str]:
    if command == "synth":
        return ["synth", str(spec), "--out", str(out)]
    if command == "verify":
        return ["verify", str(spec), "--gains", str(gains), "--out", str(out)]
    if command == "tune-limit-cycle":
        return ["tune-limit-cycle", str(nofric), "--gains", str(gains), "--out", str(out)]
    vary = ["--vary", "friction_scale=1:1:1", "--workers", "1"]
    return ["sweep", str(spec), "--gains", str(gains), *vary, "--out", str(out)]


COMMANDS = ("synth", "verify", "tune-limit-cycle", "sweep")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_failed_write_leaves_the_old_file_and_no_temp_file(command, inputs, tmp_path, monkeypatch, capsys):
    spec, nofric, gains = inputs
    out = tmp_path / ("out.parquet" if command == "sweep" else "out.json")
    out.write_text(PREVIOUS)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full_disk(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    rc = main(_argv(command, spec, nofric, gains, out))
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("servosynth: error")]
    # not a bug of ours (exit 3) but the output path failing: one line naming it, exit 2
    assert rc == 2
    assert err == [f"servosynth: error: {out}: cannot write: No space left on device"]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no partial, no temp file


@pytest.mark.parametrize("command", COMMANDS)
def test_a_successful_write_replaces_the_file_whole(command, inputs, tmp_path, capsys):
    spec, nofric, gains = inputs
    out = tmp_path / ("out.parquet" if command == "sweep" else "out.json")
    out.write_text(PREVIOUS)
    rc = main(_argv(command, spec, nofric, gains, out))
    capsys.readouterr()
    assert rc in (0, 1)  # 1: the example's requirements fail (test_verdicts)
    if command == "sweep":
        import pandas as pd

        assert len(pd.read_parquet(out)) == 1
    else:
        assert json.loads(out.read_text())["method"] == "delayed_output_lq"
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["spec.yaml", "nofric.yaml", "gains.json", out.name])


def _aliases(tmp_path: Path, target: Path) -> list[Path]:
    """Other names of ``target``: the path itself, a detour through its directory, a symlink, a hard link."""
    link, hard = tmp_path / "link", tmp_path / "hard"
    link.symlink_to(target)
    os.link(target, hard)
    return [target, tmp_path / "sub" / ".." / target.name, link, hard]


@pytest.mark.parametrize(
    "command, which", [(c, w) for c in COMMANDS for w in ("spec", "gains") if (c, w) != ("synth", "gains")]
)
def test_out_never_overwrites_an_input(command, which, inputs, tmp_path, capsys):
    spec, nofric, gains = inputs
    (tmp_path / "sub").mkdir()
    target = {"spec": nofric if command == "tune-limit-cycle" else spec, "gains": gains}[which]
    content = target.read_bytes()
    for alias in _aliases(tmp_path, target):
        rc = main(_argv(command, spec, nofric, gains, alias))
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, (alias, err)
        assert len(err) == 1 and "output would overwrite an input file" in err[0], err
        assert target.read_bytes() == content
    (tmp_path / "link").unlink()
    (tmp_path / "hard").unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gains.json", "nofric.yaml", "spec.yaml", "sub"]


def test_outputs_get_the_umask_mode_not_the_temp_file_mode(tmp_path):
    import os

    from servosynth.io import write_atomic

    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "g.json", "{}")
    finally:
        os.umask(old)
    assert (tmp_path / "g.json").stat().st_mode & 0o777 == 0o644
