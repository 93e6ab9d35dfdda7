"""The plant's procedure: started by /plant/start (the orchestrator, once every node is
active), ended by the step (the scenario's duration, or post_break after a break), by
/plant/stop (the orchestrator interrupted) or by one of the plant's own stops
(ros/plant_stops.py); the final report on /diagnostics says how it ended.

A mixin of ros/nodes/plant_simulator.py's PlantSimulator: it starts the driver of the
node's mode (ros/plant_lockstep.py, ros/plant_realtime.py) and ends it."""

from __future__ import annotations

import time

from coil_deploy.contract import wire


class PlantProcedure:
    def _on_start(self, request, response):
        if not self.active:
            response.success, response.message = False, 'not active (lifecycle): activate first'
            return response
        if self.started:
            response.success, response.message = False, 'already started'
            return response
        self.started = True
        self.t_wall0 = time.monotonic()
        if self.realtime:
            self.start_realtime_loop()
        else:
            self.start_lockstep()
        response.success, response.message = True, 'started'
        return response

    def _on_stop(self, request, response):
        """End the procedure now (the orchestrator was interrupted): injection and base
        motion stop, the final report names the tick reached."""
        if not self.started or self.finished:
            response.success, response.message = False, 'not running'
            return response
        self.plant.stop()
        self._finish(outcome='interrupted')
        response.success, response.message = True, f'stopped at tick {self.plant.tick}'
        return response

    def _finish(self, outcome: str | None = None) -> None:
        """The procedure has ended: the final report (outcome, tick, the plant's own stop
        and its values, realtime figures) on /diagnostics; the bond closes in order."""
        self.finished = True
        self.bond.close()                   # an orderly end: the plant is not 'lost'
        k = self.plant.tick
        outcome = outcome or ('break' if self.plant.stopped else 'completed')
        for line in self.profile.report():
            print(line, flush=True)
        self.get_logger().info(f'procedure finished at t = {k * self.sched.h:.3f} s: {outcome}')
        values = [('finished', 'true'), ('outcome', outcome), ('tick', str(k))]
        if self.deadman_reason:
            values.append(('reason', self.deadman_reason))
            values += self.deadman_values
        if self.realtime:
            values += self._realtime_values()
        self.pub['/diagnostics'].publish(wire.diagnostics(self._ns(k), [wire.status_entry(
            self.STATUS_NAME, 0, f'procedure finished: {outcome}', values)]))

    def stop_loops(self) -> None:
        """Before the node is destroyed (run_node): the bond closes in order (SIGINT is
        not a loss), the realtime loop thread ends."""
        if getattr(self, 'bond', None) is not None:
            self.bond.close()
        self.stop_realtime_loop()
