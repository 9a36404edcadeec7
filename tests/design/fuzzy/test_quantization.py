"""Quantized table controller (eqs. 23-30): levels, tables, CasADi agreement, measured precision."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy import (
    FuzzySystem,
    QuantizerSpec,
    approximation_error,
    build_table_controller,
    default_fis,
    evaluate,
    level_coordinates,
    quantization_levels,
    quantize,
    table_function,
    table_output,
)
from tests.design.fuzzy.support import PROPERTY

DOCS = Path(__file__).resolve().parents[3] / "docs" / "fuzzy.md"


@st.composite
def specs(draw: st.DrawFn) -> QuantizerSpec:
    levels = draw(st.integers(1, 20))
    stages = draw(st.integers(1, 4))
    gains = tuple(draw(st.lists(st.floats(0.1, 100.0), min_size=stages - 1, max_size=stages - 1))) if draw(st.booleans()) else ()
    return QuantizerSpec(levels=levels, stages=stages, companding=draw(st.floats(0.0, 50.0)), stage_gains=gains)


@PROPERTY
@given(specs(), st.lists(st.floats(allow_nan=False), min_size=1, max_size=40))
def test_levels_always_within_plus_minus_n(spec: QuantizerSpec, values: list[float]) -> None:
    levels = quantize(np.array(values), spec)
    assert levels.shape == (len(values), spec.stages)
    assert np.all(np.abs(levels) <= spec.levels)


@PROPERTY
@given(specs(), st.lists(st.tuples(st.floats(allow_nan=False), st.floats(allow_nan=False)), min_size=1, max_size=20))
def test_controller_levels_within_range_for_any_input(spec: QuantizerSpec, rows: list[tuple[float, float]]) -> None:
    controller = build_table_controller(default_fis(), QuantizerSpec(levels=min(spec.levels, 6), stages=spec.stages, companding=spec.companding, stage_gains=spec.stage_gains))
    levels = quantization_levels(controller, np.array(rows))
    assert np.all(np.abs(levels) <= controller.spec.levels)
    assert np.all(np.isfinite(table_output(controller, np.array(rows))))


def test_round_half_up_and_saturation_eqs_24_25() -> None:
    spec = QuantizerSpec(levels=3)
    np.testing.assert_array_equal(quantize([-3.6, -2.5, -0.5, 0.49, 0.5, 2.5, 9.0, np.inf, -np.inf], spec)[:, 0], [-3, -2, 0, 0, 1, 3, 3, 3, -3])


def test_quantization_factor_eq_23(fis: FuzzySystem) -> None:
    wide = default_fis(error_range=(-2.0, 2.0), change_range=(-0.5, 0.5))
    controller = build_table_controller(wide, QuantizerSpec(levels=4))
    # K = n / T_m: 4/2 for E, 4/0.5 for EC.
    np.testing.assert_allclose(level_coordinates(controller, [[1.0, 0.25], [-3.0, 0.1]]), [[2.0, 2.0], [-4.0, 0.8]])


def test_second_stage_quantizes_the_amplified_residual_eqs_27_28() -> None:
    spec = QuantizerSpec(levels=6, stages=3)
    v = np.array([2.3, -4.71, 5.9])
    levels = quantize(v, spec)
    first = np.floor(v + 0.5)
    second = np.floor(12.0 * (v - first) + 0.5)
    third = np.floor(12.0 * (12.0 * (v - first) - second) + 0.5)
    np.testing.assert_array_equal(levels, np.stack([first, second, third], axis=-1))
    assert spec.residual_gains == (12.0, 12.0) and spec.table_gains == (1.0, 1 / 12, 1 / 144)


def test_table_holds_the_fis_at_level_points(fis: FuzzySystem) -> None:
    for stages in (1, 2, 3):
        controller = build_table_controller(fis, QuantizerSpec(levels=6, stages=stages))
        grid = np.stack(np.meshgrid(*controller.level_points, indexing="ij"), -1).reshape(-1, 2)
        np.testing.assert_allclose(controller.table.reshape(-1, 1), evaluate(fis, grid), atol=0)
        # At a level point every residual is zero, so refinement stages add nothing.
        np.testing.assert_allclose(table_output(controller, grid), evaluate(fis, grid), atol=1e-15)
    assert not controller.table.flags.writeable


def test_mu_law_is_fine_near_zero_and_coarse_at_the_edges(fis: FuzzySystem) -> None:
    mu = 5.0
    controller = build_table_controller(fis, QuantizerSpec(levels=6, companding=mu))
    points = controller.level_points[0]
    np.testing.assert_allclose(points, -points[::-1], atol=1e-15)
    steps = np.diff(points)
    assert np.all(steps > 0) and steps[5] < steps[4] < steps[0]  # finest around zero
    h = 1e-7
    slope = lambda x: (level_coordinates(controller, [[x + h, 0.0]])[0, 0] - level_coordinates(controller, [[x - h, 0.0]])[0, 0]) / (2 * h)
    assert slope(0.0) / slope(1.0 - 2 * h) == pytest.approx(1.0 + mu, rel=1e-5)


@pytest.mark.parametrize(("stages", "companding"), [(1, 0.0), (2, 0.0), (3, 0.0), (2, 5.0), (3, 10.0)])
def test_casadi_table_function_equals_numpy_exactly(fis: FuzzySystem, points: np.ndarray, stages: int, companding: float) -> None:
    controller = build_table_controller(fis, QuantizerSpec(levels=6, stages=stages, companding=companding))
    function = table_function(controller)
    assert function.name_in() == ["x"] and function.name_out() == ["y", "levels"]
    mapped = function.map(len(points))
    y, levels = mapped(points.T)
    np.testing.assert_array_equal(np.array(y).T, table_output(controller, points))
    np.testing.assert_array_equal(np.array(levels).reshape(2, stages, -1, order="F").transpose(2, 0, 1), quantization_levels(controller, points))


def test_measured_precision_of_multistage_tables(fis: FuzzySystem) -> None:
    one, two, three = (approximation_error(build_table_controller(fis, QuantizerSpec(levels=6, stages=s))) for s in (1, 2, 3))
    assert two.rms < 0.8 * one.rms  # the second stage removes about 30 % of the RMS error ...
    assert two.max_abs > one.max_abs  # ... but not the worst case (docs/fuzzy.md: where and why)
    assert three.rms > 0.98 * two.rms  # and a third stage adds nothing measurable
    inner = [approximation_error(build_table_controller(fis, QuantizerSpec(levels=6, stages=s)), points_per_axis=101, region=0.5) for s in (1, 2)]
    assert inner[1].max_abs < inner[0].max_abs  # where F is near linear, the worst case improves too


def test_mu_law_trades_edge_precision_for_small_error_precision(fis: FuzzySystem) -> None:
    linear, companded = (build_table_controller(fis, QuantizerSpec(levels=6, companding=mu)) for mu in (0.0, 5.0))
    assert approximation_error(companded, points_per_axis=101, region=0.25).rms < 0.7 * approximation_error(linear, points_per_axis=101, region=0.25).rms
    assert approximation_error(companded).max_abs > approximation_error(linear).max_abs


_ROW = re.compile(r"^\|\s*(\d+)\s*\|\s*(\d+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|\s*([\d.]+)\s*\|")


def test_precision_table_in_docs_is_what_the_code_measures(fis: FuzzySystem) -> None:
    rows = [m.groups() for m in map(_ROW.match, DOCS.read_text(encoding="utf-8").splitlines()) if m]
    assert len(rows) >= 6, "precision table rows not found in docs/fuzzy.md"
    for levels, stages, mu, max_all, rms_all, max_small, rms_small in rows:
        controller = build_table_controller(fis, QuantizerSpec(levels=int(levels), stages=int(stages), companding=float(mu)))
        whole = approximation_error(controller)
        small = approximation_error(controller, points_per_axis=101, region=0.25)
        np.testing.assert_allclose([whole.max_abs, whole.rms, small.max_abs, small.rms], [float(v) for v in (max_all, rms_all, max_small, rms_small)], atol=6e-5)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"levels": 0}, "quantizer.levels"),
        ({"levels": 2.5}, "quantizer.levels"),
        ({"stages": 9}, "quantizer.stages"),
        ({"companding": -1.0}, "quantizer.companding"),
        ({"stages": 2, "stage_gains": (1.0, 2.0)}, "quantizer.stage_gains"),
        ({"stages": 2, "output_gains": (1.0, 0.0)}, "quantizer.output_gains"),
    ],
)
def test_invalid_quantizer_specs_name_the_field(changes: dict, field: str) -> None:
    with pytest.raises(SpecError) as error:
        QuantizerSpec(**changes)
    assert error.value.field == field


def test_nan_inputs_are_rejected(fis: FuzzySystem) -> None:
    with pytest.raises(SpecError, match="NaN"):
        table_output(build_table_controller(fis), [[np.nan, 0.0]])
