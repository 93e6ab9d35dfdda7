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
from rclpy.node import Node
from rclpy.clock import Clock as RosClock, ClockType
from std_msgs.msg import Bool

from coil_deploy.contract import wire
from coil_deploy.ros.common import (TickInputs, declare_mode, declare_scenario_parameters,
                                      repeating, stamp_ns, status_broken, subscribe, tick_of,
                                      topic_qos)
from coil_deploy.core.loop.schedule import Schedule

DIAGNOSTICS_PERIOD_S = 1.0


class ControlNode(Node):
    """Subclasses define ``ready(k) -> bool`` and ``compute(k, ns) -> list of (publisher,
    bytes or message)``; the base publishes, caches and schedules."""

    node_name = ''
    # Realtime: compute when the node's sensor sample arrives (one hop of latency) rather
    # than on a timer; the subclass calls realtime_input() from that callback.
    event_driven = False

    def __init__(self, **node_kwargs) -> None:
        super().__init__(self.node_name, **node_kwargs)
        self.values = declare_scenario_parameters(self, self.node_name)
        self.realtime = declare_mode(self)
        self.sched = Schedule.from_values(self.values)
        self.P = self.sched.period
        self.h_ns = self.sched.h_ns
        self.status = TickInputs()          # supervisor verdict by tick
        self.broken_latched = False
        self.next_tick = 0                  # the next control tick to compute
        h = self.values['sim.time_step']
        self.end_tick = self._ceil(int(round(self.values['scenario.duration'] / h)))
        self.post_break_ticks = int(round(self.values['sim.post_break_duration'] / h))
        self.break_tick = None
        self.done: dict[int, list] = {}
        self._early_diagnostics: list = []
        self.diag_every = max(1, int(round(DIAGNOSTICS_PERIOD_S / (self.P * self.sched.h))))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics',
                                              topic_qos('/diagnostics'))
        subscribe(self, '/safety/status', self._on_status)
        self.create_subscription(Bool, '/safety/break', self._on_break,
                                 topic_qos('/safety/break'))
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        if not self.realtime:
            self.stall_recovery = self.values['lockstep.stall_recovery']
            self.create_timer(self.stall_recovery / 4, self._check_stall, clock=steady)
        elif not self.event_driven:
            self.create_timer(1.0 / self.values['control.rate'], self._realtime_tick,
                              clock=steady)
        self._progress_wall = time.monotonic()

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

    def _on_break(self, msg: Bool) -> None:
        self.broken_latched = self.broken_latched or bool(msg.data)

    def on_start(self) -> None:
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
        if self.realtime:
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
        if not self.context.ok():           # a callback after shutdown began
            return
        for pub, data in outputs:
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
