"""`python -m coil_deploy.report`: the command of design.md (the code is analysis/figures.py)."""

from coil_deploy.analysis.figures import main

if __name__ == '__main__':
    raise SystemExit(main())
