//! The physics, proved: invariants of the matrices, energy, exact zeros, natural frequencies,
//! signs, the control laws, convergence in dt, and both lane kernels (RK4, and the exact path of
//! the linear laws) against the exact discretisation one design at a time.

use common::design::{SuspensionDesign, SuspensionKind};
use common::metrics::{ConstraintSpec, Metric};
use common::model::{FullCarModel, N_STATE, Vec16, dof};
use common::road::{Bump, RoadProfile};
use common::simulate::{
    Integrator, PreparedScenario, Response, Scenario, SimSettings, channel, check_integrator, simulate_batch,
    simulate_reference, simulate_traced, state_derivative,
};
use common::vehicle::VehicleParams;

mod support;
use support::uniforms;

fn mid() -> SuspensionDesign {
    SuspensionDesign::mid_range()
}

fn mid_with_gains() -> SuspensionDesign {
    mid().with_gains(2500.0, 2500.0)
}

fn prepared(road: RoadProfile, t_end_s: f64, dt_s: f64, integrator: Integrator) -> PreparedScenario {
    Scenario { road, sim: SimSettings { t_end_s, dt_s, integrator }, ..Scenario::default() }.prepare().unwrap()
}

fn default_prepared(integrator: Integrator) -> PreparedScenario {
    prepared(RoadProfile::default_double_bump(), 5.0, 1e-3, integrator)
}

fn run(prep: &PreparedScenario, kind: SuspensionKind, design: &SuspensionDesign) -> Response {
    simulate_batch(prep, kind, std::slice::from_ref(design))[0]
}

/// Objectives and constraints of the paper, as (name, value).
fn scored(r: &Response) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> =
        [Metric::MAX_SEAT_ACC, Metric::MAX_ROLL].iter().map(|m| (m.name().to_string(), m.value(r))).collect();
    v.extend(ConstraintSpec::paper().iter().map(|c| (c.name.clone(), c.metric.value(r))));
    v
}

fn assert_close(a: &Response, b: &Response, rel: f64, what: &str) {
    for ((name, x), (_, y)) in scored(a).iter().zip(scored(b)) {
        let err = (x - y).abs() / y.abs();
        assert!(err < rel, "{what}: {name} {x} vs {y}, relative difference {err:e} >= {rel:e}");
    }
}

#[test]
fn matrices_are_symmetric_and_mass_and_stiffness_positive_definite() {
    for design in [mid(), SuspensionDesign { r_x: 0.0, r_y: 0.7, k_seat: 50_000.0, ..mid() }] {
        let m = FullCarModel::new(&VehicleParams::default(), &design);
        for (name, mat) in [("M", m.mass), ("C", m.damping), ("K", m.stiffness)] {
            assert!((mat - mat.transpose()).abs().max() == 0.0, "{name} is not symmetric");
        }
        assert!(m.mass.cholesky().is_some(), "M is not positive definite");
        assert!(m.stiffness.cholesky().is_some(), "K is not positive definite");
        // C is only semi-definite: no tyre damping.
        assert!(m.damping.symmetric_eigenvalues().min() > -1e-9);
    }
}

#[test]
fn stiffness_matches_the_entries_of_the_note() {
    let v = VehicleParams::default();
    let d = mid();
    let k = FullCarModel::new(&v, &d).stiffness;
    let (kf, kr, kss) = (d.k[0], d.k[2], d.k_seat);
    let expect = [
        ((dof::SEAT, dof::PITCH), kss * d.r_x),
        ((dof::SEAT, dof::ROLL), -kss * d.r_y),
        ((dof::BODY, dof::BODY), 2.0 * kf + 2.0 * kr + kss),
        ((dof::BODY, dof::PITCH), -v.l_f * 2.0 * kf + v.l_r * 2.0 * kr - kss * d.r_x),
        ((dof::BODY, dof::ROLL), v.a * kf - v.b * kf + v.c * kr - v.d * kr + kss * d.r_y),
        ((dof::PITCH, dof::PITCH), v.l_f.powi(2) * 2.0 * kf + v.l_r.powi(2) * 2.0 * kr + kss * d.r_x.powi(2)),
        (
            (dof::ROLL, dof::ROLL),
            (v.a.powi(2) + v.b.powi(2)) * kf + (v.c.powi(2) + v.d.powi(2)) * kr + kss * d.r_y.powi(2),
        ),
        ((dof::PITCH, dof::WHEELS[2]), -v.l_r * kr),
        ((dof::ROLL, dof::WHEELS[1]), v.b * kf),
        ((dof::WHEELS[0], dof::WHEELS[0]), kf + v.k_tyre),
    ];
    for ((i, j), value) in expect {
        assert!((k[(i, j)] - value).abs() <= 1e-9 * value.abs().max(1.0), "K[{i},{j}] = {} != {value}", k[(i, j)]);
    }
}

#[test]
fn kernel_right_hand_side_equals_the_matrices() {
    let v = VehicleParams::default();
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        let d = mid_with_gains();
        let model = FullCarModel::new(&v, &d);
        let (a, b) = model.state_space(kind);
        for _ in 0..20 {
            let x: [f64; N_STATE] = std::array::from_fn(|_| 0.1 * rnd());
            let road = [0.05 * rnd(), 0.05 * rnd(), 0.05 * rnd(), 0.05 * rnd()];
            let kernel = state_derivative(kind, &v, &d, &x, &road);
            let matrix = a * Vec16::from_column_slice(&x) + b * nalgebra::Vector4::from(road);
            for s in 0..N_STATE {
                let scale = matrix.abs().max().max(1.0);
                assert!(
                    (kernel[s] - matrix[s]).abs() < 1e-12 * scale,
                    "{kind} state {s}: {} vs {}",
                    kernel[s],
                    matrix[s]
                );
            }
        }
    }
}

#[test]
fn energy_is_conserved_without_damping_and_road() {
    let undamped = SuspensionDesign { c: [0.0; 4], c_seat: 0.0, ..mid() };
    let model = FullCarModel::new(&VehicleParams::default(), &undamped);
    let mut x0 = [0.0; N_STATE];
    x0[dof::SEAT] = 0.02;
    x0[dof::BODY] = -0.01;
    x0[dof::ROLL] = 0.01;
    x0[dof::WHEELS[1]] = 0.005;
    x0[dof::PITCH + 8] = 0.05;
    let e0 = model.energy(&Vec16::from_column_slice(&x0));
    for (integrator, dt, tol) in [(Integrator::Rk4, 1e-4, 1e-7), (Integrator::Exact, 1e-3, 1e-9)] {
        let prep = prepared(RoadProfile::default(), 2.0, dt, integrator);
        let (_, trace) = simulate_traced(&prep, SuspensionKind::Passive, &undamped, &x0);
        let drift = trace
            .states
            .iter()
            .map(|s| (model.energy(&Vec16::from_column_slice(s)) - e0).abs() / e0)
            .fold(0.0, f64::max);
        assert!(drift < tol, "{integrator:?}: relative energy drift {drift:e}");
        // and the motion is real, not a system at rest
        assert!(trace.states.iter().any(|s| s[dof::SEAT] < -0.01));
    }
}

#[test]
fn zero_road_gives_exactly_zero_response() {
    for integrator in [Integrator::Rk4, Integrator::Exact] {
        let prep = prepared(RoadProfile::default(), 1.0, 1e-3, integrator);
        for kind in SuspensionKind::ALL {
            if kind == SuspensionKind::SemiActive && integrator == Integrator::Exact {
                continue;
            }
            let (r, trace) = simulate_traced(&prep, kind, &mid_with_gains(), &[0.0; N_STATE]);
            assert!(r.peaks.iter().all(|&p| p == 0.0), "{kind} {integrator:?}: {:?}", r.peaks);
            assert!(trace.states.iter().flatten().all(|&s| s == 0.0));
        }
    }
}

/// The mode of each frequency, by where its kinetic energy lies.
fn classify_modes(model: &FullCarModel) -> Vec<(&'static str, f64)> {
    model
        .natural_modes()
        .into_iter()
        .map(|(f, shape)| {
            let energy: Vec<f64> = (0..8).map(|i| model.mass[(i, i)] * shape[i].powi(2)).collect();
            let wheels: f64 = dof::WHEELS.iter().map(|&w| energy[w]).sum();
            let body = [
                ("seat", energy[dof::SEAT]),
                ("bounce", energy[dof::BODY]),
                ("pitch", energy[dof::PITCH]),
                ("roll", energy[dof::ROLL]),
                ("wheel hop", wheels),
            ];
            (body.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0, f)
        })
        .collect()
}

#[test]
fn natural_frequencies_match_the_note_at_the_mid_range_design() {
    let modes = classify_modes(&FullCarModel::new(&VehicleParams::default(), &mid()));
    let named = |name: &str| -> Vec<f64> { modes.iter().filter(|m| m.0 == name).map(|m| m.1).collect() };
    for (name, expected) in [("roll", 0.98), ("bounce", 1.39), ("pitch", 2.09), ("seat", 6.18)] {
        let f = named(name);
        assert_eq!(f.len(), 1, "{name}: {modes:?}");
        assert!((f[0] - expected).abs() < 0.006, "{name}: {} Hz, expected {expected}", f[0]);
    }
    let hop = named("wheel hop");
    assert_eq!(hop.len(), 4, "{modes:?}");
    assert!(hop.iter().all(|f| (11.17 - 0.006..=11.30 + 0.006).contains(f)), "{hop:?}");
}

#[test]
fn bounce_and_wheel_hop_stay_in_band_at_the_corners_of_the_bounds() {
    for (kf, kr, kss) in [(13e3, 20e3, 50e3), (30e3, 30e3, 150e3), (13e3, 30e3, 150e3), (30e3, 20e3, 50e3)] {
        let d = SuspensionDesign { k: [kf, kf, kr, kr], k_seat: kss, ..mid() };
        let modes = classify_modes(&FullCarModel::new(&VehicleParams::default(), &d));
        for (name, f) in modes {
            match name {
                "bounce" => assert!((1.0..2.0).contains(&f), "bounce {f} Hz"),
                "wheel hop" => assert!((10.0..15.0).contains(&f), "wheel hop {f} Hz"),
                _ => {}
            }
        }
    }
}

#[test]
fn signs_left_up_rolls_positive_rear_up_pitches_positive_uniform_lift_translates() {
    let v = VehicleParams::default();
    let model = FullCarModel::new(&v, &mid());
    let static_response =
        |lift: [f64; 4]| model.stiffness.cholesky().unwrap().solve(&(model.road_input * nalgebra::Vector4::from(lift)));
    let left = static_response([0.1, 0.0, 0.1, 0.0]);
    assert!(left[dof::ROLL] > 0.0, "left up: roll {}", left[dof::ROLL]);
    let rear = static_response([0.0, 0.0, 0.1, 0.1]);
    assert!(rear[dof::PITCH] > 0.0, "rear up: pitch {}", rear[dof::PITCH]);
    let uniform = static_response([0.1; 4]);
    for i in 0..8 {
        let expected = if i == dof::PITCH || i == dof::ROLL { 0.0 } else { 0.1 };
        assert!((uniform[i] - expected).abs() < 1e-12, "uniform lift: q[{i}] = {}", uniform[i]);
    }
    // The simulator agrees dynamically: a bump under the left wheels only rolls the body left-up first.
    let prep = prepared(RoadProfile::preset("R4").unwrap(), 1.0, 1e-3, Integrator::Rk4);
    let (_, trace) = simulate_traced(&prep, SuspensionKind::Passive, &mid(), &[0.0; N_STATE]);
    let first = trace.channels.iter().map(|c| c[channel::ROLL]).find(|r| r.abs() > 1e-4).unwrap();
    assert!(first > 0.0, "left bump: first roll {first}");
    // A uniform lift under the simulator: equal left and right bumps starting at rest, long and gentle.
    let gentle =
        RoadProfile { left: vec![Bump::new(0.1, 400.0, 0.0)], right: vec![Bump::new(0.1, 400.0, 0.0)], random: None };
    let prep = prepared(gentle, 10.0, 1e-3, Integrator::Rk4);
    let (_, trace) =
        simulate_traced(&prep, SuspensionKind::Passive, &SuspensionDesign { r_y: 0.0, ..mid() }, &[0.0; N_STATE]);
    let at_top =
        &trace.states[trace.t_s.iter().position(|&t| t >= 10.0 + 2.814 / 40.0 - 1e-9).unwrap_or(trace.t_s.len() - 1)];
    assert!((at_top[dof::BODY] - 0.1).abs() < 2e-3, "body at the top of a gentle lift: {}", at_top[dof::BODY]);
    assert!((at_top[dof::SEAT] - 0.1).abs() < 2e-3);
}

#[test]
fn symmetric_road_with_centred_seat_gives_no_roll() {
    let prep = prepared(RoadProfile::preset("R3").unwrap(), 5.0, 1e-3, Integrator::Rk4);
    for kind in SuspensionKind::ALL {
        let d = SuspensionDesign { r_y: 0.0, ..mid_with_gains() };
        let r = run(&prep, kind, &d);
        assert!(r.peaks[channel::ROLL] < 1e-12, "{kind}: roll {}", r.peaks[channel::ROLL]);
        assert!(r.peaks[channel::SEAT_ACC] > 0.1);
        // and with the seat off-centre, the seat's inertia does roll the body
        assert!(run(&prep, kind, &mid_with_gains()).peaks[channel::ROLL] > 1e-5);
    }
}

#[test]
fn active_with_zero_gains_is_passive_bit_for_bit() {
    let prep = default_prepared(Integrator::Rk4);
    let passive = run(&prep, SuspensionKind::Passive, &mid());
    let active = run(&prep, SuspensionKind::Active, &mid().with_gains(0.0, 0.0));
    assert_eq!(passive, active);
    let semi = run(&prep, SuspensionKind::SemiActive, &mid().with_gains(0.0, 0.0));
    assert_eq!(passive, semi);
}

#[test]
fn semi_active_actuator_never_adds_energy() {
    let prep = default_prepared(Integrator::Rk4);
    for gains in [(500.0, 500.0), (2500.0, 4000.0), (5000.0, 5000.0)] {
        let d = mid().with_gains(gains.0, gains.1);
        let semi = run(&prep, SuspensionKind::SemiActive, &d);
        assert_eq!(semi.peaks[channel::ACTUATOR_POWER], 0.0, "semi-active fed power in at gains {gains:?}");
        // the same gains in the active law do feed power in, and semi-active does act
        assert!(run(&prep, SuspensionKind::Active, &d).peaks[channel::ACTUATOR_POWER] > 1.0);
        assert_ne!(semi.peaks[channel::SEAT_ACC], run(&prep, SuspensionKind::Passive, &d).peaks[channel::SEAT_ACC]);
    }
}

#[test]
fn halving_dt_changes_objectives_and_constraints_by_less_than_half_a_percent() {
    for integrator in [Integrator::Rk4, Integrator::Exact] {
        for kind in SuspensionKind::ALL.into_iter().filter(|&k| check_integrator(k, integrator).is_ok()) {
            let coarse = run(&default_prepared(integrator), kind, &mid_with_gains());
            let fine =
                run(&prepared(RoadProfile::default_double_bump(), 5.0, 5e-4, integrator), kind, &mid_with_gains());
            assert_close(&coarse, &fine, 5e-3, &format!("{kind} {integrator:?} dt 1e-3 vs 5e-4"));
        }
    }
}

#[test]
fn rk4_agrees_with_the_exact_discretisation() {
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        for design in [
            mid_with_gains(),
            SuspensionDesign { k: [13e3, 13e3, 30e3, 30e3], c: [500.0; 4], ..mid() }.with_gains(5000.0, 0.0),
        ] {
            let exact = run(&default_prepared(Integrator::Exact), kind, &design);
            let rk4 = run(&default_prepared(Integrator::Rk4), kind, &design);
            assert_close(&rk4, &exact, 1e-3, &format!("{kind} RK4 vs exact at dt 1e-3"));
            let rk4_fine =
                run(&prepared(RoadProfile::default_double_bump(), 5.0, 1e-4, Integrator::Rk4), kind, &design);
            assert_close(&rk4, &rk4_fine, 1e-3, &format!("{kind} RK4 dt 1e-3 vs dt 1e-4"));
        }
    }
}

#[test]
fn a_design_gives_the_same_bits_in_any_batch_position() {
    same_bits_in_any_batch_position(&default_prepared(Integrator::Rk4));
    same_bits_in_any_batch_position(&default_prepared(Integrator::Exact));
    // A step too large for the lane series: such designs take the reference's discretisation.
    same_bits_in_any_batch_position(&prepared(RoadProfile::default_double_bump(), 2.0, 8e-3, Integrator::Exact));
}

/// The laws the scenario's integrator can step.
fn steppable(prep: &PreparedScenario) -> Vec<SuspensionKind> {
    SuspensionKind::ALL.into_iter().filter(|&k| check_integrator(k, prep.scenario().sim.integrator).is_ok()).collect()
}

fn same_bits_in_any_batch_position(prep: &PreparedScenario) {
    let designs: Vec<SuspensionDesign> = (0..11)
        .map(|i| {
            SuspensionDesign { k_seat: 60_000.0 + 7_000.0 * i as f64, ..mid() }.with_gains(300.0 * i as f64, 4000.0)
        })
        .collect();
    for kind in steppable(prep) {
        let batch = simulate_batch(prep, kind, &designs);
        let mut reversed = designs.clone();
        reversed.reverse();
        let back = simulate_batch(prep, kind, &reversed);
        for (i, d) in designs.iter().enumerate() {
            assert_eq!(batch[i], run(prep, kind, d), "{kind} design {i}");
            assert_eq!(batch[i], back[designs.len() - 1 - i]);
        }
    }
}

#[test]
fn an_unstable_design_reports_nan_not_a_plausible_peak() {
    for integrator in [Integrator::Rk4, Integrator::Exact] {
        let prep = default_prepared(integrator);
        // negative damping everywhere is unstable
        let d = SuspensionDesign { c: [-20_000.0; 4], ..mid() };
        let r = run(&prep, SuspensionKind::Passive, &d);
        assert!(r.peaks.iter().all(|p| p.is_nan()), "{integrator:?}: {:?}", r.peaks);
    }
}

#[test]
fn a_design_whose_discretisation_is_not_finite_reports_nan_and_leaves_its_batch_alone() {
    let prep = default_prepared(Integrator::Exact).with_comfort(true);
    // A spring of 1e300 N/m overflows the matrix exponential (through either route).
    let absurd = SuspensionDesign { k: [1e300; 4], ..mid() };
    let designs = [mid(), absurd, mid_with_gains()];
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        let batch = simulate_batch(&prep, kind, &designs);
        assert!(
            batch[1].peaks.iter().chain(batch[1].sums.iter().flatten()).all(|v| v.is_nan()),
            "{kind}: {:?}",
            batch[1]
        );
        assert_eq!(batch[0], run(&prep, kind, &designs[0]), "{kind}: a neighbour's result changed");
        assert_eq!(batch[2], run(&prep, kind, &designs[2]), "{kind}: a neighbour's result changed");
    }
}

#[test]
fn the_lane_exact_path_equals_the_one_design_reference_on_every_road() {
    let mut roads: Vec<(String, RoadProfile)> =
        common::road::PRESETS.iter().map(|&n| (n.to_string(), RoadProfile::preset(n).unwrap())).collect();
    roads.push(("iso8608:C seed 5".into(), RoadProfile::iso8608("iso8608:C", 5).unwrap().unwrap()));
    let mut state = 77;
    let mut worst = 0.0f64;
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        let space = common::design::DesignSpace::paper(kind);
        for (name, road) in &roads {
            let prep = prepared(road.clone(), 5.0, 1e-3, Integrator::Exact).with_comfort(true);
            let designs: Vec<_> = (0..64)
                .map(|_| {
                    let u = uniforms(&mut state, space.variables().len());
                    space.decode(
                        &space
                            .variables()
                            .iter()
                            .zip(u)
                            .map(|(v, u)| v.lower + u * (v.upper - v.lower))
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            for (design, fast) in designs.iter().zip(simulate_batch(&prep, kind, &designs)) {
                let reference = simulate_reference(&prep, kind, design);
                let values = |r: &Response| r.peaks.iter().chain(r.sums.iter().flatten()).copied().collect::<Vec<_>>();
                for (i, (a, b)) in values(&fast).iter().zip(values(&reference)).enumerate() {
                    // Relative to the value, or to 1e-12 of its channel's scale where it is ~0.
                    let err = (a - b).abs() / b.abs().max(1e-12);
                    worst = worst.max(err);
                    assert!(err < 1e-9, "{kind} on {name}: value {i} is {a}, the reference {b} (relative {err:e})");
                }
            }
        }
    }
    eprintln!("largest relative difference from the reference: {worst:e}");
}

#[test]
fn skipping_the_quiet_lead_in_changes_no_result() {
    // A start of -0.0 is not exactly rest to the kernel, so it steps the whole lead-in: the same
    // numbers either way (Response compares -0.0 and 0.0 as equal, as the metrics read them).
    let not_quite_rest = [-0.0; N_STATE];
    for (road, integrator) in [RoadProfile::default_double_bump(), RoadProfile::preset("R4").unwrap()]
        .into_iter()
        .flat_map(|r| [(r.clone(), Integrator::Rk4), (r, Integrator::Exact)])
    {
        let prep = prepared(road, 2.0, 1e-3, integrator).with_comfort(true);
        assert!(prep.quiet_lead_in_steps() > 400, "R1 and R4 stay flat for 0.5 s");
        for kind in steppable(&prep) {
            let skipped = run(&prep, kind, &mid_with_gains());
            let (stepped, trace) = simulate_traced(&prep, kind, &mid_with_gains(), &not_quite_rest);
            assert_eq!(skipped, stepped, "{kind}");
            assert!(skipped.peaks[channel::SEAT_ACC] > 0.1);
            let (from_rest, rest_trace) = simulate_traced(&prep, kind, &mid_with_gains(), &[0.0; N_STATE]);
            assert_eq!(from_rest, stepped, "{kind}");
            assert_eq!(rest_trace.t_s, trace.t_s);
            assert!(rest_trace.channels[..prep.quiet_lead_in_steps()].iter().flatten().all(|&v| v == 0.0));
        }
    }
    let rough = prepared(RoadProfile::iso8608("iso8608:C", 3).unwrap().unwrap(), 1.0, 1e-3, Integrator::Rk4);
    assert_eq!(rough.quiet_lead_in_steps(), 0, "a random road rises from its first sample on");
}

#[test]
fn peaks_are_refined_between_samples_only_where_the_step_resolves_the_design() {
    for integrator in [Integrator::Rk4, Integrator::Exact] {
        let prep = default_prepared(integrator);
        let sampled_prep = prep.clone().with_dense_peaks(false);
        for kind in steppable(&prep) {
            let dense = run(&prep, kind, &mid_with_gains());
            let sampled = run(&sampled_prep, kind, &mid_with_gains());
            assert_eq!(sampled.peak_fallbacks, 0, "{kind} {integrator:?}: nothing refined, nothing counted");
            // Refining only ever raises a peak above its grid samples, and it does raise them.
            for c in 0..channel::COUNT {
                assert!(dense.peaks[c] >= sampled.peaks[c], "{kind} {integrator:?} channel {c}");
                assert!(dense.peaks[c] <= sampled.peaks[c] * 1.01 + 1e-12, "{kind} {integrator:?} channel {c}");
            }
            let raised = (0..channel::COUNT).filter(|&c| dense.peaks[c] > sampled.peaks[c]).count();
            assert!(raised >= 10, "{kind} {integrator:?}: only {raised} channels refined");
            if kind != SuspensionKind::SemiActive {
                assert_eq!(dense.peak_fallbacks, 0, "{kind} {integrator:?}: a smooth law needs no fallback");
            }
        }
    }
    // At 40 ms the step does not resolve the wheel hop (|λ h| may exceed 2): the exact path, exact
    // at any step, keeps its grid samples as peaks, and says how many it kept.
    let coarse = prepared(RoadProfile::default_double_bump(), 5.0, 4e-2, Integrator::Exact);
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        let dense = run(&coarse, kind, &mid_with_gains());
        let sampled = run(&coarse.clone().with_dense_peaks(false), kind, &mid_with_gains());
        assert_eq!(dense.peaks, sampled.peaks, "{kind}");
        assert!(dense.peak_fallbacks > 0, "{kind}: the kept peaks are counted");
        assert!(dense.peaks.iter().all(|p| p.is_finite()));
    }
}

#[test]
fn dense_peaks_are_closer_to_a_fine_step_solution_than_grid_samples() {
    let fine = prepared(RoadProfile::default_double_bump(), 5.0, 1e-5, Integrator::Exact);
    let coarse = prepared(RoadProfile::default_double_bump(), 5.0, 2e-3, Integrator::Exact);
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        let reference = run(&fine, kind, &mid_with_gains());
        let dense = run(&coarse, kind, &mid_with_gains());
        let sampled = run(&coarse.clone().with_dense_peaks(false), kind, &mid_with_gains());
        for m in Metric::all().filter(|m| !m.needs_comfort()) {
            let r = m.value(&reference);
            if r == 0.0 {
                continue;
            }
            let (e_dense, e_sampled) = ((m.value(&dense) - r).abs() / r, (m.value(&sampled) - r).abs() / r);
            assert!(e_dense < 1e-3, "{kind} {}: dense {e_dense:e}", m.name());
            // (a grid sample may happen to sit on the top: then both are close to exact)
            assert!(e_dense <= e_sampled + 1e-5, "{kind} {}: dense {e_dense:e} vs sampled {e_sampled:e}", m.name());
        }
    }
}
