"""Base of the nodes that compute once per control tick (all but the plant).

Lockstep: the node computes the control ticks 0, P, 2P, ... in order, each as soon as
the inputs the schedule requires for it (``requirements``) have arrived; those inputs
determine the outputs, so the result does not depend on arrival order. Nodes whose
inputs are all from the tick before (growth estimator, operator) thus run ahead of the
plant, off its critical path, and compute tick 0 at start-up (their outputs are transient
local, so a reader that matches later still gets them). /clock, under use_sim_time, only
gives the node its ROS time. Stall recovery: a node waiting a second (steady clock) for
an input repeats its outputs of the last two ticks (in case a reader missed them) and
logs what it waits for. Realtime: a wall timer at the control rate computes with the
newest inputs (commands held between arrivals).
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RosClock, ClockType

from coil_deploy.core.params.views import params
from coil_deploy.contract import wire
from coil_deploy.contract.topics import BOND_ORCHESTRATOR, BOND_PLANT
from coil_deploy.ros.bond import BondServer, BondWatch
from coil_deploy.ros.inputs import (TickInputs, bool_value, stamp_ns, status_broken, subscribe, tick_of)
from coil_deploy.ros.parameters import declare_mode, declare_scenario_parameters
from coil_deploy.ros.publications import repeating
from coil_deploy.ros.qos import topic_qos
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.ros.managed import ManagedNode

DIAGNOSTICS_PERIOD_S = 1.0


class ControlNode(ManagedNode):
    """Subclasses define ``ready(k) -> bool`` and ``compute(k, ns) -> list of (publisher,
    bytes or message)``; the base publishes, caches and schedules."""

    node_name = ''
    # Realtime: compute when the node's sensor sample arrives (one hop of latency) rather
    # than on a timer; the subclass calls realtime_input() from that callback.
    event_driven = False

    def __init__(self, **node_kwargs) -> None:
        super().__init__(self.node_name, **node_kwargs)
        self.values = declare_scenario_parameters(self, self.node_name)
        self.p = params(self.values)          # typed, frozen (core/params/views.py)
        self.realtime = declare_mode(self)
        self.sched = Schedule.from_values(self.values)
        self.P = self.sched.period
        self.h_ns = self.sched.h_ns
        self.status = TickInputs()          # supervisor verdict by tick
        self.broken_latched = False
        self.next_tick = 0                  # the next control tick to compute
        h = self.p.sim.time_step
        self.end_tick = self._ceil(int(round(self.p.scenario.duration / h)))
        self.post_break_ticks = int(round(self.p.sim.post_break_duration / h))
        self.break_tick = None
        self.done: dict[int, list] = {}
        self._early_diagnostics: list = []
        self.diag_every = max(1, int(round(DIAGNOSTICS_PERIOD_S / (self.P * self.sched.h))))
        self.stall_recovery = self.p.lockstep.stall_recovery
        self._progress_wall = time.monotonic()

    def configure_endpoints(self) -> None:
        """The endpoints every control node has; subclasses add theirs after these."""
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              topic_qos('/diagnostics'))
        subscribe(self, '/safety/status', self._on_status)
        subscribe(self, '/safety/break', self._on_break)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        # process bonds (ros/bond.py): the plant's death stops this node's commands at
        # once (``_publish``); the orchestrator's ends this process
        self.plant_bond, self.orchestrator_bond = BondWatch(BOND_PLANT), \
            BondWatch(BOND_ORCHESTRATOR)
        self.plant_lost_reported = False
        # this node's own bond: the supervisor learns of its death at once (a stalled
        # process keeps it; closed with a goodbye on an orderly stop, ``on_exit``)
        self.own_bond = BondServer(self.node_name)
        self.safety_untrusted = ''          # a foreign writer on /safety/*: its finding
        self.create_timer(0.01, self._watch_bonds, clock=steady)
        if not self.realtime:
            self.create_timer(self.stall_recovery / 4, self._check_stall, clock=steady)
        elif not self.event_driven:
            self.create_timer(1.0 / self.p.control.rate, self._realtime_tick,
                              clock=steady)

    def _ceil(self, tick: int) -> int:
        """The first control tick at or after ``tick`` (where the plant ends)."""
        return -(-tick // self.P) * self.P

    # -- helpers for subclasses ------------------------------------------------------
    def tick(self, msg) -> int:
        return tick_of(stamp_ns(msg), self.h_ns)

    def broken_before(self, k: int) -> bool | None:
        """The supervisor's verdict of tick k - P (False at the first tick; None: not yet
        arrived). In realtime the newest verdict or the latched break."""
        if self.realtime:
            return bool(self.status.latest()) or self.broken_latched
        prev = self.sched.previous(k)
        return False if prev is None else self.status.get(prev)

    def diagnostics(self, ns: int, level: int, message: str, values=()) -> bytes:
        return wire.diagnostics(ns, [wire.status_entry(self.node_name, level, message,
                                                       values)])

    # -- scheduling --------------------------------------------------------------------
    def _on_status(self, data: bytes) -> None:
        ns, broken = status_broken(data)
        k = tick_of(ns, self.h_ns)
        self.status.put(k, broken)
        while self._early_diagnostics:
            self.pub_diag.publish(self._early_diagnostics.pop(0))
        if broken and self.break_tick is None:
            self.break_tick = k            # the run ends post_break_duration later
            self.end_tick = min(self.end_tick, self._ceil(k + self.post_break_ticks))
        self.on_input()

    def tick_ns(self, ns: int) -> int:
        return tick_of(ns, self.h_ns)

    def _on_break(self, data: bytes) -> None:
        self.broken_latched = self.broken_latched or bool_value(data)

    # -- trust and process loss ----------------------------------------------------------
    def on_foreign_writer(self, finding) -> None:
        """A foreign writer (ros/writers.py). On /safety/* the verdicts can no longer be
        trusted: stop commanding (``_publish`` sends diagnostics only from now on)."""
        if finding.topic.startswith('/safety/') and not self.safety_untrusted:
            self.safety_untrusted = finding.text
            self.get_logger().error(f'commands stopped: {finding.text}')

    def commands_stopped(self) -> bool:
        return self.plant_bond.lost or bool(self.safety_untrusted)

    def on_exit(self) -> None:
        """Stopping in order (run_node at exit): the watchers are told, not alarmed."""
        bond = getattr(self, 'own_bond', None)
        if bond is not None:
            bond.close()

    def _watch_bonds(self) -> None:
        """10 ms: connect the bonds; report a loss (the commands stopped already)."""
        self.plant_bond.poll()
        self.orchestrator_bond.poll()
        if self.plant_bond.lost and not self.plant_lost_reported:
            self.plant_lost_reported = True
            self.on_plant_lost(time.monotonic() - self.plant_bond.lost_at)
        if self.orchestrator_bond.lost:
            self.on_orchestrator_lost()

    def on_plant_lost(self, ago: float) -> None:
        """The plant's process is gone (its bond closed): no command is sent any more."""
        self.get_logger().error(f'plant_lost: the plant_simulator process is gone (its bond '
                                f'socket closed {ago * 1e3:.0f} ms ago): commands stopped')
        if self.context.ok():
            self.pub_diag.publish(self.diagnostics(self.get_clock().now().nanoseconds, 2,
                                                   'plant_lost: commands stopped',
                                                   [('plant_lost', 'true')]))

    def on_orchestrator_lost(self) -> None:
        """bringup.py (and the recorder it holds) is gone: nobody will stop this process;
        leave once the plant has stopped the procedure (it watches the same bond)."""
        if time.monotonic() - self.orchestrator_bond.lost_at < 1.0:
            return
        stop = self.__dict__.get('stop_event')
        if stop is not None and not stop.is_set():
            self.get_logger().error('orchestrator_lost: bringup.py is gone: exiting')
            stop.set()

    def activated(self) -> None:
        """Compute what needs no input yet (tick 0 of the operator and the estimator)."""
        self.on_input()

    def _check_stall(self) -> None:
        """Waiting lockstep.stall_recovery for an input: repeat the last outputs, say what
        is missing.
        Only once the procedure runs (a supervisor verdict has arrived): before the plant
        starts, waiting is normal."""
        if time.monotonic() - self._progress_wall < self.stall_recovery \
                or self.status.latest_tick is None:
            return
        if self.next_tick > self.end_tick:
            return
        k = self.next_tick
        with repeating(self):
            for tick in (k - 2 * self.P, k - self.P):
                if tick in self.done:
                    self._publish(self.done[tick])
        missing = self.missing(k)
        if missing:
            self.get_logger().warning(f'lockstep: tick {k} waiting for: ' + ', '.join(missing))
        self._progress_wall = time.monotonic()

    def on_input(self) -> None:
        """Compute every control tick whose inputs are complete, in order."""
        if self.realtime or not self.active:
            return
        while self.next_tick <= self.end_tick and self.ready(self.next_tick):
            k = self.next_tick
            outputs = self.compute(k, k * self.h_ns)
            self._publish(outputs)
            self.done[k] = outputs
            self.done.pop(k - 4 * self.P, None)
            self.next_tick = k + self.P
            self._progress_wall = time.monotonic()

    def _publish(self, outputs) -> None:
        if not self.context.ok() or not self.active:   # shutting down, or not active
            return
        stopped = self.node_name != 'safety_supervisor' and self.commands_stopped()
        for pub, data in outputs:
            if stopped and pub is not self.pub_diag:
                continue                    # the plant is gone, or the verdicts untrusted
            if pub is self.pub_diag and self.status.latest_tick is None:
                # before the procedure starts (a node that runs ahead computes tick 0 at
                # start-up) a volatile /diagnostics message may reach no reader yet: it
                # goes out with the first verdict, when the graph is connected
                self._early_diagnostics.append(data)
                continue
            pub.publish(data)

    def realtime_input(self) -> None:
        """Realtime, event-driven: compute now with the newest inputs."""
        if self.realtime and self.event_driven:
            self._realtime_tick()

    def _realtime_tick(self) -> None:
        if not self.active:
            return
        ns = self.get_clock().now().nanoseconds
        outputs = self.compute_realtime(ns)
        if outputs:
            self._publish(outputs)

    # -- to override -------------------------------------------------------------------
    def ready(self, k: int) -> bool:
        return all(store.get(tick) is not None for _, store, tick in self.requirements(k))

    def compute(self, k: int, ns: int) -> list:
        raise NotImplementedError

    def compute_realtime(self, ns: int) -> list:
        return []

    def missing(self, k: int) -> list[str]:
        """What tick k still waits for (for the stall warning)."""
        return [f'{name}@{tick}' for name, store, tick in self.requirements(k)
                if tick is not None and store.get(tick) is None]

    def requirements(self, k: int) -> list:
        """(name, store, tick) the node needs for tick k; used by ``missing``."""
        return []
