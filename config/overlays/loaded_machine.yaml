# Overlay for a machine shared with other heavy work (a CI runner, a workstation that is
# also compiling): layer it after the scenario, e.g.
#   bringup.py --scenario config/r4a_deployment.yaml --scenario config/overlays/loaded_machine.yaml
# Only the wall-time watchdog for a hung (alive, silent) node waits longer, 3 s instead of 1 s,
# and with it the plant's dead-man switch for a hung supervisor (2 x, 6 s). A dead node is
# still found by its process bond within 100 ms, bad or stale sensor data still break at once.
# Why: on this 2-core machine at load 12 (six busy processes beside the graph), a lockstep run
# stalled 1.2 s in 1 of 6 runs while a bystander joined (the supervisor got no sample from any
# writer meanwhile), and the 1 s watchdog broke a run in which nothing was wrong. The test
# suite layers this file over every graph run whose subject is not that watchdog.
/**:
  ros__parameters:
    supervisor:
      heartbeat_timeout: 3.0         # s (default 1.0); 2 x lockstep.stall_recovery <= this
