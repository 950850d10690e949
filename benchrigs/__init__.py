"""Independent bench rigs: servo loops and PWM drives simulated without servosynth, to make test records.

Development code (not installed): the tests, examples and benchmarks import it from a checkout
(``from benchrigs import joint``). Nothing here imports servosynth, so a record it writes is evidence
made by another path than the replay that reads it.
"""
