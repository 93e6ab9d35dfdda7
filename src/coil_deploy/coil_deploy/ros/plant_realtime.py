"""The plant's realtime driver: physics on an absolute 1 ms wall-clock grid in its
own loop thread (ros/realtime.py DeadlineLoop), commands held between arrivals (ZOH), a
warm-up before the grid starts; every callback that touches the plant holds one lock.

A mixin of ros/nodes/plant_simulator.py's PlantSimulator, whose state it drives."""

from __future__ import annotations

import threading
import time

from coil_deploy.ros.profiling import realtime_report
from coil_deploy.ros.realtime import DeadlineLoop
from coil_deploy.ros.writers import guard_of

REALTIME_WARMUP_S = 0.5     # the longest warm-up before the 1 ms grid starts
WARMUP_ANSWERS = 25         # ... ended by this many FBG samples in a row answered
WARMUP_ANSWER_S = 0.002     # ... each within this time (one control period)


# the plant's callbacks that touch its state: in realtime each holds the loop's lock
LOCKED_CALLBACKS = ('_on_torque', '_on_wdot', '_on_injection', '_on_status', '_on_break',
                    '_on_stop', '_on_supervisor_liveliness')


class RealtimeDriving:
    def init_realtime(self) -> None:
        """The driver's state (in the constructor, both modes: the callbacks read it)."""
        # realtime: physics runs in its own loop thread (_realtime_pass); every callback
        # that touches the plant's state holds this lock, as each loop pass does
        self._rt_lock = threading.Lock()
        self._rt_loop, self._rt_thread = None, None
        if self.realtime:
            for name in LOCKED_CALLBACKS:
                setattr(self, name, self._locked(getattr(self, name)))
        self.latencies: list[float] = []        # sensor-to-command, at the plant (ms)
        self.late_steps = 0                     # loop passes with > 1 tick due
        self.steps = 0
        self.verdicts = 0                       # /safety/status arrivals (warm-up)

    def configure_realtime(self) -> None:
        """Absolute 1 ms deadlines (no drift) in a loop thread, not a timer
        (ros/realtime.py); the thread starts with /plant/start."""
        self._rt_loop = DeadlineLoop(self.h_ns, self._realtime_pass)

    def start_realtime_loop(self) -> None:
        self._rt_thread = threading.Thread(target=self._realtime_loop, daemon=True,
                                           name='plant_realtime_loop')
        self._rt_thread.start()

    def stop_realtime_loop(self) -> None:
        if self._rt_loop is not None:
            self._rt_loop.stop.set()
        if self._rt_thread is not None and self._rt_thread is not threading.current_thread():
            self._rt_thread.join(timeout=1.0)

    @property
    def wall_ns0(self) -> int:
        if not hasattr(self, '_wall_ns0'):
            self._wall_ns0 = self.get_clock().now().nanoseconds
        return self._wall_ns0

    def _locked(self, callback):
        def guarded(*args):
            with self._rt_lock:
                return callback(*args)
        return guarded

    def _realtime_loop(self) -> None:
        """The loop thread: SCHED_FIFO at realtime.priority (if set and allowed), then
        physics on the absolute 1 ms grid from t_wall0 until the procedure ends."""
        from coil_deploy.ros.realtime import configure_thread, warning_once
        p = self.p
        cpu, priority = p.realtime.cpu, p.realtime.priority
        # one above every node's executor: this loop alone has a deadline every 1 ms, and
        # a FIFO thread is not preempted by others of its own priority
        setup = configure_thread(min(99, priority + 1) if priority else 0,
                                 () if cpu < 0 else (cpu,), lock=p.realtime.lock_memory)
        # the executor thread's callbacks hand the GIL over within 0.2 ms, not 5 ms
        import sys
        sys.setswitchinterval(2e-4)
        self.rt_setup = setup.describe()
        warning = warning_once(setup)
        if warning:
            self.get_logger().warning(f'loop thread: {warning}')
        elif setup.priority and not setup.refused:
            self.get_logger().info(f'loop thread: {self.rt_setup}')
        # Warm-up on the initial state (the physics does not run yet): tick 0's samples go
        # out at the sensor rate, stamped with the wall time, until the graph answers each
        # within WARMUP_ANSWER_S (WARMUP_ANSWERS in a row), at most REALTIME_WARMUP_S; an
        # answer is a torque command and a supervisor verdict. The first samples through
        # each node cost tens of ms (first-call work, writer identity activation): on the
        # running grid that held commands back 30-60 ms and broke R4-A on bend_limit within
        # 0.1 s; counting the joint controller's answers alone, the supervisor was still
        # activating when the grid started and broke on sensor_stale (measured). The
        # plant's own writer identity activation (on the first verdict) once took 81 ms
        # of its executor thread after the grid had started (2026-12-19): the warm-up
        # also lasts until that activation is done
        period = self.sched.fbg.period * self.sched.h         # the FBG sample period
        identity = guard_of(self).ids
        t_warm = time.monotonic()
        answered = 0
        while time.monotonic() - t_warm < REALTIME_WARMUP_S and \
                (answered < WARMUP_ANSWERS or not identity.active) \
                and not self._rt_loop.stop.is_set():
            with self._rt_lock:
                self._wall_ns0 = self.get_clock().now().nanoseconds
                seen, verdicts = len(self.latencies), self.verdicts
                self._publish_tick()
            sent = time.monotonic()
            while (len(self.latencies) == seen or self.verdicts == verdicts) \
                    and time.monotonic() - sent < period:
                time.sleep(0.0002)
            answered = answered + 1 if time.monotonic() - sent < WARMUP_ANSWER_S else 0
            left = period - (time.monotonic() - sent)
            if left > 0:
                time.sleep(left)
        with self._rt_lock:             # the stamps' origin and the grid's, together
            self.warmup_ms = 1e3 * (time.monotonic() - t_warm)
            self._lat_from = len(self.latencies)    # the procedure's commands only
            self._wall_ns0 = self.get_clock().now().nanoseconds
            t0_ns = time.monotonic_ns()
        try:
            self._rt_loop.run(t0_ns=t0_ns)
        except Exception:               # the run must end, not hang without physics
            import traceback
            self.get_logger().error('realtime loop failed: ' + traceback.format_exc())
            with self._rt_lock:
                if not self.finished:
                    self.plant.stop()
                    self._finish(outcome='failed')

    def _realtime_pass(self, due: int) -> bool:
        """One loop pass: integrate the ticks wall time has made due (``due``: whole
        periods since the start); commands held (ZOH). False once the procedure ended."""
        with self._rt_lock:
            if self.finished:
                return False
            self._realtime_step(due)
            return not self.finished

    def _realtime_step(self, due: int) -> None:
        """Integrate to tick ``due``; commands held (ZOH). Holds _rt_lock."""
        # the newest commands (None: none yet, the plant holds what it has)
        self.plant.command(tau=self.torque.latest(), wdot=self.wdot.latest(),
                           injection=self.injection.latest())
        self._check_supervisor()
        self.check_orchestrator()
        if self.finished:
            return
        st = self.status.latest()
        how = self.deadman.silent(time.monotonic(), spoken=self.last_status_wall is not None,
                                  waiting_since=self.last_status_wall)
        if how and not self.plant.stopped:
            self._deadman(how)
        if st:
            self.step.stop(self.plant.tick)
        self.steps += 1
        if due - self.plant.tick > 1:
            self.late_steps += 1
        while self.plant.tick < due and not self.finished:
            self._publish_tick(self.step.advance(1))
            if self.step.finished():
                self._finish()

    def _realtime_values(self) -> list[tuple[str, str]]:
        """The realtime figures of the final report: latency at the plant, late ticks,
        the loop's deadline record."""
        import numpy as np
        values = []
        commands = self.latencies[getattr(self, '_lat_from', 0):]
        if commands:
            a = np.asarray(commands)
            values += [('latency_p50_ms', f'{np.percentile(a, 50):.4f}'),
                       ('latency_p99_ms', f'{np.percentile(a, 99):.4f}'),
                       ('latency_max_ms', f'{a.max():.4f}'), ('commands', str(a.size)),
                       ('late_tick_fraction', f'{self.late_steps / max(1, self.steps):.6f}')]
        if self._rt_loop is not None and self._rt_loop.passes:
            lag = 1e-6 * np.asarray(self._rt_loop.lateness_ns)
            if self.profile.on:                          # where the misses were
                for line in realtime_report(lag, commands):
                    print(line, flush=True)
            values += [('deadline_misses', str(self._rt_loop.deadline_misses)),
                       ('wakeup_lateness_max_ms', f'{lag.max():.4f}'),
                       ('warmup_ms', f'{getattr(self, "warmup_ms", 0.0):.1f}'),
                       ('loop_passes', str(self._rt_loop.passes)),
                       ('wakeup_lateness_p99_ms', f'{np.percentile(lag, 99):.4f}'),
                       ('realtime_setup', getattr(self, 'rt_setup', 'normal scheduling'))]
        return values
