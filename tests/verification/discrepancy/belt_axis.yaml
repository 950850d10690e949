# A user's linear plant (a reviewer's): belt-driven linear axis (carriage on a toothed belt, pulley r = 0.02 m).
# x = (position m, velocity m/s); u = motor volts; y = carriage position (m, linear encoder).
#   m v' = -(b + Kt Kb/(R r^2)) v + Kt/(R r) u - Fc sign(v) + d
# m = 2 kg, Kt = Kb = 0.1, R = 1.5 ohm, r = 0.02 m, b = 2 N s/m, Fc = 3 N (rail)
name: Belt-driven linear axis
plant:
  model: linear
  A: [[0.0, 1.0], [0.0, -9.333]]
  B: [0.0, 1.6667]
  C: [1.0, 0.0]
  friction:
    - {name: rail, level: 3.0, velocity_index: 1, column: [0.0, 0.5]}   # 1/m per N
  units: {input: V, output: m}
  E_disturbance: [0.0, 0.5]
sample_time: 0.002
method:
  kind: delayed_output_lq
  h: 1
  n_delays: 2
  integrators: 1
  Q: [10000, 0, 100000]
  R: 1.0
  initial_condition: relaxed
requirements:
  settling_time: 0.8
  overshoot: 0.05
verification:
  step: 0.05
  ramp_slope: 0.1
  t_final: 3.0
