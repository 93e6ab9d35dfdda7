"""The core's fast paths (issue 14 item 5) give bitwise the numbers of the plain code.

Each speed-up is checked against a plain reference computation with ==: the caches
(x*/IK/Q_free per (t_c, w), Delta_w per (x*, w), C_join vertices per w) against fresh
computation, the storage rule's column sums and kappa comprehensions against the
straightforward sums and loop it replaced, the supervisor's and the sensor checks'
inline passing tests against the rule functions, the translated C_cat against shapely's
affinity.translate, and the compiled kernel's one-array entry against the Python RK4.
The fused in-process loop against the reference scheduler: test_fused_loop.py.
"""

from __future__ import annotations

import math
import pickle
import random
from pathlib import Path

import pytest
from shapely import affinity

from coil_deploy.core.control import base as base_mod
from coil_deploy.core.control.constraints import FeasibleRegion, polygon_points
from coil_deploy.core.control.joint import JointController, target_tip
from coil_deploy.core.loop import simulation
from coil_deploy.core.model.kinematics import exact_key, inverse_kinematics, tip_position
from coil_deploy.core.params.table import load_scenario
from coil_deploy.core.plant import kernel
from coil_deploy.core.safety import storage as storage_mod
from coil_deploy.core.safety import supervisor as sup_mod
from coil_deploy.core.safety.sensor_checks import SensorStream, limits_from_values

ROOT = Path(__file__).resolve().parents[1]
R4A = ROOT / 'config' / 'r4a_deployment.yaml'


def bits(x) -> bytes:
    return pickle.dumps(x, protocol=4)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Inputs and results of the joint, base and supervisor cores over a short R4-A run
    with FBG noise, a plant mismatch and growth (every rule path that runs at rest and
    while the target moves)."""
    overlay = tmp_path_factory.mktemp('cfg') / 'overlay.yaml'
    overlay.write_text(
        '/**:\n  ros__parameters:\n    scenario:\n      duration: 7.0\n'
        '    operator:\n      injection_start: 1.0\n      injection_stop: 4.0\n'
        'base_controller:\n  ros__parameters:\n    base:\n      start_time: 1.0\n'
        'plant_simulator:\n  ros__parameters:\n    sensors:\n      fbg_noise: 0.0005\n'
        '    model:\n      wall_stiffness: 10.8\n')
    log = {'joint': [], 'base': [], 'check': [], 'storage': []}
    orig = (JointController.update, base_mod.BaseController.update,
            sup_mod.Supervisor.check, storage_mod.StorageMonitor.update)

    def joint(self, *a):
        r = orig[0](self, *a)
        log['joint'].append((a, r))
        return r

    def base(self, *a):
        r = orig[1](self, *a)
        log['base'].append((a, r))
        return r

    def check(self, inp):
        feasible = self.state.target_was_feasible
        r = orig[2](self, inp)
        log['check'].append((inp, feasible, r))
        return r

    def storage(self, *a):
        r = orig[3](self, *a)
        log['storage'].append((a, r, self.rise, self.limit, self.value, list(self.v_min)))
        return r

    mp = pytest.MonkeyPatch()
    mp.setattr(JointController, 'update', joint)
    mp.setattr(base_mod.BaseController, 'update', base)
    mp.setattr(sup_mod.Supervisor, 'check', check)
    mp.setattr(storage_mod.StorageMonitor, 'update', storage)
    try:
        scenario = load_scenario([R4A, overlay])
        outcome = simulation.run(scenario)
        nodes = simulation.NodeSet(scenario)
    finally:
        mp.undo()
    assert outcome.completed, outcome.break_reason
    return nodes, log


def test_cached_joint_law_equals_fresh_computation(recorded):
    nodes, log = recorded
    m, f_star = nodes.joint.model, nodes.joint.f_star
    hits = 0
    for i, (args, r) in enumerate(log['joint']):
        fresh = JointController(m, f_star).update(*args)       # empty cache
        assert bits(fresh) == bits(r), f'joint update {i}: {fresh} != {r}'
        hits += i > 0 and exact_key(*args[3:1:-1]) == exact_key(*log['joint'][i - 1][0][3:1:-1])
    assert hits > 100, 'the run never repeated (t_c, w): the cache was not exercised'


def test_cached_delta_w_equals_fresh_computation(recorded):
    nodes, log = recorded
    b = nodes.base
    for i, (args, r) in enumerate(log['base']):
        fresh = base_mod.BaseController(b.model, b.region, b.beta, b.epsilon, b.start_time,
                                        b.enabled, b.method, b.tolerance).update(*args)
        assert bits(fresh) == bits(r), f'base update {i}: {fresh} != {r}'


def reference_check(sup, inp, feasible: bool):
    """Supervisor.check as the rule functions state it, one after the other (the code the
    inline passing tests replaced); returns (reason, target_was_feasible)."""
    m = sup.model
    values = (*inp.bends, inp.w, inp.t_c, inp.force_estimate, *inp.commands)
    if not all(math.isfinite(v) for v in values):
        return 'non_finite', feasible
    x, y = target_tip(m, sup.f_star, inp.t_c, inp.w)
    ik = inverse_kinematics(m, x, y, inp.w)
    unreachable = sup_mod.target_unreachable(m, x, y, inp.w, ik)
    if unreachable and not feasible:
        if sup.break_on_unreachable:
            return unreachable, feasible
    elif sup.enforce_region:
        reason = sup_mod.target_outside_region(sup.region, x, y, inp.w, ik)
        if reason:
            return reason, feasible
        feasible = True
    lim = sup.limits
    reason = (sup_mod.force_beyond_margin(inp.force_estimate, sup.f_max, sup.margin)
              or sup_mod.command_out_of_range(inp.commands, lim.max_torque,
                                              lim.max_base_speed, lim.max_injection_rate)
              or sup_mod.bends_out_of_range(inp.bends[0], inp.bends[1], m.q_max,
                                            sup.bend_tolerance))
    if reason:
        return reason, feasible
    q1 = m.q0 + inp.bends[0]
    reason = sup_mod.tip_outside_wall(sup.region, *tip_position(m, q1, q1 + inp.bends[1],
                                                                 inp.w))
    if reason:
        return reason, feasible
    return ('storage' if sup.storage is not None and ik.in_range and len(inp.commands) == 4
            else None), feasible


def perturbed(inp, rng):
    """A supervisor input with one fault: a rule other than the storage one fails."""
    kind = rng.randrange(7)
    if kind == 0:
        return inp._replace(bends=(inp.bends[0], math.nan))
    if kind == 1:
        return inp._replace(force_estimate=-0.5)
    if kind == 2 and len(inp.commands) == 4:
        c = list(inp.commands)
        c[rng.randrange(4)] = rng.choice([5.0, -5.0, 1.0, -0.01])
        return inp._replace(commands=tuple(c))
    if kind == 3:
        return inp._replace(bends=(rng.choice([-0.2, 1.2, 0.5]), rng.choice([-0.2, 1.3])))
    if kind == 4:
        return inp._replace(t_c=rng.uniform(-0.05, 0.2))
    if kind == 5:
        return inp._replace(w=rng.uniform(-0.2, 0.2))
    return inp._replace(commands=inp.commands[-2:])


def test_supervisor_check_equals_its_rules(recorded):
    nodes, log = recorded
    sv = nodes.supervisor
    rng = random.Random(5)
    reasons = set()
    for i, (inp, feasible, r) in enumerate(log['check']):
        for case in (inp, perturbed(inp, rng)):
            sup = sup_mod.Supervisor(sv.model, sv.region, sv.f_star, sv.f_max, sv.margin,
                                     sv.bend_tolerance, sv.break_on_unreachable,
                                     sv.enforce_region,
                                     sup_mod.Limits(**{**sv.limits.__dict__,
                                                       'storage_rise': math.inf}))
            sup.state.target_was_feasible = feasible
            got = sup.check(case)
            want, want_feasible = reference_check(sup, case, feasible)
            if want == 'storage':
                want = None             # storage off here: compared in its own test
            if want == 'non_finite':
                assert got.startswith('non_finite_input'), (i, case, got)
            else:
                assert got == want, (i, case, got, want)
            assert sup.state.target_was_feasible == want_feasible, (i, case)
            reasons.add((got or 'none').split(':')[0])
    assert {'none', 'force_limit', 'command_out_of_range', 'bend_limit',
            'non_finite_input'} <= reasons, reasons


def reference_storage_update(mon, t, q, q_star, t_c, w):
    """The storage rule's fit and kappa comparison as plain sums and a loop (the code the
    column sums and comprehensions replaced), on a copy of the monitor's state."""
    prev = mon.prev
    if prev is not None and q == prev[1] and q_star == mon.q_ref:
        return None
    if prev is not None and t <= prev[0]:
        return None
    mon.prev = (t, q)
    mon.samples.append((t, q[0], q[1], t_c, w))
    ref = mon.q_ref
    if ref is None or max(abs(q_star[0] - ref[0]), abs(q_star[1] - ref[1])) > \
            mon.target_tolerance:
        mon.q_ref = q_star
        mon._restart(t)
    samples = mon.samples
    if len(samples) < mon.window or \
            sum(x[0] for x in samples) / len(samples) < mon.t_start - mon.delay:
        return None
    m = mon.model
    # the weights of a regular window are kept from its first occurrence (t_m shifted)
    times = [s[0] for s in samples]
    n = len(times)
    dt = (times[-1] - times[0]) / (n - 1)
    regular = all(abs(times[i + 1] - times[i] - dt) <= 1e-9 * max(dt, 1e-9)
                  for i in range(n - 1))
    key = (n, round(dt, 12))
    cache = mon.__dict__.setdefault('reference_weights', {})
    if regular and key in cache:
        c, d, off = cache[key]
        tm = times[0] + off
    else:
        c, d, tm = storage_mod.fit_weights(times)
        if regular:
            cache[key] = (c, d, tm - times[0])
    qh = (sum(ci * s[1] for ci, s in zip(c, samples)),
          sum(ci * s[2] for ci, s in zip(c, samples)))
    vh = (sum(di * s[1] for di, s in zip(d, samples)),
          sum(di * s[2] for di, s in zip(d, samples)))
    cc, dd, cd = (sum(x * x for x in c), sum(x * x for x in d),
                  sum(x * y for x, y in zip(c, d)))
    mid = samples[len(samples) // 2]
    dl, gdl = storage_mod.compression_and_gradient(m, qh, mid[3], mid[4])
    s = min(dl, 0.0) ** 2
    gw = (m.k_s * min(dl, 0.0) * gdl[0], m.k_s * min(dl, 0.0) * gdl[1])
    v = storage_mod.catheter_storage(m, qh, vh, mon.q_ref)
    mon.value = v
    gwq = mon.grad_w
    gwq.append((tm, gw))
    while gwq and gwq[0][0] < tm - mon.delay - 1e-12:
        gwq.popleft()
    p_d = max(vh[0] * (g[0] - gw[0]) + vh[1] * (g[1] - gw[1]) for _, g in gwq)
    if tm < mon.t_start + mon.delay:
        return None
    prev_tm, mon._prev_tm = mon._prev_tm, tm
    if prev_tm is not None and tm > prev_tm:
        mon.injected += max(p_d, 0.0) * (tm - prev_tm)
    sig2 = mon.noise * mon.noise
    (a1, a2), (b1, b2) = storage_mod.storage_gradient(m, qh, vh, mon.q_ref)
    sd = 0.0
    for kap in (mon.kappas[0], mon.kappas[-1]):
        e1 = a1 + kap * min(dl, 0.0) * gdl[0]
        e2 = a2 + kap * min(dl, 0.0) * gdl[1]
        A1, B1 = e1 + e2, b1 + b2
        var = sig2 * (A1 * A1 * cc + 2.0 * A1 * B1 * cd + B1 * B1 * dd
                      + e2 * e2 * cc + 2.0 * e2 * b2 * cd + b2 * b2 * dd)
        sd = max(sd, math.sqrt(max(var, 0.0)))
    ml2 = m.m * m.l * m.l
    e_two = 0.5 * sig2 * (dd * ml2 * (4.0 / 3.0 + 2.0 * 0.5 * math.cos(qh[1] - qh[0])
                                      + 2.0 / 3.0) + 2.0 * m.k * cc)
    mon.s_max = max(mon.s_max, s)
    z = storage_mod.NOISE_SIGMAS
    limit = mon.rise_limit + 0.25 * mon.dk * mon.s_max + z * z * e_two
    base = v - mon.injected
    rise = math.inf
    first = mon.v_min[0] == math.inf
    v_min = list(mon.v_min)
    for i, kap in enumerate(mon.kappas):
        vk = base + 0.5 * kap * s
        if not first:
            rise = min(rise, vk - z * sd - v_min[i])
        v_min[i] = min(v_min[i], vk + z * sd)
    mon.v_min = v_min
    if first:
        mon.rise, mon.limit = -math.inf, limit
        return None
    mon.rise, mon.limit = rise, limit
    return 'storage_rise' if rise > limit else None


def storage_pair(model, **options):
    return (storage_mod.StorageMonitor(model, 1e-4, 1e-6, **options),
            storage_mod.StorageMonitor(model, 1e-4, 1e-6, **options))


def compare_storage(fast, ref, args):
    r = fast.update(*args)
    want = reference_storage_update(ref, *args)
    assert (r is None) == (want is None), (args, r, want)
    state = lambda s: bits((s.rise, s.limit, s.value, s.injected, s.s_max, s.v_min,
                            s.t_start, s.q_ref))
    assert state(fast) == state(ref), args


def test_storage_rule_equals_plain_sums_on_the_run(recorded):
    nodes, log = recorded
    model, opts = nodes.supervisor.model, dict(nodes.supervisor.limits.storage_options)
    fast, ref = storage_pair(model, **opts)
    compared = 0
    for args, r, rise, limit, value, v_min in log['storage']:
        compare_storage(fast, ref, args)
        compared += math.isfinite(fast.rise)
    assert compared > 500, 'too few full evaluations of the rule to compare'


def test_storage_rule_equals_plain_sums_on_irregular_samples(recorded):
    model = recorded[0].supervisor.model
    rng = random.Random(11)
    for trial in range(12):
        opts = dict(noise=rng.choice([0.0, 1e-3]), mismatch=rng.choice([0.0, 0.2]),
                    delay=rng.choice([0.0, 0.002, 0.05]), window=rng.choice([3, 5, 21]))
        fast, ref = storage_pair(model, **opts)
        t, q, qs = 0.0, [0.9, 1.05], (0.95, 1.1)
        for i in range(250):
            t += rng.choice([0.002, 0.002, 0.001, 0.0031]) if trial % 2 else 0.002
            q = [q[0] + rng.gauss(0, 1e-3), q[1] + rng.gauss(0, 1e-3)]
            if rng.random() < 0.02:
                qs = (qs[0] + rng.gauss(0, 1e-3), qs[1])
            compare_storage(fast, ref, (t, tuple(q), qs, 0.05 + 1e-5 * i, -1e-5 * i))


def test_sensor_fast_check_agrees_with_the_reasons():
    v = load_scenario([R4A]).values
    rng = random.Random(3)
    for topic, n in (('/fbg/joint_states', 2), ('/fluoro/base_displacement', 1)):
        stream = SensorStream(limits_from_values(v, topic))
        stamp, values = 0.0, (0.1,) * n
        for i in range(3000):
            stamp += rng.choice([0.002, 0.002, 0.0005, 0.0, -0.002, math.nan])
            values = tuple(x + rng.choice([0.0, 1e-3, -1e-3, 0.3, math.inf, math.nan, 5.0])
                           for x in values)[:rng.choice([n, n, n - 1])]
            values = tuple(0.1 if not math.isfinite(x) or abs(x) > 1 else x for x in values) \
                if rng.random() < 0.5 else values
            if len(values) < n and rng.random() < 0.5:
                values = (0.1,) * n
            assert stream._check(stamp, values) == stream._reason(stamp, values), \
                (topic, stamp, values)
            if stream._reason(stamp, values) is None:
                stream.stamp, stream.values = stamp, values


def test_translated_catheter_region_equals_affinity_translate(recorded):
    region: FeasibleRegion = recorded[0].region_base
    rng = random.Random(2)
    for w in [0.0, -0.0, 1e-12, -0.3, 0.3] + [rng.uniform(-0.12, 0.12) for _ in range(200)]:
        want = affinity.translate(region.cat0, w * region.c0[0], w * region.c0[1])
        want = want.intersection(region.wall)
        got = region.at(w)
        assert got.wkb == want.wkb, w
        want_points = [(float(x), float(y)) for x, y in list(want.exterior.coords)[:-1]] \
            if want.geom_type == 'Polygon' else polygon_points(want)
        assert region.points_at(w) == want_points == region.points_at(w), w


def test_exact_key_tells_signed_zeros_apart():
    assert exact_key(0.0, 1.0) != exact_key(-0.0, 1.0)
    assert exact_key(0.5, 0.25) == exact_key(0.5, 0.25)
    # two NaNs are never equal (the same NaN object is: the same bits, a valid hit)
    assert exact_key(float('nan')) != exact_key(float('nan'))


def test_kernel_io_entry_equals_python_rk4(monkeypatch):
    """plant_steps_io (one array) against the Python RK4, through Plant.advance."""
    from coil_deploy.core.growth.rate import growth_from_values
    from coil_deploy.core.model.catheter import model_from_values
    from coil_deploy.core.plant.physics import plant_from_values
    values = load_scenario([R4A]).values
    monkeypatch.delenv('COIL_DEPLOY_KERNEL', raising=False)
    monkeypatch.setattr(kernel, '_tried', False)
    if kernel.load() is None:
        pytest.fail(f'compiled kernel unavailable: {kernel.why_not}')

    def states():
        model = model_from_values(values)
        plant = plant_from_values(values, model, growth_from_values(values))
        ctrl = JointController(model, values['force.target'])
        out = []
        for k in range(300):
            cmd = ctrl.update(plant.x[0], plant.x[1], plant.w, plant.growth.state.t_c, False)
            plant.command(tau=cmd.tau, wdot=-0.004, injection=0.005)
            plant.advance(1 + k % 3)
            st = plant.growth.state
            out.append(plant.x + (plant.w, st.t_c, st.m_c, st.injected))
        return out

    compiled = states()
    monkeypatch.setattr(kernel, '_lib', None)
    monkeypatch.setattr(kernel, '_tried', True)
    assert bits(states()) == bits(compiled)
