# Study: base gain beta x plant stiffness mismatch (k_e, k_c) on R4-A (issue 14).
# The controllers, the estimator and the supervisor keep the nominal model (k_e = 9 N/m,
# k_c = 6 N/m); only the plant_simulator view is scaled, so this is a "patient is not the
# model" grid. 3 x 3 x 3 = 27 runs of 25 s (about 0.1 s each): 5 s on 2 cores, most of it
# the local cluster's start (measured 2026-12-24).
# Run: make study STUDY=config/studies/r4a_beta_mismatch_grid.yaml
name: r4a_beta_mismatch_grid
description: beta_scale x plant k_e x plant k_c on R4-A, controller nominal
scenario: ../r4a_deployment.yaml        # relative to this file
design: grid
seed: 1
factors:
  beta_scale:
    parameter: base.beta_scale          # -, multiple of beta* (Eq. 4-34)
    node: base_controller               # the base controller's own section sets it
    values: [0.5, 1.0, 2.0]
  k_e_plant:
    parameter: model.wall_stiffness     # N/m, k_e of the true wall
    node: plant_simulator
    relative: true                      # x the scenario's 9 N/m
    values: [0.8, 1.0, 1.2]
  k_c_plant:
    parameter: model.coil_stiffness     # N/m, k_c of the true coil
    node: plant_simulator
    relative: true                      # x the scenario's 6 N/m
    values: [0.8, 1.0, 1.2]
trace_points: 250
figures:
  heatmap: [beta_scale, k_e_plant]
  envelope_by: beta_scale
