# Paper reference values for the describing-function analysis of J.-G. Kim, "A Study on the Robust
# Digital Tracking Control of a Robot with Flexible Joints", section IV, Table 1 and eqs (11), (18).
# Temporary home until examples/kim_flexible_joint.yaml exists; then this `paper:` block moves there.
paper:
  table1:
    # Gains K1..K6 of eq (7) (Table 1 calls K5, K6 "K_s", "K_r"). L1 is eq (11); L2 changes K1, K6;
    # L3 is eq (18).
    L1:
      gains: {K1: 2.83, K2: 1.21, K3: -0.045, K4: 0.27, K5: 8.84, K6: 8.67}
      describing_function: {omega: 1.80, M_volts: 0.95, M1: 0.04}
      actual_system: {omega: 1.09, M1: 0.045}
    L2:
      gains: {K1: 4.00, K2: 1.21, K3: -0.045, K4: 0.27, K5: 8.84, K6: 12.0}
      describing_function: {omega: 1.63, M_volts: 0.93, M1: 0.023}
      # the printed actual omega "0.09" is probably a misprint (papers README); left out
      actual_system: {omega: null, M1: 0.024}
    L3:
      gains: {K1: 4.50, K2: 1.21, K3: -0.045, K4: 0.27, K5: 6.00, K6: 15.0}
      describing_function: {omega: 1.35, M_volts: 0.92, M1: 0.014}
      actual_system: {omega: null, M1: 0.0}
  # Units: omega rad/s; M_volts is the friction-element torque amplitude in motor volts M*R/Kt;
  # M1 is the x1 (potentiometer) amplitude in V.
