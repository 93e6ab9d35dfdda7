"""The topics of design.md: name, message type and QoS role, in one place.

ROS-free on purpose: the nodes map roles to rclpy QoS profiles (nodes/qos.py), the bag
writer to rosbag2 metadata, the recorder to its subscriptions.
"""

from __future__ import annotations

from dataclasses import dataclass

# QoS roles (design.md "QoS chosen in one place")
SENSOR = 'sensor'      # reliable, keep last, deep enough for lockstep bursts
COMMAND = 'command'    # reliable, transient local, keep last: a node's per-tick output
#                        (a tick-0 output sent before a reader matched still reaches it)
LATCHED = 'latched'    # reliable, transient local, depth 1 (safety state)
STATUS = 'status'      # reliable, keep last (diagnostics, markers, polygons)
CLOCK = 'clock'

# Depth 1000: 2 s at 500 Hz of slack for a reader (the recorder) that lags behind a
# reliable writer; keep-last drops the oldest unacknowledged samples beyond it.
DEPTH = {SENSOR: 1000, COMMAND: 1000, LATCHED: 1, STATUS: 1000, CLOCK: 1000}
# Realtime: depth 20 (40 ms at 500 Hz) on both ends. Realtime readers take the newest
# sample and the realtime recorder reads best effort, so nobody needs the slack; but a
# writer re-sends its history to a late-joining transient-local reader and repairs a
# lagging reliable one while it holds its mutex, and each publish() waits for that mutex.
# With 1000, a bystander reading every topic held the plant's FBG publish up to 79.5 ms
# and broke 4 of 6 realtime R4-A runs on sensor_stale; with 20, 6 of 6 completed (worst
# publish 45 ms; COIL_DEPLOY_PROFILE=1, README "Bystanders and the soak", 2026-12-24).
REALTIME_DEPTH = 20
# REALTIME_READERS: in realtime the graph's own readers are best effort and volatile
# (ros/qos.py reader_qos), the latched /safety/break apart; the writers stay reliable, so a
# reliable bystander still gets every sample. A reliable reader hands no sample over while
# an earlier one is missing: one datagram lost at a full receive buffer (394 at the
# supervisor's socket in one realtime run, `ss -uamp`) held every later FBG sample until
# the repair after the next 50 ms heartbeat, a 100-160 ms gap and a sensor_stale break.
# Realtime nodes take the newest sample; a lost one is one 2 ms sample less.
DURABLE = (COMMAND, LATCHED)      # transient local
# Liveliness of node outputs (LIVELY_TOPICS), with graph.liveliness_lease > 0 (off by
# default): their writers offer AUTOMATIC liveliness with that lease, so a reader learns
# within it that a writer's process is gone when no process bond (ros/bond.py) can tell
# (another host). DDS asserts it from its own threads (every 2/3 of the lease in
# rmw_fastrtps); a loss was seen 20-50 ms after the last assertion with 30 ms (kill -9).
# Off by default: that assertion, on Fast DDS 2.14's event thread, deadlocked a node's
# participant for good when a remote writer left meanwhile (gdb, 2026-12-20).
LIVELINESS_LEASE_S = 0.03          # the value that was measured (README, timeouts row 1)
# A reader starved of CPU sees a lease missed and regained within ~1 ms (the writer's
# assertion was queued, measured at start-up here): a loss counts once it lasts this long,
# and only while that writer's output is due and missing (nodes/safety_supervisor.py).
LIVELINESS_GRACE_S = 0.02
# Liveliness losses count after this many control ticks of the run: the first ones are
# slow (lazy imports, first calls: 0.8 s measured under load) and a lease missed meanwhile
# is no sign of a lost node (the stall-based watchdog and dead-man are armed from the start)
ARM_TICKS = 20
# One watched output per node (lockstep only: in realtime a live node stalls for ~100 ms
# here anyway, the heartbeat timeout decides, and the leases cost latency: measured p50
# 1-7 ms without, 3-39 ms with them)
LIVELY_TOPICS = ('/catheter/tendon_torque_cmd', '/catheter/base_velocity_cmd',
                 '/coil/injection_rate_cmd', '/coil/growth', '/safety/status')


@dataclass(frozen=True)
class Topic:
    name: str
    type: str      # ROS 2 type name, e.g. 'sensor_msgs/msg/JointState'
    role: str


TOPICS: tuple[Topic, ...] = (
    Topic('/fbg/joint_states', 'sensor_msgs/msg/JointState', SENSOR),
    Topic('/fluoro/base_displacement', 'sensor_msgs/msg/JointState', SENSOR),
    Topic('/catheter/tendon_torque_cmd', 'sensor_msgs/msg/JointState', COMMAND),
    Topic('/catheter/base_velocity_cmd', 'geometry_msgs/msg/TwistStamped', COMMAND),
    Topic('/coil/injection_rate_cmd', 'geometry_msgs/msg/TwistStamped', COMMAND),
    Topic('/coil/growth', 'sensor_msgs/msg/JointState', COMMAND),
    Topic('/controller/tip_target', 'geometry_msgs/msg/PointStamped', COMMAND),
    Topic('/controller/joint_targets', 'sensor_msgs/msg/JointState', STATUS),
    Topic('/contact/force_estimate', 'geometry_msgs/msg/WrenchStamped', COMMAND),
    Topic('/plant/contact_force', 'geometry_msgs/msg/WrenchStamped', SENSOR),
    Topic('/plant/tip_position', 'geometry_msgs/msg/PointStamped', SENSOR),
    Topic('/constraints/feasible_region', 'geometry_msgs/msg/PolygonStamped', STATUS),
    Topic('/constraints/centre_line_error', 'sensor_msgs/msg/JointState', STATUS),
    Topic('/safety/break', 'std_msgs/msg/Bool', LATCHED),
    # Added to design.md: the supervisor's per-tick verdict (stamp = evaluated tick). The
    # lockstep plant waits for it, and the plant's dead-man's switch watches it.
    Topic('/safety/status', 'diagnostic_msgs/msg/DiagnosticArray', COMMAND),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', STATUS),
    Topic('/visualization/markers', 'visualization_msgs/msg/MarkerArray', STATUS),
    Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK),
)
BY_NAME = {t.name: t for t in TOPICS}

FBG_JOINTS = ('tip_joint_1', 'tip_joint_2')
BASE_JOINT = 'base_insertion'
GROWTH_NAMES = ('coil_helix_length', 'coil_mass')
FRAME_WORLD = 'world'
FRAME_BASE = 'catheter_base'

# Not recorded: the recorder's own progress (std_msgs/Header, stamp = newest /clock it
# wrote), which the lockstep plant uses for flow control when a run is recorded.
RECORDER_PROGRESS = Topic('/recorder/progress', 'std_msgs/msg/Header', COMMAND)

# Writer identity (core/safety/writers.py, ros/writers.py): a foreign writer on one of
# these (the sensors, the per-tick commands and node outputs of the control loop, the
# safety state) is a ``foreign_publisher`` break; on the other inputs it is dropped and
# reported only.
SAFETY_RELEVANT = frozenset(t.name for t in TOPICS if t.role in (SENSOR, COMMAND)
                            or t.name.startswith('/safety/'))
# Process bonds (ros/bond.py): abstract Unix sockets named after the domain and the role
# of the process that serves them; a client sees EOF the moment that process is gone.
BOND_PLANT = 'plant_simulator'
BOND_ORCHESTRATOR = 'orchestrator'
