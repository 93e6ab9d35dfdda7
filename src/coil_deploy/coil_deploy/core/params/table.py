"""Scenario parameters: one declarative table, validated, loaded from ROS 2 parameter YAML.

The same table serves the in-process simulation (``load_scenario``) and the nodes (which
declare each entry with a ParameterDescriptor built from it), so a value is checked by
the same rule wherever it is read.

Parameter files follow ROS 2 conventions: one top-level key per node, ``ros__parameters``
below it, ``/**`` for values every node shares. Nested keys become dotted names
(``model: {base_angle: ...}`` is ``model.base_angle``). Several files may be given; later
files override earlier ones, as several ``--params-file`` do in ROS 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from coil_deploy.core.errors import ScenarioError
from coil_deploy.core.params.wall import wall_polygon

NODE_NAMES = (
    'plant_simulator',
    'joint_controller',
    'base_controller',
    'growth_estimator',
    'safety_supervisor',
    'operator_console',
)
ALL = NODE_NAMES


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default, allowed range, unit and meaning.

    ``kind`` is 'double', 'int', 'bool', 'string', 'double_array'. For arrays, ``length``
    fixes the size (0: any even size >= 6, used for polygons) and the range applies
    to each element.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    kind: str = 'double'
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None
    nodes: tuple[str, ...] = ALL
    read_only: bool = True

    def range_text(self) -> str:
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'string':
            return 'a string'
        lo = '-inf' if self.low is None else f'{self.low:g}'
        hi = 'inf' if self.high is None else f'{self.high:g}'
        text = f'[{lo}, {hi}]'
        if self.kind == 'double_array':
            size = f'{self.length}' if self.length else 'an even number >= 6 of'
            return f'{size} values in {text}'
        return text


PI = math.pi
_WALL = (0.0626757467, 0.2955568399, 0.1310925435, 0.1052435668,
         0.2095574013, 0.1208405569, 0.1999892478, 0.3228515725)
_CTRL = ('joint_controller', 'base_controller', 'safety_supervisor', 'plant_simulator')
_GEOM = ('growth_estimator', 'plant_simulator', 'base_controller')

# Defaults are the common model of spec/scenarios.md (Table 3-1, corrected).
SPECS: tuple[ParamSpec, ...] = (
    # Scenario timing
    ParamSpec('scenario.name', 'unnamed', 'scenario name, written to summary.json', kind='string'),
    ParamSpec('scenario.duration', 5.0, 'simulated procedure time T', 's', low=0.001, high=3600.0),
    ParamSpec('sim.time_step', 0.001, 'physics step h of the RK4 integrator (Eq. 2-14)', 's',
              low=1e-5, high=0.01),
    ParamSpec('control.rate', 500.0, 'rate of every control node (joint, base, growth, '
              'supervisor, operator); must divide the physics rate', 'Hz', low=1.0, high=10000.0),
    ParamSpec('sim.recorder_lag', 0.0, 'lockstep flow control: the plant waits when it is '
              'more than this ahead of what the recorder has written (0: no recorder)', 's',
              low=0.0, high=60.0, nodes=('plant_simulator',), read_only=True),
    ParamSpec('sim.post_break_duration', 0.25, 'time simulated after a break (targets frozen)',
              's', low=0.0, high=60.0),
    # Catheter (PRB 2R, Ch. 2 and 3-1)
    ParamSpec('model.base_angle', PI / 4, 'catheter base angle q0', 'rad', low=-PI, high=PI),
    ParamSpec('model.base_position', [0.011, 0.011], 'catheter base point (x0, y0) at w = 0',
              'm', kind='double_array', length=2, low=-10.0, high=10.0),
    ParamSpec('model.catheter_length', 0.3, 'steerable length L (three links of L/3)', 'm',
              low=1e-3, high=10.0),
    ParamSpec('model.link_mass', 0.04, 'mass m of each moving link (errata 8); inertia '
              'm l^2/12', 'kg', low=1e-6, high=100.0),
    ParamSpec('model.joint_stiffness', 0.1, 'joint stiffness k = kappa E L m / 12 (Eq. 2-8)',
              'N m/rad', low=1e-6, high=1e6),
    ParamSpec('model.joint_damping', 4e-3, 'joint damping d (Eq. 2-10)', 'N m s/rad',
              low=0.0, high=1e6),
    ParamSpec('model.gravity', 9.81, 'gravitational acceleration along -y', 'm/s^2',
              low=0.0, high=100.0),
    ParamSpec('model.max_bend', PI / 3, 'largest relative bend q_max of each joint (Eq. 4-4)',
              'rad', low=0.01, high=PI),
    # Coil (Ch. 2-2)
    ParamSpec('model.coil_stiffness', 6.0, 'catheter-coil stiffness k_c', 'N/m', low=1e-6,
              high=1e6),
    ParamSpec('model.coil_damping', 0.2, 'coil damping d_c', 'N s/m', low=0.0, high=1e6),
    ParamSpec('model.coil_rest_length', 0.025, 'catheter-coil rest length Delta_l0', 'm',
              low=0.0, high=1.0),
    # Aneurysm wall (Ch. 2-2-1)
    ParamSpec('model.wall_stiffness', 9.0, 'wall stiffness k_e', 'N/m', low=1e-6, high=1e6),
    ParamSpec('model.max_indentation', 0.2 / 9.0, 'wall indentation delta_max = |F_max|/k_e '
              '(depth of the contact point)', 'm', low=0.0, high=1.0),
    ParamSpec('model.contact_point', [0.127, 0.331], 'wall contact point e = (x_e, y_e)', 'm',
              kind='double_array', length=2, low=-10.0, high=10.0),
    ParamSpec('model.contact_plane', [0.981, 0.195], 'contact plane direction n (normalised '
              'on load)', '', kind='double_array', length=2, low=-1e3, high=1e3),
    ParamSpec('model.wall_polygon', list(_WALL), 'C_wall: convex polygon x1, y1, x2, y2, ... '
              '(dome-left, neck-left, neck-right, dome-right)', 'm', kind='double_array',
              length=0, low=-10.0, high=10.0),
    # Force objective (Eq. 3-7, 3-8)
    ParamSpec('force.target', -0.1, 'desired contact force F_e* (negative = compression)', 'N',
              low=-100.0, high=-1e-9),
    ParamSpec('force.max', -0.2, 'wall yield force F_e,max (negative)', 'N', low=-100.0,
              high=-1e-9),
    # Growth (Eq. 2-34, 2-35, 4-3)
    ParamSpec('growth.source', 'constant', 'where r_t comes from: constant (Table 4-1) or '
              'geometric (Algorithm 2)', kind='string', choices=('constant', 'geometric')),
    ParamSpec('growth.initial_helix_length', 0.05, "coil's helix length t_c(0)", 'm',
              low=1e-4, high=1.0),
    ParamSpec('growth.initial_mass', 0.08, 'coil mass m_c(0)', 'kg', low=1e-6, high=100.0),
    ParamSpec('growth.rate_ratio', 0.0, 'constant growth: r_t / tau_in = sin(phi) (Eq. A-5)',
              '', low=0.0, high=1.0),
    ParamSpec('growth.mass_per_length', 0.0, 'coil mass per injected length rho_c (Eq. 2-35)',
              'kg/m', low=0.0, high=1e3),
    # Operator's injection schedule (Algorithm 1 inputs)
    ParamSpec('operator.injection_rate', 0.0, 'coil injection rate tau_in while injecting',
              'm/s', low=0.0, high=0.1),
    ParamSpec('operator.injection_start', 5.0, 'time injection starts (t_grow)', 's', low=0.0,
              high=3600.0),
    ParamSpec('operator.injection_stop', 20.0, 'time injection stops (t_stop)', 's', low=0.0,
              high=3600.0),
    # Base controller (Eq. 4-22, Algorithm 4)
    ParamSpec('base.enabled', False, 'base velocity control on (Ch. 4) or base fixed (Ch. 3)',
              kind='bool', nodes=_CTRL),
    ParamSpec('base.start_time', 5.0, 'time base control starts (wdot = 0 before)', 's',
              low=0.0, high=3600.0, nodes=_CTRL),
    ParamSpec('base.beta', 0.0, 'base speed gain beta of Eq. 4-22; 0: beta_scale x beta* '
              '(Eq. 4-34)', 'm/s', low=0.0, high=1.0, nodes=_CTRL),
    ParamSpec('base.beta_scale', 1.0, 'multiple of beta* used when base.beta is 0', '',
              low=0.0, high=100.0, nodes=_CTRL),
    ParamSpec('base.epsilon', 1e-3, 'margin eps of the tanh base law (Eq. 4-22)', 'm',
              low=1e-6, high=0.1, nodes=_CTRL),
    ParamSpec('base.delta_w_tolerance', 1e-4, 'Algorithm 4 tolerance on e_y', 'm', low=1e-9,
              high=1e-2, nodes=_CTRL),
    ParamSpec('base.delta_w_method', 'bisection', 'Delta_w solver: bisection (Algorithm 4, '
              'corrected) or brentq', kind='string', choices=('bisection', 'brentq'),
              nodes=_CTRL),
    ParamSpec('base.centre_line_cuts', 200, 'vertical cuts through C_join(w=0) for the '
              'centre-line fit (Eq. 4-10)', kind='int', low=10, high=5000, nodes=_CTRL),
    # Supervisor (Eq. 4-24 and safety rules)
    ParamSpec('supervisor.force_margin', 0.9, 'break when the estimated |F_e| exceeds this '
              'fraction of |F_e,max|', '', low=0.05, high=1.0,
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.break_on_unreachable', True, 'break on an unreachable target; '
              'false: continue at the nearest reachable configuration', kind='bool',
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.bend_tolerance', 0.05, 'measured bends may leave [0, q_max] by '
              'this much before a break', 'rad', low=0.0, high=1.0,
              nodes=('safety_supervisor',)),
    ParamSpec('writers.also_trust', '', 'comma-separated node names that may also publish '
              "every input of this node, besides the wiring's writers (a bag replayer "
              "feeding a node run alone: launch_scripts/replay.py publishes as bag_replay); "
              'empty: the wiring only', kind='string'),
    ParamSpec('lifecycle.match_timeout', 10.0, 'activation waits this long (wall time) '
              "until each input's reader has matched the writers it should hear (the "
              "wiring's, where their node is on the domain, and any other the graph shows); "
              'after it, activation is refused naming the input. Below the orchestrator\'s '
              'start-up timeout (60 s)', 's', low=0.1, high=50.0),
    ParamSpec('lifecycle.await_writers', 'wiring', 'whose writers activation waits for '
              "(besides any its graph shows): wiring, every writer the wiring names for its "
              'inputs (the graph); present, only those whose node is on the domain (a node run '
              'alone, e.g. fed by launch_scripts/replay.py)', kind='string',
              choices=('wiring', 'present')),
    ParamSpec('lifecycle.await_recorder', False, 'activation also waits until each output '
              "writer has matched the recorder's reader of its topic (what the orchestrator "
              'sets when it records: a volatile first sample sent before that match is '
              'missing from the bag); false: the wiring\'s readers and any its graph shows',
              kind='bool'),
    ParamSpec('graph.liveliness_lease', 0.0, 'lockstep: an AUTOMATIC liveliness lease on '
              "each node's watched output (both ends: every node of a graph must have the "
              'same value), a second line besides the process bonds for a node whose bond '
              'cannot connect (another host); 0: none, the default. Fast DDS 2.14 can '
              'deadlock a participant when a writer with a lease asserts it (every 2/3 '
              'of the lease, on its event thread) while a remote writer is being removed '
              '(a bystander or a node leaving): gdb traces of 2026-12-20, Fast-DDS issue '
              '6502', 's', low=0.0, high=10.0),
    ParamSpec('lifecycle.teardown_timeout', 3.0, 'after a clean stop (everything delivered '
              'and counted), tearing DDS down may take this long (wall time); a teardown that '
              'hangs longer (rclpy destroy_publisher, about 1 in 50 stops here) has its stacks '
              'printed and the process exits 0 all the same (ros/exit_watchdog.py)', 's',
              low=0.1, high=60.0),
    ParamSpec('lockstep.stall_recovery', 0.25, 'lockstep: a node (or the plant) that has '
              'waited this long (wall time) for an input repeats its newest outputs, in case '
              'a reader missed them; must be at most half of supervisor.heartbeat_timeout, so '
              'that two repeats go out before the watchdog breaks for the same silence', 's',
              low=0.01, high=60.0),
    ParamSpec('supervisor.heartbeat_timeout', 1.0, 'break when a node output (torque, '
              'wdot, injection, growth, force estimate) the supervisor needs has not arrived '
              'this long (wall time) after the sensors of its tick; the plant stops '
              'injection and base motion on its own when the supervisor is silent twice this '
              'long (dead-man switch)', 's', low=0.01, high=60.0,
              nodes=('safety_supervisor', 'plant_simulator')),
    ParamSpec('supervisor.first_output_timeout', 10.0, 'lockstep: break (heartbeat_lost) '
              'when a node output the supervisor needs has never arrived this long (wall '
              'time) after the sensors of its tick: a graph that never gets going (a first '
              'message is slow at start-up, so longer than supervisor.heartbeat_timeout)', 's',
              low=0.01, high=60.0, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.node_silence', 0.06, 'lockstep: a node whose output writer lost '
              'its liveliness lease is lost once nothing has come from it for this long (or '
              'the loss has lasted it); 0.06 s breaks within 100 ms of its last message, a '
              'machine that stalls processes longer needs more', 's', low=0.06, high=60.0,
              nodes=('safety_supervisor', 'plant_simulator')),
    ParamSpec('supervisor.enforce_target_limits', True, 'break when the target leaves C_join'
              ' (Eq. 4-24)', kind='bool', nodes=('safety_supervisor',)),
    ParamSpec('supervisor.sensor_timeout', 0.1, 'break when /fbg/joint_states or '
              '/fluoro/base_displacement has no sample for longer than this (sim time in '
              'lockstep, sim and wall time in realtime); must exceed each sensor period',
              's', low=1e-3, high=60.0, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_bend_jump', 0.2, 'break when a measured bend changes by more '
              'than this between consecutive FBG samples', 'rad', low=1e-6, high=2 * PI,
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_base_jump', 5e-3, 'break when the measured w changes by more '
              'than this between consecutive fluoroscopy samples', 'm', low=1e-9, high=1.0,
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_base_displacement', 0.2, 'break when |w| measured exceeds this '
              '(far outside the procedure); bends are bounded by pi', 'm', low=1e-6,
              high=10.0, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_torque', 1.0, 'break when a commanded tendon torque exceeds '
              'this in magnitude', 'N m', low=1e-6, high=1e6, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_base_speed', 0.05, 'break when the commanded |wdot| exceeds '
              'this', 'm/s', low=1e-9, high=10.0, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.max_injection_rate', 0.05, 'break when the commanded injection '
              'rate is negative or exceeds this', 'm/s', low=1e-9, high=10.0,
              nodes=('safety_supervisor',)),
    # Storage rule (errata 13; core.safety.storage derives its limit (S10) from these)
    ParamSpec('supervisor.storage_rise', 1e-4, 'break when the measured storage function '
              '(errata 13, catheter part) rises by more than this, beyond the noise, mismatch '
              'and delay allowances, while the target is fixed: the bound on the unmeasured '
              "coil's dynamic energy (measured <= 3.4e-5 J)",
              'J', low=1e-12, high=1e3, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_watch', 'always', 'when the storage rule applies: always '
              '(lockstep and realtime), lockstep (realtime: off), off', kind='string',
              choices=('lockstep', 'always', 'off'), nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_target_tolerance', 1e-6, 'the target counts as fixed for '
              'the storage watch while q* stays within this of where the watch began',
              'rad', low=0.0, high=1.0, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_fbg_noise', 1e-3, 'FBG bend noise (standard deviation) '
              "the storage rule allows for: the interrogator's noise, at least "
              "the plant's sensors.fbg_noise", 'rad', low=0.0, high=0.1,
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_model_mismatch', 0.2, 'relative plant/model mismatch of '
              'the wall and coil stiffness (k_e, k_c each within +-this of the model) the '
              'storage rule allows for', '', low=0.0, high=0.9, nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_delay', 0.5, 'realtime: sensor-to-actuation delay (beyond '
              'one control period and the FBG latency) the storage rule allows for: '
              'transport and a stalled node holding its command (0.5 s: the p99 latency of '
              'a realtime graph without RT priority on a loaded 2-core machine reaches a '
              'few hundred ms, measured; with RT priority 0.1 s suffices)', 's', low=0.0,
              high=1.0,
              nodes=('safety_supervisor',)),
    ParamSpec('supervisor.storage_window', 0.04, 'span of the FBG samples the storage rule '
              'fits q and qdot to (quadratic least squares; at least 3 samples): longer '
              'filters more noise and detects later (about half of it)', 's', low=0.0,
              high=1.0, nodes=('safety_supervisor',)),
    # Fault injection (plant side): a stand-in for a failing FBG interrogator
    # (part of the sensor schedule, which every lockstep node shares)
    ParamSpec('faults.fbg_dropout_start', 0.0, 'time an FBG dropout begins (with '
              'faults.fbg_dropout_duration > 0); after the first sample', 's', low=0.0,
              high=3600.0),
    ParamSpec('faults.fbg_dropout_duration', 0.0, 'length of an FBG dropout: no '
              '/fbg/joint_states samples are taken in it (0: none)', 's', low=0.0,
              high=3600.0),
    # Real-time practice (issue 13, ros/realtime.py): the OS side of a realtime run
    ParamSpec('realtime.priority', 0, "SCHED_FIFO priority of the node's loop threads "
              '(executor; the plant also its 1 kHz physics loop), memory locked too; 0: '
              'normal scheduling. Refused by the OS: one warning, normal priority', '',
              kind='int', low=0, high=99),
    ParamSpec('realtime.cpu', -1, "CPU the node's loop threads are pinned to when "
              'realtime.priority > 0; -1: not pinned (the scheduler places them)', '',
              kind='int', low=-1, high=1023),
    ParamSpec('realtime.lock_memory', True, 'with realtime.priority > 0: mlockall(MCL_CURRENT '
              '| MCL_FUTURE), no page fault in a loop; costs resident memory (every mapping '
              'is faulted in: about 4x per node process, measured)', kind='bool'),
    # Initial state (Table 3-1)
    ParamSpec('initial.joint_angles', [PI / 3.5, PI / 3], 'absolute link angles (q1, q2) at '
              't = 0', 'rad', kind='double_array', length=2, low=-2 * PI, high=2 * PI,
              nodes=('plant_simulator',)),
    ParamSpec('initial.base_displacement', 0.0, 'base displacement w(0)', 'm', low=-1.0,
              high=1.0),
    # Sensors (plant side)
    ParamSpec('sensors.fbg_rate', 500.0, 'FBG joint-angle sample rate', 'Hz', low=1.0,
              high=10000.0),
    ParamSpec('sensors.fbg_noise', 0.0, 'FBG bend noise, standard deviation', 'rad', low=0.0,
              high=1.0, nodes=('plant_simulator',)),
    ParamSpec('sensors.fbg_latency', 0.0, 'FBG latency (sample to publication)', 's',
              low=0.0, high=1.0),
    ParamSpec('sensors.fluoro_rate', 500.0, 'fluoroscopic base-displacement sample rate', 'Hz',
              low=0.1, high=10000.0),
    ParamSpec('sensors.fluoro_noise', 0.0, 'fluoroscopic w noise, standard deviation', 'm',
              low=0.0, high=0.1, nodes=('plant_simulator',)),
    ParamSpec('sensors.fluoro_latency', 0.0, 'fluoroscopy latency (sample to publication)',
              's', low=0.0, high=1.0),
    ParamSpec('sensors.seed', 1, 'seed of the sensor noise generator', kind='int', low=0,
              high=2**31 - 1, nodes=('plant_simulator',)),
    # Geometric growth source (growth.source: geometric; App. A-1, coil_deploy.core.growth.source).
    # Every mesh's sac axis is that of C_wall (neck midpoint -> dome midpoint, plane z = 0);
    # a dimension of 0 is taken from C_wall. Defaults of growth.geometric.* are
    # core.growth_geometric.CONICAL_SAC_COIL (w_col: the smallest safe value).
    ParamSpec('growth.mesh', 'conical_sac', 'aneurysm surface for Algorithm 2: conical_sac '
              '(frustum whose z = 0 section is C_wall), dome (sphere/ellipsoid on a neck), '
              'cylinder (the neck continued to the dome), file (growth.mesh_file)',
              kind='string', choices=('conical_sac', 'dome', 'cylinder', 'file'),
              nodes=_GEOM),
    ParamSpec('growth.mesh_file', '', 'closed triangle mesh (STL, OBJ, PLY) in the world '
              'frame when growth.mesh is file; relative paths from the working directory',
              kind='string', nodes=_GEOM),
    ParamSpec('growth.mesh_file_scale', 1.0, 'metres per unit of growth.mesh_file (0.001 '
              'for a file in mm)', 'm', low=1e-6, high=1e3, nodes=_GEOM),
    ParamSpec('growth.mesh_resolution', 48, 'vertices per circle of a generated mesh (even)',
              kind='int', low=8, high=512, nodes=_GEOM),
    ParamSpec('growth.mesh_neck_radius', 0.0, 'neck radius of dome, radius of cylinder; 0: '
              'half the neck width of C_wall', 'm', low=0.0, high=1.0, nodes=_GEOM),
    ParamSpec('growth.mesh_dome_radius', 0.0, 'equatorial semi-axis of dome; 0: half the '
              'dome width of C_wall', 'm', low=0.0, high=1.0, nodes=_GEOM),
    ParamSpec('growth.mesh_dome_height', 0.0, 'polar semi-axis of dome; 0: the dome radius '
              '(a sphere)', 'm', low=0.0, high=1.0, nodes=_GEOM),
    ParamSpec('growth.mesh_length', 0.0, 'neck-to-dome length of dome and cylinder; 0: the '
              'C_wall axis length', 'm', low=0.0, high=2.0, nodes=_GEOM),
    ParamSpec('growth.geometric.delta_theta', 0.025, 'helix preshape Delta_theta: turn per '
              'segment of the free coil (Algorithm 2)', 'rad', low=1e-6, high=PI, nodes=_GEOM),
    ParamSpec('growth.geometric.segment_length', 2e-3, 'virtual segment length Delta_l',
              'm', low=1e-5, high=0.1, nodes=_GEOM),
    ParamSpec('growth.geometric.segments', 1000, 'number of segments n_coil; the profile '
              'covers n_coil Delta_l of injected coil', kind='int', low=1, high=100000,
              nodes=_GEOM),
    ParamSpec('growth.geometric.d_col', 2e-3, 'collision distance d_col: every coil head '
              'keeps it from the wall', 'm', low=1e-6, high=0.1, nodes=_GEOM),
    ParamSpec('growth.geometric.w_col', 0.0, 'potential-collision distance w_col (Eq. A-1); '
              '0: max(d_col, Delta_l) + longest mesh edge, the smallest safe value', 'm',
              low=0.0, high=1.0, nodes=_GEOM),
    ParamSpec('growth.geometric.i_max', 60, 'collision checks per segment before the coil '
              'counts as stuck', kind='int', low=1, high=100000, nodes=_GEOM),
    ParamSpec('growth.geometric.alpha', 2.5, 'factor alpha of Eq. A-3 (phi = alpha x mean '
              'turn)', '', low=1e-6, high=1e3, nodes=_GEOM),
    ParamSpec('growth.geometric.n_prev', 60, 'segments the turn is averaged over (Eq. A-3); '
              'phi is 0 for the first n_prev segments', kind='int', low=1, high=100000,
              nodes=_GEOM),
)
SPEC_BY_NAME = {s.name: s for s in SPECS}


def specs_for(node: str) -> tuple[ParamSpec, ...]:
    """The parameters a node declares."""
    return tuple(s for s in SPECS if node in s.nodes)


class _RosYamlLoader(yaml.SafeLoader):
    """SafeLoader that reads 1e-3 and 1e5 as floats, as ROS 2's parameter-file parser
    does (YAML 1.1 wants a dot: 1.0e-3)."""


_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    __import__('re').compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$''', __import__('re').X),
    list('-+0123456789.'))


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def read_parameter_files(paths: Sequence[str | Path]) -> dict[str, dict[str, Any]]:
    """Read ROS 2 parameter files into {node name or '/**': {dotted name: value}}.

    Later files override earlier ones. Raises ScenarioError naming the file on a missing
    file, bad YAML or a layout that is not the ROS 2 parameter-file layout.
    """
    merged: dict[str, dict[str, Any]] = {}
    if not paths:
        raise ScenarioError('no scenario file given')
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise ScenarioError(f'{path}: scenario file not found')
        try:
            tree = yaml.load(path.read_text(), Loader=_RosYamlLoader)
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            problem = getattr(exc, 'problem', None) or 'syntax error'
            raise ScenarioError(f'{path}: not valid YAML{where}: {problem}') from None
        if not isinstance(tree, Mapping):
            raise ScenarioError(f'{path}: expected a mapping of node names to '
                                "'ros__parameters'")
        for node, body in tree.items():
            key = str(node).lstrip('/') if str(node) != '/**' else '/**'
            if key not in NODE_NAMES and key != '/**':
                raise ScenarioError(f"{path}: unknown node '{node}' (known: /**, "
                                    + ', '.join(NODE_NAMES) + ')')
            if not isinstance(body, Mapping) or 'ros__parameters' not in body:
                raise ScenarioError(f"{path}: node '{node}' has no 'ros__parameters' mapping")
            params = body['ros__parameters'] or {}
            if not isinstance(params, Mapping):
                raise ScenarioError(f"{path}: '{node}.ros__parameters' is not a mapping")
            merged.setdefault(key, {}).update(_flatten(params))
    return merged


def node_values(files: dict[str, dict[str, Any]], node: str) -> dict[str, Any]:
    """Values a node gets from the files: shared ``/**`` first, its own section over them."""
    values = dict(files.get('/**', {}))
    values.update(files.get(node, {}))
    return values


def coerce(spec: ParamSpec, value: Any, node: str = 'scenario') -> Any:
    """Check one value against its spec; return it in its canonical Python type."""
    where = f"{node}: parameter '{spec.name}'"
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ScenarioError(f'{where} = {value!r} has the wrong type: expected '
                                f'{spec.range_text()} ({spec.description})')
        return value
    if spec.kind == 'string':
        if not isinstance(value, str):
            raise ScenarioError(f'{where} = {value!r} has the wrong type: expected '
                                f'{spec.range_text()}')
        if spec.choices and value not in spec.choices:
            raise ScenarioError(f'{where} = {value!r} is not allowed: expected '
                                f'{spec.range_text()} ({spec.description})')
        return value
    if spec.kind == 'double_array':
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ScenarioError(f'{where} = {value!r} has the wrong type: expected '
                                f'{spec.range_text()} {spec.unit}')
        n = len(value)
        if spec.length and n != spec.length or (not spec.length and (n < 6 or n % 2)):
            raise ScenarioError(f'{where} = {list(value)!r} has {n} values: expected '
                                f'{spec.range_text()} ({spec.description})')
        return [_number(spec, v, where) for v in value]
    if spec.kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f'{where} = {value!r} has the wrong type: expected an integer '
                                f'in {spec.range_text()}')
        if (spec.low is not None and value < spec.low) or (spec.high is not None
                                                            and value > spec.high):
            unit = f' {spec.unit}' if spec.unit else ''      # exact: not {value:g}
            raise ScenarioError(f'{where} = {value} is out of range: allowed '
                                f'{spec.range_text()}{unit} ({spec.description})')
        return int(value)
    return _number(spec, value, where)


def _number(spec: ParamSpec, value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{where} = {value!r} has the wrong type: expected a number in '
                            f'{spec.range_text()} {spec.unit}'.rstrip())
    value = float(value)
    _check_range(spec, value, where)
    return value


def _check_range(spec: ParamSpec, value: float, where: str) -> None:
    if not math.isfinite(value):
        raise ScenarioError(f'{where} = {value} is not finite: allowed {spec.range_text()}')
    if (spec.low is not None and value < spec.low) or (spec.high is not None
                                                        and value > spec.high):
        unit = f' {spec.unit}' if spec.unit else ''
        raise ScenarioError(f'{where} = {value:g} is out of range: allowed '
                            f'{spec.range_text()}{unit} ({spec.description})')


def validate_values(values: Mapping[str, Any], node: str = 'scenario',
                    allow_unknown: bool = False) -> dict[str, Any]:
    """Complete ``values`` with defaults and check every entry; return the full mapping."""
    out: dict[str, Any] = {}
    known = {s.name for s in SPECS} | {'use_sim_time', 'realtime'}
    for name in values:
        if name not in known and not allow_unknown:
            raise ScenarioError(f"{node}: unknown parameter '{name}'")
    for spec in SPECS:
        value = values.get(spec.name, spec.default)
        out[spec.name] = coerce(spec, value, node)
    return out


@dataclass(frozen=True)
class Scenario:
    """All parameters of a run, validated; ``values`` is {dotted name: value}."""

    values: Mapping[str, Any]
    sources: tuple[str, ...] = field(default=())

    def __getitem__(self, name: str) -> Any:
        return self.values[name]


def load_scenario(paths: Iterable[str | Path]) -> Scenario:
    """Load and validate scenario files for the in-process simulation.

    Every node section is checked; the simulation then uses the shared values with each
    node's own overrides (plant: ``plant_simulator``, controllers: their sections).
    """
    paths = [Path(p) for p in paths]
    return scenario_from_files(read_parameter_files(paths), tuple(str(p) for p in paths))


def scenario_from_files(files: dict[str, dict[str, Any]], sources: tuple[str, ...] = ()
                        ) -> Scenario:
    """load_scenario on parameter files already read ({node or '/**': {dotted name:
    value}}, as read_parameter_files gives them): the same layering and checks."""
    merged: dict[str, Any] = {}
    for node in ('/**',) + NODE_NAMES:
        if node == '/**':
            vals = files.get('/**', {})
            validate_values(vals, node='/**')
        else:
            vals = node_values(files, node)
            validate_values(vals, node=node)
        merged.update(files.get(node, {}))
    # A node section may override a shared value for that node only (model mismatch);
    # the in-process simulation keeps them per node, see Scenario.for_node.
    full = validate_values(merged, node='scenario')
    scenario = Scenario(values=full, sources=sources)
    object.__setattr__(scenario, '_files', files)
    check_consistency(scenario)
    return scenario


def scenario_for_node(scenario: Scenario, node: str) -> dict[str, Any]:
    """The validated values ``node`` sees (shared values with its own section over them)."""
    files = getattr(scenario, '_files', None)
    if files is None:
        return dict(scenario.values)
    return validate_values(node_values(files, node), node=node)


def check_consistency(scenario: Scenario) -> None:
    """Rules that join several parameters; raises ScenarioError naming them."""
    v = scenario.values
    h = v['sim.time_step']
    steps = 1.0 / (v['control.rate'] * h)
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ScenarioError(f"parameter 'control.rate' = {v['control.rate']:g} Hz does not "
                            f"divide the physics rate 1/h = {1 / h:g} Hz")
    if v['force.target'] <= v['force.max']:
        raise ScenarioError(f"parameter 'force.target' = {v['force.target']:g} N is beyond "
                            f"'force.max' = {v['force.max']:g} N: the set point must be "
                            'smaller in magnitude than the yield force')
    if v['operator.injection_stop'] < v['operator.injection_start']:
        raise ScenarioError("parameter 'operator.injection_stop' is before "
                            "'operator.injection_start'")
    n = v['model.contact_plane']
    if math.hypot(n[0], n[1]) < 1e-9:
        raise ScenarioError("parameter 'model.contact_plane' is a zero vector")
    for sensor in ('fbg', 'fluoro'):
        period = 1.0 / v[f'sensors.{sensor}_rate'] + v[f'sensors.{sensor}_latency']
        if v['supervisor.sensor_timeout'] <= period:
            raise ScenarioError(f"parameter 'supervisor.sensor_timeout' = "
                                f"{v['supervisor.sensor_timeout']:g} s does not exceed the "
                                f"sample period plus latency of 'sensors.{sensor}_rate' and "
                                f"'sensors.{sensor}_latency' ({period:g} s): every sample "
                                'would count as stale')
    if v['faults.fbg_dropout_duration'] > 0 and \
            v['faults.fbg_dropout_start'] < 1.0 / v['sensors.fbg_rate']:
        raise ScenarioError(f"parameter 'faults.fbg_dropout_start' = "
                            f"{v['faults.fbg_dropout_start']:g} s is before the second FBG "
                            f"sample ({1.0 / v['sensors.fbg_rate']:g} s): a stream that never "
                            'delivered cannot be told stale')
    # Timeouts in order (README "Timeouts"): a recovery fires before the watchdog that
    # would break for the same cause
    if 'supervisor.first_output_timeout' in v and 'supervisor.heartbeat_timeout' in v and \
            v['supervisor.first_output_timeout'] < v['supervisor.heartbeat_timeout']:
        raise ScenarioError(f"parameter 'supervisor.first_output_timeout' = "
                            f"{v['supervisor.first_output_timeout']:g} s is less than "
                            f"'supervisor.heartbeat_timeout' = "
                            f"{v['supervisor.heartbeat_timeout']:g} s: a node's first output "
                            f"must be given at least as long as any later one")
    if v.get('graph.liveliness_lease', 0.0) > 0 and 'supervisor.node_silence' in v and \
            v['supervisor.node_silence'] <= v['graph.liveliness_lease']:
        raise ScenarioError(f"parameter 'supervisor.node_silence' = "
                            f"{v['supervisor.node_silence']:g} s is not longer than "
                            f"'graph.liveliness_lease' = {v['graph.liveliness_lease']:g} s: "
                            'a node would be declared lost before its lease could tell')
    if 'lockstep.stall_recovery' in v and 'supervisor.heartbeat_timeout' in v and \
            2.0 * v['lockstep.stall_recovery'] > v['supervisor.heartbeat_timeout']:
        raise ScenarioError(f"parameter 'lockstep.stall_recovery' = "
                            f"{v['lockstep.stall_recovery']:g} s is more than half of "
                            f"'supervisor.heartbeat_timeout' = "
                            f"{v['supervisor.heartbeat_timeout']:g} s: a stalled message would "
                            'not be repeated twice before the watchdog breaks for it')
    # the storage rule's noise allowance must cover the noise the plant's FBG has
    # (supervisor.storage_fbg_noise; the supervisor node does not see sensors.fbg_noise)
    if 'sensors.fbg_noise' in v and 'supervisor.storage_fbg_noise' in v and \
            v['sensors.fbg_noise'] > v['supervisor.storage_fbg_noise']:
        raise ScenarioError(f"parameter 'sensors.fbg_noise' = {v['sensors.fbg_noise']:g} rad "
                            "exceeds 'supervisor.storage_fbg_noise' = "
                            f"{v['supervisor.storage_fbg_noise']:g} rad: the storage-function "
                            'rule would break on the noise; raise the latter to at least the '
                            'former')
    flat = v['model.wall_polygon']
    wall_polygon(tuple(zip(flat[0::2], flat[1::2])))     # simple, convex, non-empty
