# Kang, Horowitz, Leitmann, "Robust Deterministic Control for Robotic Manipulators with Uncertainties".
# Berkeley/NSK two-link direct-drive SCARA (Table 1 = plants/kang_scara.py defaults), the paper's
# discretised-control design (section 5): 8 ms sampling, 3.8 ms computational delay.
# Parasitic dynamics: a documented surrogate of plants/kang_scara.py (the identified transfer functions
# are in the paper's reference [10]); supply your own under plant.parasitics (num/den in s, per joint).
name: Kang SCARA, discretised robust deterministic control
plant:
  model: kang_scara
  parameters: {}
  payload_range: [0.0, 6.81]   # kg
  surrogate: butterworth       # or 'repeated' (every pole at -1/mu: the worst phase lag the paper's
                               # statement allows; it makes this arm unstable at its own mu, see .md)
sample_time: 0.008             # s
method:
  kind: robust_deterministic
  Q: [16000, 5, 170, 0.1]      # x = [θ1, θ2, ω1, ω2] errors, eq (4.13) order
  gamma0: 0.13
  gamma1: 5.8
  epsilon: 40
  rho: 50
  computational_delay: 0.0038  # s, IBM-AT execution time
  theta2_grid: 7
  task:                        # pick-and-place, 7th-order polynomial moves (Fig. 4 is not in our copy)
    waypoints: [[0.0, 0.0], [1.5, 1.5], [1.5, 1.5], [0.0, 0.0], [0.0, 0.0]]
    durations: [1.0, 0.5, 1.0, 0.5]
    t_pick: 1.25
    t_place: 3.0
  mu_star_simulation: {lo: 2.0, hi: 8.0, steps: 3}
paper:
  mu: 7.55e-4                  # s, the real arm's singular-perturbation parameter
  Gamma_star_lower: 5.2        # Γ* = (5.2, ∞) for the discrete design parameters
  mu_star_stable_scale: 2      # Fig. 5: stable at 2 × 7.55e-4
  mu_star_unstable_scale: 4    # Fig. 5: unstable at 4 × 7.55e-4
  continuous_design:           # Fig. 5 design parameters (continuous-time control, no payload)
    Q: [180, 5, 135, 0.1]
    gamma0: 0.013
    gamma1: 1.0
    epsilon: 80
    rho: 100
  discrete_design:
    Q: [16000, 5, 170, 0.1]
    gamma0: 0.13
    gamma1: 5.8
    epsilon: 40
    rho: 50
    sample_time: 0.008
    computational_delay: 0.0038
  payload_max: 6.8             # kg, "stable for payloads between zero and 6.8 kg"
