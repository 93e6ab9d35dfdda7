"""The graph's nodes are managed (lifecycle) nodes, as ros2_control controllers and nav2
servers are: constructed (parameters declared and validated: a bad value refuses to
start), then configured (publishers, subscriptions, services, timers), then activated
(they publish and compute), by the orchestrator in order, plant last (app/orchestration.py),
or by hand through the standard lifecycle services (`ros2 lifecycle set /NODE configure`,
then `activate`). Nothing is published before activation.

Activation waits (lifecycle.match_timeout, wall time) until each input's reader has
matched its writers (ros.inputs.unmatched_readers; lifecycle.await_writers: the wiring's,
or for a node run alone those on the domain), and each output's writer its readers (the
wiring's, the recorder's with lifecycle.await_recorder, any its graph shows:
ros.inputs.unmatched_subscribers), each counted on that endpoint's own side: the first
lockstep samples are volatile, and one sent before both ends of a pair matched is lost
for that reader (discovery is not symmetric). A node whose endpoints stay unmatched
refuses activation, naming them, and stays inactive (a retry can activate it). The
orchestrator needs no settling sleep before activating.
"""

from __future__ import annotations

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

RCLError = _rclpy.RCLError

from coil_deploy.core.errors import ScenarioError
from coil_deploy.ros.log_cache import warm_caller_lookup

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
MATCH_POLL_S = 0.005         # the matched counts are DDS's own: polling needs no spinning


class ManagedNode(LifecycleNode):
    """Subclasses create their endpoints in ``configure_endpoints()`` and start computing
    in ``activated()``; ``active`` gates every publication."""

    active = False
    configured = False

    def configure_endpoints(self) -> None:
        """Publishers, subscriptions, services and timers (on the configure transition)."""

    def activated(self) -> None:
        """What the node does once active (e.g. compute what needs no input yet)."""

    def _LifecycleNodeMixin__change_state(self, transition_id: int) -> TransitionCallbackReturn:
        """rclpy 7.1.6 raises from the ~/change_state service callback on a transition that
        the current state does not have (a repeated `ros2 lifecycle set /NODE configure`, or
        a retried request arriving late), which ends the node's spin with a FATAL error;
        here it is refused with a warning instead, and the node stays where it was."""
        try:
            return LifecycleNode._LifecycleNodeMixin__change_state(self, transition_id)
        except RCLError as exc:
            label = self._state_machine.current_state[1]
            self.get_logger().warning(f'lifecycle transition {transition_id} refused in state '
                                      f'{label}: {exc}')
            return FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.configured:
            return SUCCESS
        try:
            self.configure_endpoints()
        except ScenarioError as exc:
            self.get_logger().error(f'configure refused: {exc}')
            return FAILURE
        self.configured = True
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        from coil_deploy.ros.inputs import unmatched_readers, unmatched_subscribers
        values = getattr(self, 'values', {})
        timeout = float(values.get('lifecycle.match_timeout', 10.0))
        expect = str(values.get('lifecycle.await_writers', 'wiring'))
        recorder = bool(values.get('lifecycle.await_recorder', False))
        readers = getattr(self, 'input_subscriptions', {})

        def unmatched():
            return (unmatched_readers(self, readers, expect),
                    unmatched_subscribers(self, expect, recorder))
        t0 = time.monotonic()
        left = unmatched()
        while any(left) and time.monotonic() - t0 < timeout:
            time.sleep(MATCH_POLL_S)
            left = unmatched()
        inputs, outputs = left
        if inputs or outputs:
            alone = ("; a node run without the graph's other nodes: "
                     "-p lifecycle.await_writers:=present") if expect == 'wiring' else ''
            text = '; '.join(
                ([f"these inputs' readers have not matched their writers: "
                  f"{'; '.join(inputs)}"] if inputs else [])
                + ([f"these outputs' writers have not matched their readers: "
                    f"{'; '.join(outputs)}"] if outputs else []))
            self.get_logger().error(f'activate refused: after lifecycle.match_timeout = '
                                    f'{timeout:g} s {text}{alone}')
            return FAILURE
        waited = time.monotonic() - t0
        if waited > 0.05:
            self.get_logger().info(f'activation waited {waited * 1e3:.0f} ms for its '
                                   'readers and writers to match')
        self.active = True
        self.activated()
        warm_caller_lookup()            # a first log line in a callback costs 0.5 s cold
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return SUCCESS
