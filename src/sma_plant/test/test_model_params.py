"""Acceptance tests of sma_plant.model: parameters, derived values, rest state (issue 3).

Expected numbers come from MODEL.md section 2 (and thesis Tables 1 and 4), or are derived
here from the equations of MODEL.md sections 2-4, never from the code under test.
"""

from __future__ import annotations

import math

import pytest
import yaml

from sma_plant.model import Actuator, ParameterError, Parameters, resistance, rest_strain

# MODEL.md section 2, "Derived (check your code against these)", with the precision printed
DERIVED = {
    "A0": (3.318e-7, 5e-4),
    "m1": (2.170e-4, 5e-4),
    "m2": (5.702e-4, 5e-4),
    "m1c1": (0.1816, 5e-4),
    "m2c2": (0.7413, 5e-4),
    "R_t1": (11.18, 5e-4),
}

TABLE4 = {
    "M_F": 32.08, "M_S": 47.0, "A_S": 49.4, "A_F": 56.6, "eps_L": 0.03953,
    "D_A": 37000.0, "D_M": 12500.0, "sigma_S_cr": 36.7, "sigma_F_cr": 136.7,
    "C_A": 7.4, "C_M": 6.7, "Theta": 0.55, "chi": 0.8, "density_niti": 6540.0,
    "rho_A": 1.0e-6, "rho_M": 0.8e-6, "c1": 836.8, "L_h": 24184.0, "nu": 0.33,
    "density_si": 1100.0, "c2": 1300.0, "k_si": 0.2, "L0": 0.10, "d_wire": 0.65e-3,
    "t_coat": 1.0e-3, "T_inf": 25.0, "V_SAT": 1.0, "t_s": 0.005, "sigma_nominal": 200.0,
    "h_nominal": 15.0, "h_min": 5.0, "h_max": 35.0,
}

TABLE1 = {  # thesis Table 1 (DSC, tensile and recovery tests); moduli in MPa
    "M_F": 28.88, "M_S": 42.90, "A_S": 44.47, "A_F": 56.84, "eps_L": 0.055,
    "D_A": 59780.0, "D_M": 17920.0, "sigma_S_cr": 30.0, "sigma_F_cr": 180.0,
    "C_A": 7.0, "C_M": 6.5,
}


@pytest.mark.parametrize("name", sorted(DERIVED))
def test_derived_values_match_model_md(name):
    expected, rel = DERIVED[name]
    assert getattr(Parameters.thesis(), name) == pytest.approx(expected, rel=rel)


def test_derived_values_from_geometry():
    """The same quantities recomputed here from MODEL.md sections 2-3."""
    p = Parameters.thesis()
    a1, a2 = 0.325e-3, 1.325e-3
    a0 = math.pi * a1 ** 2
    assert p.A0 == pytest.approx(a0, rel=1e-12)
    assert p.m1 == pytest.approx(6540.0 * a0 * 0.1, rel=1e-12)
    assert p.m2 == pytest.approx(1100.0 * math.pi * (a2 ** 2 - a1 ** 2) * 0.1, rel=1e-12)
    assert p.R_t1 == pytest.approx(math.log(a2 / a1) / (2 * math.pi * 0.2 * 0.1), rel=1e-12)
    for h in (5.0, 15.0, 35.0):
        assert p.R_t2(h) == pytest.approx(1.0 / (2 * math.pi * a2 * h * 0.1), rel=1e-12)
        assert p.R_w(h) == pytest.approx(1.0 / (2 * math.pi * a1 * h * 0.1), rel=1e-12)


def test_R_t2_at_h15():
    assert Parameters.thesis().R_t2(15.0) == pytest.approx(80.08, rel=5e-4)


@pytest.mark.parametrize("xi, expected", [(0.0, 0.301), (1.0, 0.241)])
def test_electrical_resistance_at_zero_strain(xi, expected):
    assert resistance(Parameters.thesis(), 0.0, xi) == pytest.approx(expected, abs=6e-4)


def test_resistance_grows_with_strain_as_eq_5_31():
    p = Parameters.thesis()
    eps, xi = 0.04, 0.3
    r0 = 0.1 / (math.pi * 0.325e-3 ** 2) * (1e-6 + xi * (0.8e-6 - 1e-6))
    assert resistance(p, eps, xi) == pytest.approx(r0 * 1.04 / (1 - 0.33 * 0.04) ** 2, rel=1e-12)


def test_rest_strain_at_200MPa():
    p = Parameters.thesis()
    act = Actuator(p, sigma=200.0, noise=False)
    s = act.state
    assert (s.xi_s, s.xi_t, s.xi) == (1.0, 0.0, 1.0)
    assert s.T1 == s.T2 == 25.0
    assert s.strain == pytest.approx(0.0555, abs=5e-5)
    assert s.strain == pytest.approx(200.0 / 12500.0 + 0.03953, rel=1e-12)
    assert rest_strain(p, 200.0, 1.0, 0.0) == pytest.approx(s.strain, rel=1e-12)


@pytest.mark.parametrize("sigma", [0.0, 20.0])
def test_rest_state_twinned_below_sigma_S_cr(sigma):
    s = Actuator(sigma=sigma, noise=False).state
    assert (s.xi_s, s.xi_t) == (0.0, 1.0)
    assert s.strain == pytest.approx(sigma / 12500.0, rel=1e-12, abs=1e-15)


def test_rest_state_between_critical_stresses_is_consistent():
    s = Actuator(sigma=90.0, noise=False).state
    assert 0.0 < s.xi_s < 1.0
    assert s.xi_s + s.xi_t == pytest.approx(1.0)
    assert s.strain == pytest.approx(90.0 / 12500.0 + 0.03953 * s.xi_s, rel=1e-12)


def test_windows_at_200MPa():
    p = Parameters.thesis()
    a_start, a_finish = p.austenite_window(200.0)
    m_start, m_finish = p.martensite_window(200.0)
    assert a_start == pytest.approx(76.4, abs=0.05)
    assert a_finish == pytest.approx(83.6, abs=0.05)
    assert m_start == pytest.approx(71.4, abs=0.05)
    assert m_finish == pytest.approx(56.4, abs=0.05)
    # and from the zone conditions of MODEL.md section 5
    assert a_start == pytest.approx(49.4 + 200 / 7.4, abs=1e-12)
    assert a_finish == pytest.approx(56.6 + 200 / 7.4, abs=1e-12)
    assert m_start == pytest.approx(47 + (200 - 36.7) / 6.7, abs=1e-12)
    assert m_finish == pytest.approx(47 + (200 - 136.7) / 6.7, abs=1e-12)


# ---- named parameter sets -----------------------------------------------------------


def test_thesis_is_default_and_table4():
    p = Parameters.thesis()
    assert p == Parameters()
    d = p.to_dict()
    for k, v in TABLE4.items():
        assert d[k] == pytest.approx(v, rel=1e-12), k


def test_dsc_is_table1_and_keeps_the_rest():
    p = Parameters.dsc()
    d = p.to_dict()
    for k, v in TABLE1.items():
        assert d[k] == pytest.approx(v, rel=1e-12), k
    for k, v in TABLE4.items():
        if k not in TABLE1:
            assert d[k] == pytest.approx(v, rel=1e-12), k


def test_named_sets():
    assert Parameters.named("thesis") == Parameters.thesis()
    assert Parameters.named("DSC") == Parameters.dsc()
    with pytest.raises(ParameterError, match="nope"):
        Parameters.named("nope")


# ---- serialisation ------------------------------------------------------------------


def test_to_dict_round_trip():
    p = Parameters.dsc()
    d = p.to_dict()
    assert set(d) == set(Parameters.field_names())
    assert all(isinstance(v, float) for v in d.values())
    assert Parameters.from_dict(d) == p


def test_to_yaml_writes_ros_parameter_file(tmp_path):
    p = Parameters.thesis()
    from dataclasses import replace

    p = replace(p, h_nominal=20.0, A_F=57.0)
    path = tmp_path / "plant.yaml"
    p.to_yaml(path)
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == ["/**"]
    model = doc["/**"]["ros__parameters"]["model"]
    assert model["A_F"] == 57.0 and model["h_nominal"] == 20.0
    assert set(model) == set(Parameters.field_names())
    assert Parameters.from_yaml(path) == p
    p.to_yaml(path, node_name="plant_node")
    assert list(yaml.safe_load(path.read_text())) == ["plant_node"]
    assert Parameters.from_yaml(path) == p


def test_from_yaml_layouts(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("A_F: 58.0\nM_S: 46.0\n")
    p = Parameters.from_yaml(flat)
    assert (p.A_F, p.M_S, p.A_S) == (58.0, 46.0, 49.4)

    nested = tmp_path / "nested.yaml"
    nested.write_text("parameter_set: dsc\nmodel:\n  h_nominal: 25\n")
    p = Parameters.from_yaml(nested)
    assert p.h_nominal == 25.0 and p.D_A == 59780.0

    ros = tmp_path / "ros.yaml"
    ros.write_text(
        "plant_node:\n  ros__parameters:\n    sigma: 150.0\n    model:\n      chi: 0.7\n")
    assert Parameters.from_yaml(ros).chi == 0.7


@pytest.mark.parametrize("text, bad", [
    ("M_f: 30.0\n", "M_f"),
    ("model:\n  A_F: 57.0\n  c_1: 800.0\n", "c_1"),
    ("/**:\n  ros__parameters:\n    model:\n      kSi: 0.3\n", "kSi"),
])
def test_unknown_keys_refused(tmp_path, text, bad):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=bad):
        Parameters.from_yaml(path)


def test_unknown_key_refused_in_from_dict():
    with pytest.raises(ParameterError, match="sigma_cr"):
        Parameters.from_dict({"sigma_cr": 1.0})


@pytest.mark.parametrize("value", ["abc", True, None, [1.0]])
def test_non_numbers_refused(value):
    with pytest.raises(ParameterError, match="A_F"):
        Parameters.from_dict({"A_F": value})


# ---- validation names the bad field ---------------------------------------------------


@pytest.mark.parametrize("field, value", [
    ("A_S", 56.6),  # A_S >= A_F
    ("A_S", 60.0),
    ("M_F", 47.0),  # M_F >= M_S
    ("M_F", 50.0),
    ("D_A", -1.0), ("D_M", 0.0), ("eps_L", -0.01), ("C_A", 0.0), ("C_M", -6.7),
    ("density_niti", 0.0), ("density_si", -1.0), ("c1", 0.0), ("c2", -1.0),
    ("k_si", 0.0), ("L0", 0.0), ("d_wire", -1e-3), ("rho_A", 0.0), ("rho_M", -1e-6),
    ("h_nominal", 0.0), ("h_min", -5.0), ("V_SAT", 0.0), ("t_s", 0.0),
    ("L_h", -1.0), ("t_coat", -1e-3), ("chi", 1.5), ("nu", 0.6), ("eps_L", 3.953),
    ("sigma_S_cr", 200.0), ("A_F", float("nan")), ("M_S", float("inf")),
])
def test_validation_names_the_bad_field(field, value):
    with pytest.raises(ParameterError, match=field):
        Parameters.from_dict({field: value})


def test_validation_through_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("model:\n  M_F: 48.0\n")
    with pytest.raises(ParameterError, match="M_F"):
        Parameters.from_yaml(path)


def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)


def test_naked_wire_parameters():
    """t_coat = 0 is a valid (naked) wire: R_t1 = 0, no coating mass."""
    p = Parameters.from_dict({"t_coat": 0.0})
    assert p.m2 == 0.0
    act = Actuator(p, noise=False)
    assert not act.coated
