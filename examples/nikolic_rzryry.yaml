# Nikolić & Milivojević, "Application of Pseudo-Derivative Feedback in Industrial Robots Controllers"
# (Facta Universitatis 2(8), 1998): PID by pole placement vs PDF under motor-torque saturation on the
# three-segment RzRyRy robot (plus the gripper segment 4 for the PDF design and the sinusoid).
plant:
  model: nikolic_rzryry
  # the paper's simulation: every joint stepped 1 rad from the upright pose; J_ef min/max are taken
  # over the start and the target pose (the reading that reproduces the printed gains)
  start_pose: [0.0, 0.0, 0.0]
  overrides: {}
method:
  kind: pid_pdf
  step: 1.0            # rad, the step of the design (section 3 and 4.2)
  zeta: 1.0            # PID damping at J_ef max
  p3_factor: 6.0       # p3 = 6 ζ ω_n
  K_theta: 1.0         # V/rad, potentiometer constant (not given; 1 reproduces the gains)
  theta_d_max: 1.5707963267948966   # rad, largest step for eq (27)
  K_D1_factor: 8.0     # c of K_D1 = c M_max R / (K_i θ_d max): eq (27) is misprinted; 8 fits Table 2
  zeta_i: 0.707        # inner-loop damping of eq (28)
  overshoot_tol: 0.001 # "no overshoot" on the step, fraction of the step
  schedule_steps: [0.25, 0.5, 0.75, 1.0, 1.25, 1.5]
  gravity_feedforward: false
  gripper: true        # design joint 4 (gripper) for the PDF as in Table 2
  sinusoid: {amplitude: 0.2617993877991494, omega: 6.283185307179586, t_final: 3.0}
  t_final: 15.0        # s, coupled step simulations
  nlp_cross_check: true          # K_I also as a CasADi/IPOPT NLP on the single joint
  coupled_K_I: true              # then K_I of joints 1-3 by bisection on the coupled robot's step
  coupled_K_I_with_gripper: true # on the robot with segment 4 and the load at its tip (Table 2 setting)
  coupled_schedule_steps: [0.5, 1.0, 1.5]  # verify: coupled K_I*(θ_d) vs the fixed K_I (about 80 s)
requirements:
  overshoot: 0.001
paper:
  # section 3
  omega_n: [0.835, 0.79, 1.833]
  pid:
    K_P: [33.3, 19.7, 33.3]
    K_I: [12.8, 7.18, 28.9]
    K_D: [22.6, 11.1, 9.0]
  # Table 2 (joint 4 is the gripper segment)
  pdf:
    K_I: [288, 125, 395, 2400]
    K_D1: [170, 127.6, 170, 170]
    K_D2: [33.4, 20.4, 13.8, 2.4]
  tolerances:
    pid: 0.02
    pdf_K_D: 0.02
    pdf_K_I_joints_1_4: 0.10
