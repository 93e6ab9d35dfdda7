"""`python -m coil_deploy.study`: robustness studies on Dask (the code is app/study.py)."""

from coil_deploy.app.study import main

if __name__ == '__main__':
    raise SystemExit(main())
