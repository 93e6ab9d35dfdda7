# Study: the beta sweep of thesis Fig. 4-12 on R4-A (issue 14): the base gain beta as a
# multiple of beta* = 0.0057795 m/s (Eq. 4-34). spec/scenarios.md: beta*/2 breaks (target
# leaves C_join at 9.968 s), beta* and 2 beta* complete. 9 runs of 25 s: 5 s on 2 cores, most of
# it the local cluster's start.
name: r4a_beta_sweep
description: thesis Fig. 4-12, Delta_w(t) and outcome against beta / beta*
scenario: ../r4a_deployment.yaml
design: grid
factors:
  beta_scale:
    parameter: base.beta_scale          # -, beta / beta*
    node: base_controller
    values: [0.25, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.5, 2.0]
trace_points: 500
figures:
  envelope_by: beta_scale
