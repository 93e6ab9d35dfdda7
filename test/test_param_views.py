"""Typed parameter views (core/params/views.py): one frozen, typed field per ParamSpec."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from coil_deploy.core.params.table import SPECS, load_scenario, scenario_for_node
from coil_deploy.core.params.views import GROUPS, params

R4A = Path(__file__).resolve().parents[1] / 'config' / 'r4a_deployment.yaml'


def test_every_parameter_has_exactly_one_typed_field():
    names = {(g, f.name) for g, cls in GROUPS.items() for f in dataclasses.fields(cls)}
    expected = {(s.name.split('.', 1)[0], s.name.split('.', 1)[1].replace('.', '_'))
                for s in SPECS}
    assert names == expected
    assert len(names) == len(SPECS)


def test_a_view_holds_the_validated_values_with_their_types():
    values = load_scenario([R4A]).values
    p = params(values)
    for spec in SPECS:
        group, attr = spec.name.split('.', 1)
        got = getattr(getattr(p, group), attr.replace('.', '_'))
        want = values[spec.name]
        assert got == (tuple(want) if spec.kind == 'double_array' else want), spec.name
        assert isinstance(got, {'double': float, 'int': int, 'bool': bool, 'string': str,
                                'double_array': tuple}[spec.kind]), spec.name


def test_views_are_frozen_and_misspelt_names_fail_loudly():
    p = params(load_scenario([R4A]).values)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sim.time_step = 0.002
    with pytest.raises(AttributeError):
        p.sim.timestep
    with pytest.raises(AttributeError, match='no parameter group'):
        p.simulation


def node_view(scenario, node):
    values = scenario_for_node(scenario, node)
    return params({s.name: values[s.name] for s in SPECS if node in s.nodes})


def test_a_node_view_reads_none_for_what_the_node_does_not_declare():
    scenario = load_scenario([R4A])
    plant = node_view(scenario, 'plant_simulator')
    assert plant.supervisor.heartbeat_timeout == scenario.values['supervisor.heartbeat_timeout']
    assert plant.supervisor.max_torque is None          # the supervisor's alone
    joint = node_view(scenario, 'joint_controller')
    assert joint.force.target == scenario.values['force.target']
    with pytest.raises(AttributeError):
        joint.supervisor                                 # no supervisor parameter at all
