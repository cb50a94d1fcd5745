"""Bench configuration: derived quantities, overrides and refusals."""

import math

import pytest
import yaml

from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench, parse_overrides
from tests.conftest import BENCHES


def test_shipped_bench_matches_thesis_table_3_1(bench):
    assert bench.area_a_mm2 == pytest.approx(2827.4, abs=0.1)
    assert bench.area_b_mm2 == pytest.approx(2120.6, abs=0.1)
    assert bench.area_ratio == pytest.approx(0.75)
    assert bench.volume_a0_mm3 == pytest.approx(325_200, rel=1e-3)
    assert bench.volume_b0_mm3 == pytest.approx(243_900, rel=1e-3)
    assert bench.flow_gain_mm3_s_v_sqrt_mpa == pytest.approx(22_270, rel=1e-3)
    assert bench.spool_time_constant_s == pytest.approx(0.002, rel=0.01)
    assert bench.moving_mass_t == pytest.approx(8e-3)
    assert bench.spring_stiffness_n_per_mm == 1130


def test_free_piston_has_no_spring(free_piston):
    assert free_piston.spring_stiffness_n_per_mm == 0.0
    assert free_piston.moving_mass_t == pytest.approx(3e-3)


def test_overrides_change_derived_values():
    bench = load_bench(BENCHES / "metu-2014.yaml", ["cylinder.piston_diameter_mm=80", "valve.rated_flow_l_min=40"])
    assert bench.area_a_mm2 == pytest.approx(math.pi / 4 * 80**2)
    assert bench.flow_gain_mm3_s_v_sqrt_mpa == pytest.approx(40e6 / 60 / 10 / math.sqrt(3.5))


def test_override_values_parse_as_yaml_scalars():
    assert parse_overrides(["spring.coupled=false", "a.b.c=12.5"]) == {"spring": {"coupled": False}, "a": {"b": {"c": 12.5}}}


@pytest.mark.parametrize(
    ("override", "key", "reason"),
    [
        ("cylinder.piston_diameter_mm=-60", "cylinder.piston_diameter_mm", "greater than 0"),
        ("cylinder.stroke_mm=0", "cylinder.stroke_mm", "greater than 0"),
        ("cylinder.rod_diameter_mm=60", "cylinder", "must be smaller than piston_diameter_mm"),
        ("fluid.bulk_modulus_mpa=.nan", "fluid.bulk_modulus_mpa", "finite number"),
        ("valve.colour=red", "valve.colour", "Extra inputs are not permitted"),
        ("supply.pressure_mpa=high", "supply.pressure_mpa", "valid number"),
        ("spring.coupled=maybe", "spring.coupled", "valid boolean"),
        ("test_article.model=elastic", "test_article.model", "'rigid', 'compliant' or 'active'"),
        ("interlocks.soft_stroke_mm=100", "interlocks.soft_stroke_mm", "must lie inside the stroke"),
        ("interlocks.force_action=ignore", "interlocks.force_action", "'warn', 'unload' or 'valve_off'"),
    ],
)
def test_bad_values_are_refused_in_one_line_naming_the_key(override, key, reason):
    with pytest.raises(ConfigError) as info:
        load_bench(BENCHES / "metu-2014.yaml", [override])
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("metu-2014.yaml: ")
    assert key in message and reason in message


@pytest.mark.parametrize("override", ["nodot", "=3", "a..b=1"])
def test_malformed_override_is_refused(override):
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_bench(BENCHES / "metu-2014.yaml", [override])


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read bench file"):
        load_bench(tmp_path / "absent.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("cylinder: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_bench(broken)
    partial = tmp_path / "partial.yaml"
    data = yaml.safe_load((BENCHES / "metu-2014.yaml").read_text())
    del data["valve"]
    partial.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="partial.yaml: valve: Field required"):
        load_bench(partial)


def test_coupled_spring_needs_a_stiffness():
    with pytest.raises(ConfigError, match="stiffness_n_per_mm is required"):
        load_bench(BENCHES / "metu-2014-free-piston.yaml", ["spring.coupled=true"])
