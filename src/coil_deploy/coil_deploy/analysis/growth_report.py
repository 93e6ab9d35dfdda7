"""The geometric-growth figures of a scenario's report (thesis Figs. 2-10 and 2-11).

For ``growth.source: geometric`` the report gets the coil Algorithm 2 predicts inside the sac
mesh (Fig. 2-10) and r_t along the sac (Fig. 2-11), drawn by
:func:`coil_deploy.analysis.growth_figures.write_growth_figures` at the scenario's injection
rate. The estimator's profile goes into the report directory itself; where the plant grows in
another mesh or with other Algorithm 2 inputs (model mismatch), the plant's goes into
``plant/`` below it. A scenario with constant growth gets no figures.

    python -m coil_deploy.analysis.growth_report --scenario SCENARIO.yaml --out DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coil_deploy.contract.exit_codes import EXIT_COMPLETED, EXIT_INVALID
from coil_deploy.core.params.table import Scenario, ScenarioError, load_scenario, scenario_for_node
from coil_deploy.core.growth.source import profile_for_scenario

__all__ = ['write_growth_report']

#: Injection rate of the figures when the scenario injects nothing (thesis Fig. 2-11), m/s.
FIGURE_TAU_IN = 5e-3


def write_growth_report(scenario: Scenario, out_dir: str | Path) -> list[Path]:
    """Write Figs. 2-10 / 2-11 of the scenario's geometric growth profiles into ``out_dir``.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (:func:`coil_deploy.core.params.table.load_scenario`).
    out_dir : str or pathlib.Path
        The report directory (created if needed).

    Returns
    -------
    list of pathlib.Path
        The PNG files written: the estimator's ``fig_2_10_coil_in_sac.png`` and
        ``fig_2_11_growth_rate.png``, and the same names under ``plant/`` when the plant's
        profile differs; empty when neither uses geometric growth.

    Raises
    ------
    ScenarioError
        If a profile cannot be built (the message names the parameter).
    """
    from coil_deploy.analysis.growth_figures import write_growth_figures

    out_dir = Path(out_dir)
    written: list[Path] = []
    estimator = profile_for_scenario(scenario, 'growth_estimator')
    plant = profile_for_scenario(scenario, 'plant_simulator')
    for node, ratio, where in (('growth_estimator', estimator, out_dir),
                               ('plant_simulator', plant, out_dir / 'plant')):
        if ratio is None or (node == 'plant_simulator' and ratio is estimator):
            continue        # constant growth, or the plant shares the estimator's profile
        tau_in = scenario_for_node(scenario, node)['operator.injection_rate'] or FIGURE_TAU_IN
        written += write_growth_figures(ratio.profile, where, tau_in=tau_in)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m coil_deploy.analysis.growth_report',
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', action='append', required=True,
                    help='ROS 2 parameter file; repeat to override (later files win)')
    ap.add_argument('--out', required=True, help='report directory (created)')
    args = ap.parse_args(argv)
    try:
        paths = write_growth_report(load_scenario(args.scenario), Path(args.out))
    except ScenarioError as exc:
        print(f'error: invalid scenario: {exc}', file=sys.stderr)
        return EXIT_INVALID
    for path in paths:
        print(path)
    if not paths:
        print('no geometric growth in this scenario: no figures', file=sys.stderr)
    return EXIT_COMPLETED


if __name__ == '__main__':
    sys.exit(main())
