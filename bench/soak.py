#!/usr/bin/env python3
"""Soak: many nominal runs through the real graph, each with a bystander, zero false breaks.

    python bench/soak.py [--lockstep-runs 100] [--realtime-runs 5] [--duration 2.0]
        [--realtime-duration 25] [--noise 0.001] [--out runs/soak] [--max-wall 7200]
        [--rt-priority 50]

Runs launch_scripts/bringup.py (recorded, no figures) N times on a short R3-A in lockstep
and M times on R4-A in realtime; every other run of each kind adds 1 mrad FBG noise
(plant_simulator sensors.fbg_noise, sensors.seed 7). During each run a bystander
(coil_deploy.ros.bystander) joins the run's domain, subscribes every design.md topic and
/rosout, listens 0.4-1 s and leaves, again and again (each time a new DDS participant, 0.3 s
apart) from start-up until the graph has gone; its QoS mode cycles topic / echo / default /
best_available (coil_deploy/ros/bystander.py), and in every other group of four runs it
runs on Fast DDS's defaults instead of the graph's profiles (an empty profiles file:
shared-memory ports, as rqt or `ros2 topic echo` of a full install have). These
scenarios are nominal, so any outcome but 'completed' (a break, even one after the
procedure's end, a failure, a timeout) is an unexpected break. Writes OUT/results.json (every run: outcome, break reason, wall time,
the bystander's joins, those wholly inside the run, the first ERROR of the logs and the
bystander's last join / subscribe / leave before it) and prints a table; OUT/runs/<run>/ keeps
each run's logs, summary.json and bystander.json (the bag only for unexpected breaks, or
with --keep-bags). Each completed realtime run's control quality is checked (F_e(T)
within 1 % of F*, max |Delta_w| <= 0.5 mm for t >= base start + 1 s). Exit 0 when there was
no unexpected break and no quality miss, 1 otherwise, 2 bad option.

When a run starts is not visible from outside (bringup is silent on a pipe), hence the
repeated joins; a join counts as inside the run when the first and last sensor samples it
received lie strictly inside the recorded run (the sensor topic is volatile: a join gets
no history), and the table says how many runs had one.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BRINGUP = ROOT / 'launch_scripts' / 'bringup.py'
R3A = ROOT / 'config' / 'r3a_force_regulation.yaml'
R4A = ROOT / 'config' / 'r4a_deployment.yaml'
QOS_CYCLE = ('topic', 'echo', 'default', 'best_available')
# the bystander's Fast DDS profiles: the graph's (ros/qos.py use_dds_profiles: loopback UDP)
# or Fast DDS's own defaults (shared-memory ports), four runs each in turn
BYSTANDER_DDS = ('packaged', 'fast-dds-defaults')
EMPTY_PROFILES = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
                  '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
TIMING_TOPIC = '/fbg/joint_states'     # volatile in every QoS mode: no history replayed
# First guesses of start-up (bringup launch -> plant started) and real-time factor,
# measured here (2 cores): replaced by the previous runs' measurements
GUESS_STARTUP_S = 7.0
GUESS_RTF = {'lockstep': 0.45, 'realtime': 1.0}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--lockstep-runs', type=int, default=100, help='short R3-A lockstep runs')
    ap.add_argument('--realtime-runs', type=int, default=5, help='R4-A realtime runs')
    ap.add_argument('--rt-priority', type=int, default=0, metavar='N',
                    help='bringup.py --rt-priority N for the realtime runs (0: normal '
                         'scheduling; on the 2-core machine of the README realtime R4-A '
                         'needs SCHED_FIFO, see "Where the time goes")')
    ap.add_argument('--duration', type=float, default=2.0,
                    help='simulated s of each lockstep R3-A run (default 2)')
    ap.add_argument('--realtime-duration', type=float, default=None,
                    help='simulated s of each realtime R4-A run (default: the scenario\'s)')
    ap.add_argument('--noise', type=float, default=0.001,
                    help='FBG noise (rad) of the noisy runs (default 0.001)')
    ap.add_argument('--seed', type=int, default=7, help='sensors.seed of the noisy runs')
    ap.add_argument('--out', default='runs/soak', help='output directory (default runs/soak)')
    ap.add_argument('--max-wall', type=float, default=7200.0,
                    help='no new run starts after this many s (default 7200)')
    ap.add_argument('--run-timeout', type=float, default=None,
                    help='wall s a run may take before it is stopped (default: 20 x its '
                         'simulated time + 90)')
    ap.add_argument('--keep-bags', action='store_true', help='keep every run\'s bag')
    ap.add_argument('--no-bystander', action='store_true',
                    help='the same runs without a bystander: the baseline that tells '
                         'what the bystander adds')
    ap.add_argument('--jitter-seed', type=int, default=0,
                    help='seed of the bystander\'s join-time jitter (default 0)')
    args = ap.parse_args(argv)
    bad = [f'--{n.replace("_", "-")} = {getattr(args, n)} must be >= 0'
           for n in ('lockstep_runs', 'realtime_runs', 'noise') if getattr(args, n) < 0]
    bad += [f'--{n.replace("_", "-")} = {getattr(args, n)} must be > 0'
            for n in ('duration', 'max_wall') if not getattr(args, n) > 0]
    if args.realtime_duration is not None and not args.realtime_duration > 0:
        bad.append(f'--realtime-duration = {args.realtime_duration} must be > 0')
    if not 0 <= args.rt_priority <= 99:
        bad.append(f'--rt-priority = {args.rt_priority}: allowed 0 (off) or 1..99')
    if args.lockstep_runs + args.realtime_runs == 0:
        bad.append('nothing to run: --lockstep-runs and --realtime-runs are both 0')
    if bad:
        ap.error('; '.join(bad))
    return args


def layer(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def make_layers(out: Path, args) -> dict[str, Path | None]:
    """The parameter files laid over the scenarios (later files win)."""
    d = out / 'layers'
    dur = '/**:\n  ros__parameters:\n    scenario:\n      duration: {}\n'
    return {
        'lockstep_duration': layer(d / 'lockstep_duration.yaml', dur.format(float(args.duration))),
        'realtime_duration': None if args.realtime_duration is None else layer(
            d / 'realtime_duration.yaml', dur.format(float(args.realtime_duration))),
        # the noise is the plant's (only plant_simulator declares sensors.*)
        'noise': layer(d / 'noise.yaml', 'plant_simulator:\n  ros__parameters:\n'
                       f'    sensors:\n      fbg_noise: {float(args.noise)}  # rad\n'
                       f'      seed: {int(args.seed)}\n'),
    }


def plan(args, layers) -> list[dict]:
    runs = []
    for kind, count, base in (('lockstep', args.lockstep_runs, R3A),
                              ('realtime', args.realtime_runs, R4A)):
        for i in range(count):
            noisy = i % 2 == 1
            files = [base, layers[f'{kind}_duration']] + ([layers['noise']] if noisy else [])
            runs.append({'name': f'{kind}-{i:03d}{"-noise" if noisy else ""}', 'kind': kind,
                         'noise': args.noise if noisy else 0.0,
                         'files': [str(f) for f in files if f is not None],
                         'qos': QOS_CYCLE[i % len(QOS_CYCLE)],
                         'bystander_dds': BYSTANDER_DDS[(i // 4) % 2],
                         'rt_priority': args.rt_priority if kind == 'realtime' else 0})
    return runs


def simulated_duration(files) -> float:
    from coil_deploy.core.params.table import load_scenario
    v = load_scenario([Path(f) for f in files]).values
    return v['scenario.duration'] + v['sim.post_break_duration']


class Timing:
    """Start-up delay and run wall time per kind, the median of the last runs measured."""

    def __init__(self) -> None:
        self.startup: dict[str, list[float]] = {'lockstep': [], 'realtime': []}
        self.rtf: dict[str, list[float]] = {'lockstep': [], 'realtime': []}

    def estimate(self, kind: str, sim_s: float) -> tuple[float, float]:
        su = self.startup[kind] or self.startup['lockstep'] or [GUESS_STARTUP_S]
        rtf = self.rtf[kind][-5:] or [GUESS_RTF[kind]]
        return statistics.median(su[-5:]), sim_s / statistics.median(rtf)

    def learn(self, kind: str, startup: float | None, rtf: float | None) -> None:
        if startup is not None and 0 < startup < 300:
            self.startup[kind].append(startup)
        if rtf:
            self.rtf[kind].append(rtf)


def bag_span(bag: Path) -> tuple[float, float] | None:
    """(start, end) of a bag in s of its log time (sim time in lockstep)."""
    import yaml
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return None
    start = info['starting_time']['nanoseconds_since_epoch'] * 1e-9
    return start, start + info['duration']['nanoseconds'] * 1e-9


def stop(proc: subprocess.Popen, grace: float = 25.0) -> None:
    """SIGINT (bringup stops its graph and keeps the bag), then SIGKILL."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def first_error(logs: Path) -> tuple[float, str] | None:
    """(time.time, 'node: text') of the earliest ERROR line of the run's node logs (the
    break, the dead-man's switch), from the ROS log stamps."""
    best = None
    for log in sorted(logs.glob('*.log')):
        try:
            lines = log.read_text().splitlines()
        except OSError:
            continue
        for line in lines:
            if line.startswith('[ERROR] ['):
                try:
                    stamp = float(line.split('] [', 2)[1])
                except (IndexError, ValueError):
                    continue
                if best is None or stamp < best[0]:
                    best = (stamp, f'{log.stem}: {line.split("]: ", 1)[-1]}')
                break
    return best


def tail(path: Path, lines: int = 3) -> str:
    try:
        return ' | '.join(path.read_text().strip().splitlines()[-lines:])
    except OSError:
        return ''


def run_one(run: dict, out: Path, timing: Timing, rng: random.Random, run_timeout) -> dict:
    from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
    rdir = out / 'runs' / run['name']
    if rdir.exists():
        shutil.rmtree(rdir)
    rdir.mkdir(parents=True)
    sim_s = simulated_duration(run['files'])
    startup, _ = timing.estimate(run['kind'], sim_s)
    # first join during start-up, then join and leave again and again until the graph has
    # gone: several joins and leaves fall inside the procedure whatever its timing
    join_after = startup * rng.uniform(0.3, 0.7)
    stay = rng.uniform(0.4, 1.0)
    limit = run_timeout if run_timeout is not None else 20.0 * sim_s + 90.0
    domain = claim_domain_id()                 # held by this process until released
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    argv = [sys.executable, str(BRINGUP), '--out', str(rdir / 'run'), '--no-report',
            '--timeout', f'{limit:.0f}']
    for f in run['files']:
        argv += ['--scenario', f]
    if run['kind'] == 'realtime':
        argv.append('--realtime')
        if run.get('rt_priority'):
            argv += ['--rt-priority', str(run['rt_priority'])]
    bys_argv = [sys.executable, '-m', 'coil_deploy.ros.bystander', '--topics', 'all',
                '/rosout', '--qos', run['qos'], '--join-after', f'{join_after:.3f}',
                '--stay', f'{stay:.3f}', '--pause', '0.3', '--repeat', '500',
                '--poll-graph', '1']
    bys_env = env
    if run.get('bystander_dds') == 'fast-dds-defaults':
        (rdir / 'fastdds_defaults.xml').write_text(EMPTY_PROFILES)
        bys_env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(rdir / 'fastdds_defaults.xml'))
    record = {'name': run['name'], 'kind': run['kind'], 'noise_rad': run['noise'],
              'bystander_qos': run['qos'], 'bystander_dds': run.get('bystander_dds'),
              'domain_id': domain,
              'bystander_first_join_after_s': round(join_after, 3),
              'bystander_stay_s': round(stay, 3)}
    record['load_before'] = round(os.getloadavg()[0], 2)
    launched = time.monotonic()
    with open(rdir / 'bringup.out', 'w') as o, open(rdir / 'bringup.err', 'w') as e:
        proc = subprocess.Popen(argv, stdout=o, stderr=e, env=env, cwd=ROOT,
                                start_new_session=True)
    # joins and leaves until bringup.py has gone (--until-idle ended after 3-7 joins in a
    # 30 s realtime run: a starved join that discovered nothing in its stay looked idle)
    bys_argv += ['--while-pid', str(proc.pid)]
    if getattr(run_one, 'no_bystander', False):
        bys_argv = [sys.executable, '-c', 'pass']          # a stand-in that joins nothing
        record['bystander_qos'] = None
    with open(rdir / 'bystander.json', 'w') as o, open(rdir / 'bystander.err', 'w') as e:
        bys = subprocess.Popen(bys_argv, stdout=o, stderr=e, env=bys_env, cwd=ROOT,
                               start_new_session=True)
    timed_out = False
    try:
        proc.wait(timeout=limit + 60.0)
    except subprocess.TimeoutExpired:
        timed_out = True
        stop(proc)
    try:
        bys.wait(timeout=max(5.0, join_after + 30.0 - (time.monotonic() - launched)))
    except subprocess.TimeoutExpired:
        stop(bys, grace=5.0)
    release_domain_id(domain)
    record['wall_s'] = round(time.monotonic() - launched, 3)
    record['exit_code'] = proc.returncode
    record['bystander_exit_code'] = bys.returncode
    try:
        summary = json.loads((rdir / 'run' / 'summary.json').read_text())
    except (OSError, ValueError):
        summary = {}
    record['outcome'] = 'timeout' if timed_out else summary.get('outcome', 'no summary')
    brk = summary.get('break') or {}
    record['break_time_s'] = brk.get('time')
    record['reason'] = brk.get('reason') or summary.get('failure') or (
        None if proc.returncode == 0 else tail(rdir / 'bringup.err'))
    record['run_wall_s'] = summary.get('wall_time_s')
    record['real_time_factor'] = summary.get('real_time_factor')
    record['lost_nodes'] = summary.get('lost_nodes')
    # nominal scenarios: a break even after the procedure's end (the supervisor still
    # watching while the plant stops) is one the procedure did not call for
    record['unexpected'] = not (proc.returncode == 0 and record['outcome'] == 'completed'
                                and not brk)
    if brk and record['outcome'] == 'completed':
        record['reason'] = f"{brk.get('reason')} (after the end: outcome completed)"
    record['quality'] = control_quality(summary, run['kind'])
    record['load_average_1min'] = [record.pop('load_before'), round(os.getloadavg()[0], 2)]
    # the bystander: what it received, and where in the run it was there
    try:
        report = json.loads((rdir / 'bystander.json').read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError):
        report = {}
    record['bystander_messages'] = sum(report.get('counts', {}).values())
    record['bystander_topics_heard'] = sum(1 for n in report.get('counts', {}).values() if n)
    span = bag_span(rdir / 'run' / 'bag')
    seen = report.get('topics', {}).get(TIMING_TOPIC, {})
    visits = report.get('visits', [])
    record['bystander_visits'] = len(visits)
    record['bystander_first_sample_s'] = record['bystander_last_sample_s'] = None
    record['visits_inside_run'] = 0
    if span and seen.get('first_stamp') is not None:
        first, last = seen['first_stamp'] - span[0], seen['last_stamp'] - span[0]
        record['bystander_first_sample_s'] = round(first, 4)      # run time
        record['bystander_last_sample_s'] = round(last, 4)
        # a visit wholly inside: joined after the start (its first sensor sample is a later
        # one: the topic is volatile) and left before the end
        record['visits_inside_run'] = sum(
            1 for v in visits if TIMING_TOPIC in v.get('stamps', {})
            and span[0] < v['stamps'][TIMING_TOPIC][0]
            and v['stamps'][TIMING_TOPIC][1] < span[1])
        rtf = record['real_time_factor']
        if rtf:
            timing.learn(run['kind'], seen['first_arrival'] - first / rtf - launched, rtf)
    elif record['real_time_factor']:
        timing.learn(run['kind'], None, record['real_time_factor'])
    record['joined_mid_run'] = record['visits_inside_run'] > 0
    # the first error of the run against the bystander's last join / subscribe / leave
    # before it (s after it), and whether the bystander was on the domain then
    err = first_error(rdir / 'run' / 'logs')
    record['first_error'] = err[1] if err else None
    if err and visits:
        events = [(v[f'{k}_wall'], f'{k} {i}') for i, v in enumerate(visits)
                  for k in ('joined', 'subscribed', 'left') if f'{k}_wall' in v]
        before = [e for e in events if e[0] <= err[0]]
        if before:
            t, what = max(before)
            record['first_error_after'] = {'event': what, 's': round(err[0] - t, 3)}
        else:
            record['first_error_after'] = {'event': 'none (before the first join)',
                                           's': round(err[0] - min(events)[0], 3)}
        record['bystander_on_domain_at_error'] = any(
            v['joined_wall'] <= err[0] <= v.get('left_wall', float('inf')) for v in visits)
    bag = rdir / 'run' / 'bag'
    if not record['unexpected'] and bag.exists() and not getattr(run_one, 'keep_bags', False):
        shutil.rmtree(bag)
    return record


# Control quality of a completed realtime R4-A run (issue 12 item 6): F_e at the end within
# 1 % of F*, and the base within 0.5 mm of the centre line from 1 s after it started moving
QUALITY_FORCE_PCT = 1.0
QUALITY_DELTA_W_M = 0.5e-3


def control_quality(summary: dict, kind: str) -> dict | None:
    """For a completed realtime run: F_e(T) error [% of F*], max |Delta_w| for t >=
    base start + 1 s [m], and whether both meet their limits; None otherwise."""
    from coil_deploy.analysis.metrics import force_error
    error = force_error(summary)
    if kind != 'realtime' or summary.get('outcome') != 'completed' or error is None:
        return None
    err = 100.0 * error
    dmax = (summary.get('delta_w') or {}).get('max_abs_after_start_plus_1s_m')
    return {'force_error_pct': round(err, 4), 'max_abs_delta_w_m': dmax,
            'ok': err <= QUALITY_FORCE_PCT and dmax is not None and dmax <= QUALITY_DELTA_W_M}


def table(records: list[dict]) -> str:
    rows = [('group', 'runs', 'completed', 'unexpected', 'runs w/ join inside', 'joins inside',
             'wall median s')]
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(f"{r['kind']} {'noise' if r['noise_rad'] else 'no noise'}",
                          []).append(r)
    groups['all'] = records
    for g, rs in groups.items():
        rows.append((g, str(len(rs)), str(sum(r['outcome'] == 'completed' and not r['unexpected']
                                               for r in rs)),
                     str(sum(r['unexpected'] for r in rs)),
                     str(sum(r['joined_mid_run'] for r in rs)),
                     str(sum(r['visits_inside_run'] for r in rs)),
                     f"{statistics.median(r['wall_s'] for r in rs):.1f}" if rs else '-'))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return '\n'.join('  '.join(c.ljust(w) for c, w in zip(row, widths)) for row in rows)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    if not out.is_absolute():
        out = ROOT / out
    out.mkdir(parents=True, exist_ok=True)
    run_one.keep_bags, run_one.no_bystander = args.keep_bags, args.no_bystander
    runs = plan(args, make_layers(out, args))
    timing, rng = Timing(), random.Random(args.jitter_seed)
    records, t0, skipped = [], time.monotonic(), 0
    for i, run in enumerate(runs):
        if time.monotonic() - t0 > args.max_wall:
            skipped = len(runs) - i
            print(f'soak: --max-wall {args.max_wall:.0f} s reached: {skipped} runs not started',
                  file=sys.stderr)
            break
        r = run_one(run, out, timing, rng, args.run_timeout)
        records.append(r)
        print(f"[{i + 1}/{len(runs)}] {r['name']}: {r['outcome']} (exit {r['exit_code']}), "
              f"{r['wall_s']:.1f} s; bystander {r['bystander_qos']} "
              f"({r.get('bystander_dds')}): {r['bystander_visits']} "
              f"joins ({r['visits_inside_run']} inside the run), {r['bystander_messages']} msgs"
              + (f"; UNEXPECTED: {r['reason']}" if r['unexpected'] else '')
              + (f"; F_e(T) {r['quality']['force_error_pct']:.2f} % off F*, max |dw| "
                 f"{1e3 * (r['quality']['max_abs_delta_w_m'] or float('nan')):.3f} mm"
                 + ('' if r['quality']['ok'] else ' QUALITY MISSED') if r.get('quality') else '')
              + (f" [{r['first_error_after']['s']:.3f} s after bystander "
                 f"{r['first_error_after']['event']}]" if r.get('first_error_after') else ''),
              flush=True)
        (out / 'results.json').write_text(json.dumps(results(args, records, skipped, t0),
                                                     indent=2) + '\n')
    res = results(args, records, skipped, t0)
    (out / 'results.json').write_text(json.dumps(res, indent=2) + '\n')
    print(table(records))
    for reason, n in res['unexpected_reasons'].items():
        print(f'unexpected ({n}x): {reason}')
    quality = res['realtime_quality']
    print(f"{res['runs']} runs, {res['unexpected_breaks']} unexpected breaks; realtime control "
          f"quality missed in {len(quality['missed'])} of {quality['checked']} completed runs; "
          f"{out / 'results.json'}")
    return 0 if res['unexpected_breaks'] == 0 and not quality['missed'] and not skipped else 1


def results(args, records, skipped, t0) -> dict:
    unexpected = [r for r in records if r['unexpected']]
    return {'config': {k: getattr(args, k) for k in (
                'lockstep_runs', 'realtime_runs', 'duration', 'realtime_duration', 'noise',
                'seed', 'max_wall', 'jitter_seed', 'no_bystander')},
            'runs': len(records), 'not_started': skipped,
            'completed': sum(not r['unexpected'] for r in records),
            'unexpected_breaks': len(unexpected),
            # the reason up to its first ':' (the rule), with the full texts per run below
            'unexpected_reasons': dict(Counter(str(r['reason']).split(':')[0]
                                               for r in unexpected)),
            # completed realtime runs whose control missed F_e within 1 % or |Delta_w| <= 0.5 mm
            'realtime_quality': {
                'checked': sum(r.get('quality') is not None for r in records),
                'missed': [r['name'] for r in records
                           if r.get('quality') is not None and not r['quality']['ok']]},
            'runs_with_a_join_inside': sum(r['joined_mid_run'] for r in records),
            'joins_inside_runs': sum(r['visits_inside_run'] for r in records),
            'bystander_heard_nothing': [r['name'] for r in records
                                        if not r['bystander_messages']],
            'wall_time_s': round(time.monotonic() - t0, 1),
            'per_run': records}


if __name__ == '__main__':
    sys.exit(main())
