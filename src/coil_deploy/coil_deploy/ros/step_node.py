"""A node that carries a core step object (core/loop/steps.py): decode, step, encode.

The step holds the node's logic; this carrier only subscribes its inputs (decoding the
few fields the step reads), publishes its outputs (through the encoder table of
bag/encoders.py) and drives it:

* lockstep (ControlNode): tick k is computed, in order, once every input the step
  requires for k has arrived;
* realtime: the step runs on the newest inputs, either on each sample of its trigger
  topic (k: that sample's tick since the first one, its stamp on the outputs, so the
  plant can measure sensor-to-command latency) or on a control-rate timer once the
  procedure runs (k: ticks since the supervisor's first verdict).
"""

from __future__ import annotations

import math
from typing import Any, Callable

from coil_deploy.bag.encoders import encode
from coil_deploy.bag.markers import RclpyBackend
from coil_deploy.contract.topics import BASE_JOINT, BY_NAME, FBG_JOINTS
from coil_deploy.core.loop.steps import DIAGNOSTICS, FBG, FLUORO, FORCE_ESTIMATE, GROWTH, \
    INJECTION, STATUS, TIP_TARGET, TORQUE, WDOT
from coil_deploy.ros.inputs import (TickInputs, joint_values, message_class, subscribe, vector_values)
from coil_deploy.ros.qos import node_qos
from coil_deploy.ros.control_node import ControlNode

def _first_of_vector(data: bytes) -> tuple[int, float]:
    """The x of a Twist/WrenchStamped: w-dot, the injection rate."""
    ns, v = vector_values(data, 6)
    return ns, v[0]


# What a step reads of each input topic: wire bytes -> (stamp ns, payload)
DECODERS: dict[str, Callable[[bytes], tuple[int, Any]]] = {
    FBG: lambda data: joint_values(data, FBG_JOINTS),
    FLUORO: lambda data: (lambda ns, v: (ns, v[0]))(*joint_values(data, (BASE_JOINT,))),
    GROWTH: lambda data: (lambda ns, v: (ns, v[0]))(*joint_values(data,
                                                                  ('coil_helix_length',))),
    TIP_TARGET: lambda data: (lambda ns, v: (ns, (v[0], v[1])))(*vector_values(data, 3)),
    INJECTION: _first_of_vector,
    WDOT: _first_of_vector,
    TORQUE: lambda data: joint_values(data, FBG_JOINTS, field=4),
    FORCE_ESTIMATE: lambda data: (lambda ns, f: (ns, -math.hypot(f[0], f[1])))(
        *vector_values(data, 6)),
}


class StepNode(ControlNode):
    """Subclasses name their ``inputs`` and ``outputs`` topics, the realtime ``trigger``
    (an input topic, or None for a timer) and build their step in ``make_step``."""

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    trigger: str | None = None
    # realtime, triggered: outputs carry the answered sample's stamp (the plant measures
    # sensor-to-command latency on it), or, False, the time they were computed
    stamp_with_sample = True

    def __init__(self, **node_kwargs) -> None:
        self.event_driven = self.trigger is not None
        super().__init__(**node_kwargs)
        self.step = self.make_step(self.values)
        self.stores = {topic: TickInputs() for topic in self.inputs}
        self.stores[STATUS] = self.status
        self.backend = RclpyBackend()
        self._origin: int | None = None        # realtime: the first tick the step ran at

    def configure_endpoints(self) -> None:
        super().configure_endpoints()
        for topic in self.inputs:
            subscribe(self, topic, self._receiver(topic), self.liveliness_callback(topic))
        self.pubs = {topic: self.pub_diag if topic == DIAGNOSTICS else self.create_publisher(
            message_class(BY_NAME[topic].type), topic, node_qos(self, topic))
            for topic in self.outputs}

    def make_step(self, values):
        raise NotImplementedError

    def liveliness_callback(self, topic: str):
        """``callback(topic, event)`` for the liveliness of ``topic``'s writers, or None."""
        return None

    def on_sample(self, topic: str, ns: int, payload) -> None:
        """Every decoded sample on arrival, before it is kept (the supervisor's checks)."""

    def _receiver(self, topic: str):
        decode = DECODERS[topic]

        def receive(data: bytes) -> None:
            ns, payload = decode(data)
            self.on_sample(topic, ns, payload)
            self.stores[topic].put(self.tick_ns(ns), payload)
            self.on_input()
            if topic == self.trigger:
                self.realtime_input()
        return receive

    def requirements(self, k: int) -> list:
        return [(topic, self.stores[topic], tick) for topic, tick in self.step.requirements(k)]

    def compute(self, k: int, ns: int) -> list:
        inputs = {topic: store.get(tick) for topic, store, tick in self.requirements(k)}
        for topic, tick in self.step.held(k):
            store = self.stores[topic]
            value = store.get(tick)
            inputs[topic] = value if value is not None else store.latest()
        return self._encoded(ns, self.step.step(k, inputs))

    def compute_realtime(self, ns: int) -> list:
        if self.trigger is not None:
            tick = self.stores[self.trigger].latest_tick
            if tick is None:
                return []
            if self.stamp_with_sample:
                ns = tick * self.h_ns               # the sample these outputs answer
        else:
            if self.status.latest_tick is None:
                return []                           # the procedure has not started
            tick = self.tick_ns(ns)
        self._origin = tick if self._origin is None else self._origin
        inputs = {topic: store.latest() for topic, store in self.stores.items()
                  if store.latest_tick is not None}
        inputs[STATUS] = self.broken_before(0)
        return self._encoded(ns, self.step.step_newest(tick - self._origin, tick * self.sched.h,
                                                       inputs))

    def _encoded(self, ns: int, outputs: dict[str, Any]) -> list:
        return [(self.pubs[topic], encode(topic, ns, payload, self.backend))
                for topic, payload in outputs.items()]
