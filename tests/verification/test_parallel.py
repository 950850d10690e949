"""The shared local pool: reused across calls, and usable from a script that has no main guard."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from servosynth.verification.parallel import local_pool

ROOT = Path(__file__).resolve().parents[2]


def test_pool_is_started_once_and_reused():
    a = local_pool(2)
    assert list(a.map(abs, [-3, -1, 2])) == [3, 1, 2]
    assert local_pool(2) is a


@pytest.mark.slow
def test_unguarded_script_uses_the_pool_without_crashing(tmp_path):
    # what the README's "same from Python" example does, saved as a file and run with `python file.py`:
    # spawn (and a plain forkserver) would re-run this module in each worker and break the pool
    script = tmp_path / "example.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import yaml
            from servosynth.sweep import grid_points, parse_vary, run_sweep
            from servosynth.verification.parallel import local_pool

            print("main body ran")
            data = yaml.safe_load(open({str(ROOT / "examples" / "kim_flexible_joint.yaml")!r}))
            print(sorted(local_pool(2).map(abs, [-2, -1])))
            pts = grid_points([parse_vary("friction_scale=0.5:2:2")])
            res = run_sweep(data, {{"gains": data["paper"]["gains"]}}, pts, workers=2, progress=False)
            print(res.executor, res.frame["stable"].tolist(), res.frame["error"].tolist())
            """
        )
    )
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines.count("main body ran") == 1  # the workers never ran the script
    assert lines[1] == "[1, 2]"
    assert lines[2] == "local processes [True, True] ['', '']"
