"""``python -m coil_deploy.bag repair DIR [DIR ...]``: see bag/repair.py."""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m coil_deploy.bag',
                                 description='bag tools of coil_deploy')
    sub = ap.add_subparsers(dest='command', required=True)
    rp = sub.add_parser('repair', help='recover the complete chunks of a bag whose writer '
                                       'was killed, and rewrite its metadata.yaml')
    rp.add_argument('dirs', nargs='+', metavar='DIR', help='bag directory')
    args = ap.parse_args(argv)
    from coil_deploy.bag.repair import repair
    code = 0
    for d in args.dirs:
        try:
            print(repair(d).text)
        except (FileNotFoundError, ValueError) as exc:
            print(f'error: {exc}', file=sys.stderr)
            code = 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
