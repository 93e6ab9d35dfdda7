# coil_deploy as a distributed ROS 2 graph: one container per node, one DDS domain.
#
#   mkdir -p runs
#   docker compose -f docker/compose.yaml up --build --exit-code-from orchestrator
#   SCENARIO=r3a_force_regulation docker compose -f docker/compose.yaml up --exit-code-from orchestrator
#
# Every node service runs `ros2 run coil_deploy <node> --ros-args ...` with exactly the
# arguments of coil_deploy.contract.graph.ros_arguments(recorded=True) (what
# launch_scripts/bringup.py and launch/bringup.launch.py run): the scenario file and the
# time mode. In lockstep the plant owns /clock (use_sim_time false), every other node runs
# on it (true), the plant waits for the recorder (sim.recorder_lag), and each node's
# activation waits until its writers have matched the recorder (lifecycle.await_recorder). The
# orchestrator (start_plant) waits until every publisher/subscriber pair of the graph has
# matched, calls /plant/start, records the bag and writes runs/<scenario>_<UTC time>/
# (bag/, summary.json, report/); --exit-code-from stops the graph when it exits and
# returns its exit code (0 completed, 3 break, 2 invalid scenario, 1 failure).
#
# Several hosts: each container here stands for a machine on one LAN segment (the bridge
# network "dds"). DDS discovers peers by UDP multicast within ROS_AUTOMATIC_DISCOVERY_RANGE
# =SUBNET (the image's default, LOCALHOST, would keep every node alone in its container),
# and all of them share ROS_DOMAIN_ID. To really spread the graph, run a subset of the
# services on each host with `network_mode: host` (see README.md).
#
# DDS security (SROS2, untested here: see README.md "DDS security"): every service has its
# own enclave /coil_deploy/<service> (ROS_SECURITY_ENCLAVE_OVERRIDE) in the keystore
# mounted at /keystore, made from docker/security/policy.xml. Off unless
# ROS_SECURITY_ENABLE=true is set, e.g.
#   ROS_SECURITY_ENABLE=true docker compose -f docker/compose.yaml up --exit-code-from orchestrator
# (the keystore must exist first; ROS_SECURITY_STRATEGY is Enforce: a node without valid
# permissions does not start).

name: coil_deploy

x-ros-node: &ros-node
  image: coil_deploy:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  init: true                   # tini as PID 1: forwards the stop signal to ros2 run
  stop_signal: SIGINT          # rclpy nodes shut down cleanly on SIGINT
  stop_grace_period: 10s
  networks: [dds]
  volumes:
    - ${COIL_KEYSTORE:-./security/keystore}:/keystore:ro
  environment: &ros-env
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-42}
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    # UDP between containers: Fast DDS would pick shared memory for peers it takes to be
    # on the same host (network_mode: host), and containers do not share /dev/shm.
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4
    PYTHONUNBUFFERED: "1"
    # SROS2: the keystore's permissions are signed for ROS_DOMAIN_ID (42 unless changed
    # when the keystore was made); each service sets its enclave below.
    ROS_SECURITY_ENABLE: ${ROS_SECURITY_ENABLE:-false}
    ROS_SECURITY_STRATEGY: ${ROS_SECURITY_STRATEGY:-Enforce}
    ROS_SECURITY_KEYSTORE: /keystore

services:
  safety_supervisor:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/safety_supervisor
    hostname: safety-host
    command: [ros2, run, coil_deploy, safety_supervisor, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=true", -p, "realtime:=false",
              -p, "lifecycle.await_recorder:=true"]

  joint_controller:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/joint_controller
    hostname: controller-host
    command: [ros2, run, coil_deploy, joint_controller, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=true", -p, "realtime:=false",
              -p, "lifecycle.await_recorder:=true"]

  base_controller:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/base_controller
    hostname: base-host
    command: [ros2, run, coil_deploy, base_controller, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=true", -p, "realtime:=false",
              -p, "lifecycle.await_recorder:=true"]

  growth_estimator:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/growth_estimator
    hostname: growth-host
    command: [ros2, run, coil_deploy, growth_estimator, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=true", -p, "realtime:=false",
              -p, "lifecycle.await_recorder:=true"]

  operator_console:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/operator_console
    hostname: console-host
    command: [ros2, run, coil_deploy, operator_console, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=true", -p, "realtime:=false",
              -p, "lifecycle.await_recorder:=true"]

  plant_simulator:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/plant_simulator
    hostname: plant-host
    command: [ros2, run, coil_deploy, plant_simulator, --ros-args,
              --params-file, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              -p, "use_sim_time:=false", -p, "realtime:=false",
              -p, "sim.recorder_lag:=0.5",   # the run is recorded: wait for the bag
              -p, "lifecycle.await_recorder:=true"]

  orchestrator:
    <<: *ros-node
    environment:
      <<: *ros-env
      ROS_SECURITY_ENCLAVE_OVERRIDE: /coil_deploy/orchestrator
    hostname: recorder-host
    # Writes the run into the host's runs/ (create it first): as the host user.
    user: "${COIL_UID:-1000}:${COIL_GID:-1000}"
    volumes:
      - ${COIL_DATA:-../runs}:/data
      - ${COIL_KEYSTORE:-./security/keystore}:/keystore:ro
    depends_on: [safety_supervisor, joint_controller, base_controller, growth_estimator,
                 operator_console, plant_simulator]
    command: [ros2, run, coil_deploy, start_plant,
              --scenario, "/ws/config/${SCENARIO:-r4a_deployment}.yaml",
              --out-root, /data, --connect-timeout, "180"]

networks:
  dds:
    driver: bridge
