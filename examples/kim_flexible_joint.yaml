# Kim, "A Study on the Robust Digital Tracking Control of a Robot with Flexible Joints".
# The plant is built from the physical parameters of section II (plants/kim.py defaults).
name: Kim flexible-joint drive
plant:
  model: kim_flexible_joint
  parameters: {}
sample_time: 0.05            # s, section III
method:
  kind: delayed_output_lq
  h: 2                       # basic delay, samples
  n_delays: 3                # y(k-2), y(k-4), y(k-6)
  integrators: 2             # x5, x6 of eq (2): zero error for ramps
  Q: [10, 0, 0, 0, 1000, 1000]   # eq (10)
  R: 1.0
  initial_condition: relaxed # see examples/kim_flexible_joint.md for why, and for the literal eq (9)
requirements:
  settling_time: 5.0         # s
  overshoot: 0.2             # 20 %
paper:
  gains: {K1: 2.83, K2: 1.21, K3: -0.045, K4: 0.27, K5: 8.84, K6: 8.67}   # eq (11)
