"""`python -m coil_deploy.simulate`: the command of design.md (the code is app/simulate.py)."""

from coil_deploy.app.simulate import main

if __name__ == '__main__':
    raise SystemExit(main())
