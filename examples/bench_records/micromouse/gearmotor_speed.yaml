# A real bench: the right wheel of the Algernon micromouse (opatiny/micromouse, CERN-OHL-P-2.0),
# a Pololu 30:1 Micro Metal Gearmotor HPCB 12V driven by a DRV8833 H-bridge from a 2S LiPo.
# x = omega, the wheel (gearbox output) speed in rad/s; u = the bridge's mean voltage, V.
# Nominal model as a user writes it from the motor's datasheet (docs/datasheets in that repository):
#   K = 1100 rpm / 12 V = 9.599 rad/s per V (no-load speed through zero, no dead band),
#   tau = 0.035 s, the 63 % time of the same robot's full-PWM step (matlab/data/encoders5.csv).
# The friction element is in volt-equivalents (column K / tau, units.force V): level 0, no friction.
name: Pololu 30:1 gearmotor on a DRV8833 bridge (wheel speed)
plant:
  model: linear
  A: [[-28.571]]                       # 1/s: -1/tau
  B: [274.26]                          # rad/s² per V: K / tau
  C: [1.0]                             # y = omega, rad/s
  friction:
    - {name: gearbox, level: 0.0, velocity_index: 0, column: [274.26]}
  units: {input: V, output: rad/s, force: V}          # friction in volt-equivalents
sample_time: 1.1                       # s: one staircase step (1 s hold plus the logging)
method:
  kind: delayed_output_lq              # needed by the spec; the record is open loop (no --gains)
  h: 1
  n_delays: 0
  integrators: 1
  Q: [1, 1]
  R: 1.0
  initial_condition: relaxed
verification:
  pwm_supply: 7.9                      # V: the DRV8833's supply, a 2S LiPo (the record logs 7.78 to 7.96 V)
