"""The graph's nodes are managed (lifecycle) nodes, as ros2_control controllers and nav2
servers are: constructed (parameters declared and validated: a bad value refuses to
start), then configured (publishers, subscriptions, services, timers), then activated
(they publish and compute), by the orchestrator in order, plant last (app/orchestration.py),
or by hand through the standard lifecycle services (`ros2 lifecycle set /NODE configure`,
then `activate`). Nothing is published before activation.
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from coil_deploy.core.errors import ScenarioError

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """Subclasses create their endpoints in ``configure_endpoints()`` and start computing
    in ``activated()``; ``active`` gates every publication."""

    active = False
    configured = False

    def configure_endpoints(self) -> None:
        """Publishers, subscriptions, services and timers (on the configure transition)."""

    def activated(self) -> None:
        """What the node does once active (e.g. compute what needs no input yet)."""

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
        self.active = True
        self.activated()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return SUCCESS
