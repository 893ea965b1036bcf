"""Parameter sets reject bad values with an error that names the field, and document units."""

import ast
import dataclasses
import inspect
import math

import pytest

import swarm_core.obstacles as obstacles_mod
import swarm_core.params as params_mod
from swarm_core import (
    Box,
    Cylinder,
    GainParams,
    Goal,
    ObstacleParams,
    ParameterError,
    PotentialParams,
    SaturationParams,
    SensingParams,
    Sphere,
    SwarmCoreError,
)


def test_delta_matches_paper():
    assert PotentialParams().delta_m == pytest.approx(9.3629, abs=1e-4)
    assert PotentialParams().out_of_range_potential == pytest.approx(12.5)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PotentialParams(a=0.03, b=0.03), "b"),
        (lambda: PotentialParams(a=0.05, b=0.01), "b"),
        (lambda: PotentialParams(c=0.0), "c"),
        (lambda: PotentialParams(c=-1.0), "c"),
        (lambda: PotentialParams(a=math.nan), "a"),
        (lambda: PotentialParams(b=math.inf), "b"),
        (lambda: PotentialParams(a="0.03"), "a"),
        (lambda: SensingParams(comm_range_m=0.0), "comm_range_m"),
        (lambda: SensingParams(detection_range_m=-5.0), "detection_range_m"),
        (lambda: SensingParams(k_nearest=0), "k_nearest"),
        (lambda: SensingParams(k_nearest=2.5), "k_nearest"),
        (lambda: ObstacleParams(c_obs=0.0), "c_obs"),
        (lambda: ObstacleParams(epsilon_d=1.0), "epsilon_d"),
        (lambda: ObstacleParams(b_obs=-1.0), "b_obs"),
        (lambda: ObstacleParams(normal_range_m=0.0), "normal_range_m"),
        (lambda: ObstacleParams(normal_enabled=1), "normal_enabled"),
        (lambda: GainParams(k_max=0.0), "k_max"),
        (lambda: GainParams(k_x_max=-0.1), "k_x_max"),
        (lambda: SaturationParams(mode="circle"), "mode"),
        (lambda: SaturationParams(outer_max_mps=0.0), "outer_max_mps"),
        (lambda: SaturationParams(total_max_mps=-1.0), "total_max_mps"),
        (lambda: Goal(position_enu_m=[1.0, 2.0]), "position_enu_m"),
        (lambda: Goal(velocity_enu_mps=[0.0, math.nan, 0.0]), "velocity_enu_mps"),
        (lambda: Sphere([0.0, 0.0, 0.0], radius_m=-1.0), "radius_m"),
        (lambda: Cylinder((0.0, 0.0), radius_m=2.0, z_min_m=5.0, z_max_m=5.0), "z_max_m"),
        (lambda: Box([0.0, 0.0, 0.0], [1.0, 0.0, 1.0]), "max_enu_m"),
    ],
)
def test_invalid_values_name_the_field(factory, field):
    with pytest.raises(ParameterError) as err:
        factory()
    assert field in str(err.value)
    assert isinstance(err.value, ValueError)
    assert isinstance(err.value, SwarmCoreError)


def test_parameter_sets_are_frozen():
    p = PotentialParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.a = 1.0  # type: ignore[misc]


def _field_docstrings(module) -> dict[str, dict[str, str]]:
    """Attribute docstrings (a string right after a field) per class in a module."""
    tree = ast.parse(inspect.getsource(module))
    docs: dict[str, dict[str, str]] = {}
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        body = cls.body
        for stmt, nxt in zip(body, [*body[1:], None], strict=True):
            is_field = isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
            if is_field and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                docs.setdefault(cls.name, {})[stmt.target.id] = nxt.value.value
    return docs


@pytest.mark.parametrize("module", [params_mod, obstacles_mod])
def test_every_field_has_a_docstring(module):
    docs = _field_docstrings(module)
    classes = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if dataclasses.is_dataclass(c) and c.__module__ == module.__name__
    ]
    assert classes
    for cls in classes:
        for f in dataclasses.fields(cls):
            if f.name.startswith("_"):
                continue
            assert f.name in docs.get(cls.__name__, {}), f"{cls.__name__}.{f.name} has no docstring"


def test_numeric_field_docstrings_carry_a_unit():
    units = ("m/s", "1/s", "m^2", ", m", "m,", "dimensionless", "s,", "m (")
    for cls, fields in _field_docstrings(params_mod).items():
        for name, doc in fields.items():
            flags = {"hold_peak", "normal_enabled", "variable", "mode", "k_nearest"}
            flags |= {"law", "enabled"}
            if name in flags:
                continue
            if cls == "SwarmParams":
                continue
            assert any(u in doc for u in units), f"{cls}.{name}: no unit in {doc!r}"
