"""Bad input raises ValueError naming the variable and its bound (or the road, kind, key); a Rust
panic reaches Python as a RuntimeError."""

import numpy as np
import pytest

import suspension_opt as so
from conftest import mid_design


def X(kind="passive", n=3):
    return np.array([list(mid_design(kind).values())] * n)


def test_evaluate_refuses_wrong_shapes():
    with pytest.raises(ValueError, match=r"2-D array \(n x 8\), got shape \(8,\)"):
        so.evaluate("passive", X()[0])
    with pytest.raises(ValueError, match="X has 7 columns; the design space has 8 variables: k_front, c_front"):
        so.evaluate("passive", X()[:, :7])
    with pytest.raises(ValueError, match="X has 8 columns; the design space has 10 variables"):
        so.evaluate("active", X())
    with pytest.raises(ValueError):
        so.evaluate("passive", [["a"] * 8])


def test_evaluate_names_the_value_the_variable_and_its_bound():
    x = X()
    x[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"X\[1, 2\] \(k_rear\) is NaN: values must be finite"):
        so.evaluate("passive", x)
    x = X()
    x[0, 0] = 1.0
    with pytest.raises(ValueError, match=r"X\[0, 0\] \(k_front\) = 1 is below its lower bound 13000"):
        so.evaluate("passive", x)
    x = X()
    x[2, 7] = 0.75
    with pytest.raises(ValueError, match=r"X\[2, 7\] \(r_y\) = 0.75 is above its upper bound 0.7"):
        so.evaluate("passive", x)
    x = X()
    x[0, 5] = np.inf
    with pytest.raises(ValueError, match=r"\(c_seat\) is inf"):
        so.evaluate("passive", x)


def test_simulate_names_unknown_missing_and_out_of_bounds_variables():
    design = mid_design("passive")
    with pytest.raises(ValueError, match="unknown design variable `k_frnt`; the passive design has: k_front"):
        so.simulate("passive", {**design, "k_frnt": 1.0})
    with pytest.raises(ValueError, match="missing design variable.*g_front g_rear"):
        so.simulate("active", design)
    with pytest.raises(ValueError, match="`c_seat` = 9000 is above its upper bound 4000"):
        so.simulate("passive", {**design, "c_seat": 9000})
    with pytest.raises(ValueError, match="`r_x` is NaN: values must be finite"):
        so.simulate("passive", {**design, "r_x": float("nan")})
    with pytest.raises(ValueError, match=r"design\['r_x'\] must be a number"):
        so.simulate("passive", {**design, "r_x": "wide"})
    with pytest.raises(ValueError, match="design must be a dict"):
        so.simulate("passive", list(design.values()))


def test_unknown_kinds_roads_integrators_layouts_and_vehicle_keys_are_named():
    design = mid_design("passive")
    cases = [
        (lambda: so.simulate("sporty", design), "unknown suspension `sporty`"),
        (lambda: so.evaluate("sporty", X()), "unknown suspension `sporty`"),
        (lambda: so.design_space("sporty"), "unknown suspension `sporty`"),
        (lambda: so.simulate("passive", design, road="R9"), "unknown road preset `R9`"),
        (lambda: so.evaluate("passive", X(), road="iso8608:Z"), "road class `Z` is not an ISO 8608 class"),
        (lambda: so.simulate("passive", design, road="missing/road.toml"), "cannot read road file"),
        (lambda: so.simulate("passive", design, integrator="euler"), "unknown integrator `euler`"),
        (lambda: so.evaluate("semi-active", X("semi-active"), integrator="exact"), "needs a linear law"),
        (lambda: so.simulate("semi-active", mid_design("semi-active"), integrator="exact"), "needs a linear law"),
        (lambda: so.design_space("passive", "diagonal"), "unknown layout `diagonal`"),
        (lambda: so.simulate("passive", design, vehicle={"mass": 1.0}), "unknown parameter `mass`.*m_s"),
        (lambda: so.simulate("passive", design, vehicle={"m_s": -5.0}), "m_s"),
        (lambda: so.simulate("passive", design, dt_s=0.0), "dt must be > 0"),
        (lambda: so.evaluate("passive", X(), t_end_s=0.0005), "t_end must be greater than dt"),
        (lambda: so.evaluate("passive", X(), speed_mps=float("nan")), "speed"),
        (lambda: so.evaluate("passive", X(), threads=0), "threads must be"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()


def test_optimize_refuses_bad_settings_before_it_runs(tmp_path):
    cases = [
        (dict(pop=0), "pop"),
        (dict(problem="zdt9"), "unknown problem `zdt9`"),
        (dict(kind="sporty"), "unknown suspension `sporty`"),
        (dict(road="R9"), "unknown road preset `R9`"),
        (dict(mode="teleport"), "unknown mode `teleport`"),
        (dict(mode="bus"), "needs a router"),
        (dict(mode="direct", connect="tcp/127.0.0.1:1"), "connect is given"),
        (dict(pipeline=99), "pipeline"),
        (dict(config=tmp_path / "none.toml"), "cannot read config file"),
        (dict(config={"optimizer": {"pop_sise": 10}}), "pop_sise"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            so.optimize(progress=False, out=tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()


def test_a_rust_panic_becomes_a_runtime_error():
    with pytest.raises(RuntimeError, match="internal error: a deliberate panic"):
        so._native._panic_for_test()
