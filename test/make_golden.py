#!/usr/bin/env python3
"""make golden: record the golden bags anew through the lockstep graph, on purpose.

For each golden bag, prints per topic how far the new recording departs from the
committed one (message counts, identical messages, largest field difference), then
replaces it (--check: compare only, exit 1 if any topic differs). A change in behaviour
is thereby always a visible, reviewed decision: commit the new bags with the reason.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from golden import GOLDENS, ROOT, bag_of  # noqa: E402

from coil_deploy.bag.compare import compare  # noqa: E402


def record(name: str, out: Path) -> Path:
    argv = [sys.executable, str(ROOT / 'launch_scripts' / 'bringup.py'), '--out', str(out),
            '--no-report']
    for f in GOLDENS[name]:
        argv += ['--scenario', str(f)]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    if proc.returncode not in (0, 3):
        raise SystemExit(f'{name}: bringup failed ({proc.returncode}): {proc.stderr}')
    return out / 'bag'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--check', action='store_true', help='compare only, change nothing')
    ap.add_argument('names', nargs='*', default=list(GOLDENS))
    args = ap.parse_args()
    differs = False
    for name in args.names:
        with tempfile.TemporaryDirectory() as tmp:
            new = record(name, Path(tmp) / 'run')
            old = bag_of(name)
            print(f'== {name}')
            if old.exists():
                for d in compare(old, new):
                    print('   ' + d.line())
                    differs |= not d.equal and d.topic != '/diagnostics'
            else:
                print('   (no committed bag yet)')
                differs = True
            if not args.check:
                if old.exists():
                    shutil.rmtree(old)
                old.parent.mkdir(parents=True, exist_ok=True)
                shutil.copytree(new, old)
                summary = json.loads((Path(tmp) / 'run' / 'summary.json').read_text())
                (old.parent / 'summary.json').write_text(json.dumps(
                    {k: summary.get(k) for k in ('scenario', 'outcome', 'break', 'force',
                                                 'simulated_time_s')}, indent=2) + '\n')
                size = sum(p.stat().st_size for p in old.rglob('*'))
                print(f'   written {old} ({size / 1024:.0f} KiB)')
    return 1 if (args.check and differs) else 0


if __name__ == '__main__':
    sys.exit(main())
