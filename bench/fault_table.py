#!/usr/bin/env python3
"""Tabulate the fault-detection latencies test/test_faults.py measured (make faults).

    python bench/fault_table.py runs/faults/measurements.jsonl --out runs/faults/latency.json

Prints a Markdown table (fault, runs, median and worst latency in ms) for the README and
writes the same numbers as JSON. Exits 1 when a measurement missed its target (``target_ms``,
written by the tests' assert_latency): the latency targets are asserted here, in the
benchmark, where `make test` on a machine of unknown load checks them with slack.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('measurements', type=Path, help='JSON lines written by the tests')
    ap.add_argument('--out', type=Path, help='JSON summary to write')
    args = ap.parse_args(argv)
    by_fault: dict[str, list[dict]] = {}
    for line in args.measurements.read_text().splitlines():
        if line.strip():
            m = json.loads(line)
            by_fault.setdefault(m['fault'], []).append(m)
    table = {}
    print('| fault | runs | median latency [ms] | worst [ms] | messages lost |')
    print('|---|---|---|---|---|')
    def cell(x, fmt='{:.0f}'):
        return '-' if x is None else fmt.format(x)
    for fault, ms in by_fault.items():
        lat = [m['latency_ms'] for m in ms if m.get('latency_ms') is not None]
        counted = [m['lost'] for m in ms if 'lost' in m]     # only where a test counted
        entry = {'runs': len(ms), 'median_ms': statistics.median(lat) if lat else None,
                 'worst_ms': max(lat) if lat else None,
                 'messages_lost': sum(counted) if counted else None,
                 'messages_counted': sum(m.get('messages', 0) for m in ms) or None,
                 'note': ms[0].get('note', '')}
        table[fault] = entry
        print(f"| {fault} | {len(ms)} | {cell(entry['median_ms'])} | "
              f"{cell(entry['worst_ms'])} | {cell(entry['messages_lost'], '{}')} |")
    missed = [(m['fault'], m['latency_ms'], m['target_ms']) for ms in by_fault.values()
              for m in ms if m.get('target_ms') is not None and m.get('latency_ms') is not None
              and m['latency_ms'] >= m['target_ms']]
    for fault, entry in table.items():
        targets = {m.get('target_ms') for m in by_fault[fault]} - {None}
        entry['target_ms'] = max(targets) if targets else None
        entry['missed'] = sum(1 for f, _, _ in missed if f == fault)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(table, indent=2) + '\n')
    for fault, latency, target in missed:
        print(f'MISSED: {fault}: {latency:.1f} ms, target {target:g} ms')
    return 1 if missed else 0


if __name__ == '__main__':
    raise SystemExit(main())
