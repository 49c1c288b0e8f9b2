"""simulate, design_space and evaluate against `coordinator simulate`: the same names and bits."""

import csv

import numpy as np
import pytest

import suspension_opt as so
from conftest import mid_design, random_designs

ROADS = ["R1", "iso8608:C:7"]
# Every law with the default integrator; the linear laws with the exact one too.
CASES = [(k, "rk4") for k in so.KINDS] + [("passive", "exact"), ("active", "exact")]


def test_design_space_is_table_2_in_order():
    assert so.design_space("passive") == [
        ("k_front", 13000.0, 30000.0), ("c_front", 500.0, 2000.0), ("k_rear", 20000.0, 30000.0),
        ("c_rear", 500.0, 2000.0), ("k_seat", 50000.0, 150000.0), ("c_seat", 500.0, 4000.0),
        ("r_x", 0.0, 0.7), ("r_y", 0.2, 0.7)]
    assert [v[0] for v in so.design_space("semi-active")][-2:] == ["g_front", "g_rear"]
    per_corner = [v[0] for v in so.design_space("active", "per-corner")]
    assert per_corner[:4] == ["k_11", "k_12", "k_21", "k_22"] and "g_22" in per_corner


@pytest.mark.parametrize("road", ROADS)
@pytest.mark.parametrize("kind,integrator", CASES)
def test_simulate_and_evaluate_give_the_bits_of_coordinator_simulate(cli_simulate, kind, integrator, road):
    design = mid_design(kind, at=0.37)
    cli = cli_simulate(kind, design, "--road", road, "--integrator", integrator)
    py = so.simulate(kind, design, road=road, integrator=integrator)
    # Same names in the same order, same bits (JSON floats read back exactly).
    assert list(py.objectives.items()) == list(cli["objectives"].items())
    assert list(py.constraints.items()) == list(cli["constraints"].items())
    assert list(py.metrics.items()) == list(cli["metrics"].items())
    F, G = so.evaluate(kind, np.array([list(design.values())]), road=road, integrator=integrator)
    assert F.tolist() == [list(cli["objectives"].values())]
    assert G.tolist() == [list(cli["constraints"].values())]


def test_the_trace_is_the_cli_trace_and_a_dataframe(cli_simulate, tmp_path):
    design = mid_design("semi-active", at=0.6)
    path = tmp_path / "trace.csv"
    cli_simulate("semi-active", design, "--road", "R2", "--trace", path)
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    result = so.simulate("semi-active", design, road="R2", trace=True)
    assert list(result.trace) == list(rows[0])
    for name, values in result.trace.items():
        assert values.tolist() == [float(r[name]) for r in rows], name
    frame = result.to_pandas()
    assert frame.index.name == "t_s" and len(frame) == len(rows)
    # The peak is the interpolant's (dense output): at or above the largest sample, and close.
    sampled = frame["roll_rad"].abs().max()
    assert sampled <= result.metrics["max_roll"] <= sampled * (1 + 1e-3)
    with pytest.raises(ValueError, match="trace=True"):
        so.simulate("passive", mid_design("passive")).to_pandas()


def test_scenario_keywords_reach_the_model_as_the_cli_flags_do(cli_simulate, tmp_path):
    road = tmp_path / "road.toml"
    road.write_text("[[left]]\nheight_m = 0.05\nlength_m = 3.0\nstart_m = 5.0\n"
                    "[[right]]\nheight_m = 0.08\nlength_m = 4.0\nstart_m = 30.0\n")
    config = tmp_path / "config.toml"
    config.write_text("[vehicle]\ni_sx = 450.0\nm_s = 800.0\n")
    design = mid_design("active", at=0.8)
    cli = cli_simulate("active", design, "--road", road, "--speed", "15", "--t-end", "4", "--dt", "0.002",
                       "--config", config)
    py = so.simulate("active", design, road=road, speed_mps=15, t_end_s=4, dt_s=0.002,
                     vehicle={"i_sx": 450.0, "m_s": 800})
    assert py.metrics == cli["metrics"]
    assert py.metrics != so.simulate("active", design, road=road).metrics


def test_evaluate_gives_the_same_bits_for_any_thread_count_and_batch_split():
    X = random_designs("semi-active", 203, seed=11)
    F1, G1 = so.evaluate("semi-active", X, threads=1)
    F2, G2 = so.evaluate("semi-active", X, threads=2)
    F3, G3 = so.evaluate("semi-active", X, threads=3)
    assert F1.shape == (203, 2) and G1.shape == (203, 2)
    for F, G in ((F2, G2), (F3, G3)):
        assert np.array_equal(F, F1) and np.array_equal(G, G1)
    parts = [so.evaluate("semi-active", X[a:b], threads=2) for a, b in ((0, 1), (1, 9), (9, 40), (40, 203))]
    assert np.array_equal(np.vstack([p[0] for p in parts]), F1)
    assert np.array_equal(np.vstack([p[1] for p in parts]), G1)
    # A row alone, and the same rows reversed, keep their bits.
    for i in (0, 57, 202):
        F, G = so.evaluate("semi-active", X[i:i + 1])
        assert np.array_equal(F[0], F1[i]) and np.array_equal(G[0], G1[i])
    Fr, Gr = so.evaluate("semi-active", X[::-1])
    assert np.array_equal(Fr[::-1], F1) and np.array_equal(Gr[::-1], G1)


def test_evaluate_scores_as_simulate_does_row_by_row():
    X = random_designs("active", 17, seed=3)
    F, G = so.evaluate("active", X, road="iso8608:D:5")
    names = [v[0] for v in so.design_space("active")]
    for i in (0, 8, 16):
        s = so.simulate("active", dict(zip(names, X[i])), road="iso8608:D:5")
        assert F[i].tolist() == list(s.objectives.values())
        assert G[i].tolist() == list(s.constraints.values())


def test_evaluate_takes_any_float_array_like_and_an_empty_batch():
    X = random_designs("passive", 4, seed=1)
    F, _ = so.evaluate("passive", X)
    assert np.array_equal(so.evaluate("passive", X.tolist())[0], F)
    assert np.array_equal(so.evaluate("passive", np.asfortranarray(X))[0], F)
    assert np.array_equal(so.evaluate("passive", X.astype(np.float32).astype(np.float64))[0],
                          so.evaluate("passive", X.astype(np.float32))[0])
    F0, G0 = so.evaluate("passive", np.empty((0, 8)))
    assert F0.shape == (0, 2) and G0.shape == (0, 2)


def test_a_simulation_that_does_not_stay_finite_is_nan_and_infeasible():
    X = random_designs("passive", 9, seed=2)
    good, _ = so.evaluate("passive", X)
    # RK4 at dt = 0.1 s cannot follow the 10 Hz wheel hop: over 30 s every design overflows.
    F, G = so.evaluate("passive", X, dt_s=0.1, t_end_s=30.0)
    assert np.isnan(F).all() and np.isposinf(G).all()
    again, _ = so.evaluate("passive", X)
    assert np.array_equal(good, again) and np.isfinite(good).all()
