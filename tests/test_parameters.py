"""Parameter sets: baseline values, TOML loading, overrides and clear errors on bad input."""

from __future__ import annotations

import math

import pytest

from nlgshimmy.model.parameters import (
    NLG_SPECS,
    ParameterError,
    load_parameter_set,
    parse_assignments,
)


def test_seed_table1_matches_table_1():
    ps = load_parameter_set("seed-table1")
    expected = {"lg0": 2.5, "phi": 0.1571, "e": 0.12, "Iz": 100.0, "Ix": 600.0, "Iy": 750.0,
                "k_psi": 3.8e5, "k_delta": 6.1e6, "k_beta": 5.5e6, "c_psi": 300.0, "R": 0.362,
                "L": 0.3, "h": 0.1, "k_alpha": 1.0, "alpha_m": 0.1745, "k_lambda": 0.002,
                "c_lambda": 570.0, "F0": 1000.0, "eta_m": 0.6, "n": 1.18, "c_k": 1.0, "d": 7.5e5,
                "r_p": 0.07, "F_s": 5000.0, "mu": 0.08}
    for k, v in expected.items():
        assert ps[k] == v, k
    assert set(ps.values) == {s.name for s in NLG_SPECS}


def test_every_spec_has_unit_and_description():
    for s in NLG_SPECS:
        assert s.description and s.unit, s.name


def test_override_and_unknown_name():
    ps = load_parameter_set("seed-table1").with_values(k_psi=4e5)
    assert ps["k_psi"] == 4e5
    with pytest.raises(ParameterError, match=r"unknown parameter.*k_spi.*did you mean 'k_psi'\?"):
        ps.with_values(k_spi=1.0)


def test_a_misspelt_parameter_is_named_with_the_closest_one():
    import nlgshimmy

    m = nlgshimmy.load("coulomb9")
    with pytest.raises(ParameterError, match=r"\['v_epss'\] for model coulomb9 \(did you mean 'v_eps'\?\)"):
        m.param_vector(v_epss=1e-4)
    with pytest.raises(ParameterError, match=r"did you mean 'c_delta' for 'c_delt', 'mu' for 'muu'\?"):
        m.param_vector(muu=0.1, c_delt=1.0)
    with pytest.raises(ParameterError) as err:
        m.param_vector(zzz=1.0)
    assert "did you mean" not in str(err.value)
    with pytest.raises(ParameterError, match=r"unknown parameter 'c_delt' \(did you mean 'c_delta'\?\)"):
        load_parameter_set("seed-table1")["c_delt"]


@pytest.mark.parametrize("name,value,match", [
    ("Iz", -1.0, r"'Iz'.*outside its valid range \(0, inf\)"),
    ("V", 0.0, r"'V'.*outside its valid range \(0, 400\]"),
    ("V", -5.0, "V"),
    ("phi", 2.0, "phi"),
    ("k_psi", float("nan"), "not finite"),
    ("Fz", "heavy", "not a number"),
])
def test_out_of_range_values_name_the_parameter(name, value, match):
    with pytest.raises(ParameterError, match=match):
        load_parameter_set("seed-table1").with_values(**{name: value})


def test_user_file_with_base(tmp_path):
    f = tmp_path / "gear.toml"
    f.write_text('name = "stiffer"\nbase = "seed-table1"\n[parameters]\nk_psi = 5e5\n')
    ps = load_parameter_set(f)
    assert ps.name == "stiffer" and ps["k_psi"] == 5e5 and ps["Iz"] == 100.0
    again = tmp_path / "round.toml"
    again.write_text(ps.to_toml())
    assert load_parameter_set(again).values == ps.values


def test_base_in_the_home_folder(tmp_path, monkeypatch):
    """base = "~/..." is expanded (it was passed on unexpanded and reported missing)."""
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / "base.toml").write_text('base = "seed-table1"\n[parameters]\nk_psi = 5e5\n')
    f = tmp_path / "sub" / "gear.toml"
    f.parent.mkdir()
    f.write_text('base = "~/base.toml"\n[parameters]\nc_psi = 9.0\n')
    ps = load_parameter_set(f)
    assert ps["k_psi"] == 5e5 and ps["c_psi"] == 9.0


@pytest.mark.parametrize("text,match", [
    ("[parameters\nk_psi = 1", "not valid TOML"),
    ('base = "seed-table1"\n[parameters]\nk_psi = "stiff"\n', "'k_psi' = 'stiff' is not a number"),
    ('base = "seed-table1"\n[parameters]\nwheel = 1.0\n', r"unknown parameter.*wheel"),
    ('family = "nlg"\n[parameters]\nk_psi = 1.0\n', "lacks"),
    ('[parameters]\nk_psi = 1.0\n', "give `family"),
    ('base = "seed-table1"\nbogus = 1\n', "unexpected top-level key"),
    ('base = "seed-table1"\n[parameters]\nIz = -3.0\n', "'Iz'.*outside"),
])
def test_malformed_files(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=match):
        load_parameter_set(f)


def test_unknown_set_and_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="unknown parameter set 'nope'"):
        load_parameter_set("nope")
    with pytest.raises(ParameterError, match="does not exist"):
        load_parameter_set(tmp_path / "missing.toml")


def test_parse_assignments():
    assert parse_assignments(["k_psi=4e5", " phi = 0.2"]) == {"k_psi": 4e5, "phi": 0.2}
    with pytest.raises(ParameterError, match="name=value"):
        parse_assignments(["k_psi"])
    with pytest.raises(ParameterError, match="not a number"):
        parse_assignments(["k_psi=abc"])


def test_model_param_vector_validates(compiled):
    m = compiled("nonlinear5")
    p = m.param_vector(V=12.0)
    assert p[m.param_names.index("V")] == 12.0
    with pytest.raises(ParameterError, match="not used by this model"):
        m.param_vector(F0=2000.0)  # a shock-absorber parameter: known, but not in nonlinear5
    with pytest.raises(ParameterError, match="unknown parameter"):
        m.param_vector(wheels=2.0)
    with pytest.raises(ParameterError, match="'V'"):
        m.param_vector(V=0.0)
    assert math.isfinite(m.rhs(0, [0.01, 0, 0, 0, 0], p)[1])
