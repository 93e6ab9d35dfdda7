# Study: Monte-Carlo (Sobol/Saltelli design) over the plant's k_e and k_c, the FBG noise and
# the FBG latency on R4-A (issue 14). Controllers keep the nominal model. Saltelli design:
# samples x (4 + 2) = 32 x 6 = 192 runs of 25 s, 14 s on 2 idle cores (2026-12-24). Raise samples
# to 128 or more for tight Sobol indices (the bars in sensitivity.png show the 95 % spread);
# the first 32 base samples stay the same, so a rerun into the same --out runs only the new.
# Breaks are findings of the study (e.g. latency near 10 ms), not errors of it.
name: r4a_monte_carlo
description: Sobol design over plant k_e, k_c, FBG noise and FBG latency on R4-A
scenario: ../r4a_deployment.yaml
set:                                    # the supervisor's storage rule is told the worst case
  safety_supervisor:                    # it must allow for (it sees neither the plant's noise
    supervisor:                         # nor its stiffness)
      storage_fbg_noise: 0.002          # rad, >= the largest fbg_noise drawn below
      storage_model_mismatch: 0.4       # -, k_e, k_c within +-40 % (the draws stay in x0.7..1.4)
design: sobol
samples: 32                             # Saltelli base samples (a power of 2)
seed: 7
sensor_seed: per_sample                 # each sample its own noise realisation
factors:
  k_e_plant:
    parameter: model.wall_stiffness     # N/m
    node: plant_simulator
    relative: true
    distribution: lognormal             # median x1, sigma 0.15 of ln, cut to [0.7, 1.4]
    median: 1.0
    sigma: 0.15
    low: 0.7
    high: 1.4
  k_c_plant:
    parameter: model.coil_stiffness     # N/m
    node: plant_simulator
    relative: true
    distribution: normal                # x1 +- 0.1, cut to [0.7, 1.3]
    mean: 1.0
    std: 0.1
    low: 0.7
    high: 1.3
  fbg_noise:
    parameter: sensors.fbg_noise        # rad, standard deviation of each bend
    node: plant_simulator
    distribution: uniform
    low: 0.0
    high: 0.002
  fbg_latency:
    parameter: sensors.fbg_latency      # s, sample to publication (rounded to 1 ms steps)
    distribution: uniform               # every node: the sensor schedule is shared
    low: 0.0
    high: 0.01
trace_points: 250
figures:
  heatmap: [fbg_noise, fbg_latency]
