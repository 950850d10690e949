"""Make the example run of examples/discrepancy: Kim's joint as a bench records it, with two effects its
spec lacks.

The "real" joint is simulated by the project's independent bench rig (benchrigs/joint.py: its own
stick-slip integration, not the replay simulator): the spec's joint (examples/kim_flexible_joint.yaml,
friction on) under the gains of eq (11), plus a 15 ms computational delay and a 0.2 N·m load torque.
0.5 mV sensor noise and a 1 mV ADC step inside the loop; the recorder logs y (its own 0.5 mV noise,
12 bits over 1 V) and the command before the amplifier (16 bits over ±10 V) at jittered instants about
5 ms apart.

    python -m examples.discrepancy.make_data      # writes run.csv beside this file
"""

from __future__ import annotations

from pathlib import Path

from benchrigs import joint as benchrig

HERE = Path(__file__).parent


def main() -> None:
    _, _, record, truth = benchrig.make_case("kim/delay+load_torque")
    benchrig.write_csv(record, HERE / "run.csv")
    print(f"wrote {HERE / 'run.csv'} ({record.t.size} rows; hidden: {truth})")


if __name__ == "__main__":
    main()
