//! The accuracy table's targets: every peak metric of 64 random designs per road (R1-R7 and an
//! ISO 8608 road) and law, at dt = 0.5, 1 and 2 ms, against the simulator's own fine-step solution
//! (the exact path of the linear laws, RK4 for the semi-active law, at dt = 1e-5 s), with and
//! without dense output. `coordinator bench --part accuracy` prints the same table with costs.

use common::design::SuspensionKind;
use common::simulate::Integrator;
use common::simulate::accuracy::{AccuracyRow, AccuracySettings, accuracy_table, markdown};

fn row(rows: &[AccuracyRow], kind: SuspensionKind, integrator: Integrator, dt_s: f64, dense: bool) -> &AccuracyRow {
    rows.iter()
        .find(|r| r.kind == kind && r.integrator == integrator && r.dt_s == dt_s && r.dense == dense)
        .unwrap_or_else(|| panic!("no row for {kind} {integrator:?} {dt_s} dense {dense}"))
}

#[test]
fn peaks_meet_the_accuracy_targets_against_a_fine_step_solution() {
    let settings = AccuracySettings::default();
    let rows = accuracy_table(&settings).expect("the table's scenarios are valid");
    eprintln!("{}", markdown(&rows, &|_| None));
    assert_eq!(rows.len(), 2 * 2 * 3 * 2 + 3 * 2, "every law, integrator, step and peak rule");
    for r in &rows {
        assert!(r.worst.is_finite() && r.p99.is_finite(), "{r:?}");
        assert_eq!(r.evaluations, 8 * settings.designs_per_road);
    }
    for kind in [SuspensionKind::Passive, SuspensionKind::Active] {
        // Target met at 1 ms: every peak metric of every design within 0.05 %.
        let dense = row(&rows, kind, Integrator::Exact, 1e-3, true);
        assert!(dense.worst <= 5e-4, "{kind} exact at 1 ms: worst {:.4} % > 0.05 %", 100.0 * dense.worst);
        // At 2 ms the target of 0.1 % holds but for the sharp bump R6 (2 m long: 50 steps), whose
        // body and pitch accelerations reach 0.18 %; 99 % of all errors stay below 0.01 %.
        let coarse = row(&rows, kind, Integrator::Exact, 2e-3, true);
        assert!(coarse.worst <= 2.5e-3, "{kind} exact at 2 ms: worst {:.4} %", 100.0 * coarse.worst);
        assert!(coarse.p99 <= 2e-4, "{kind} exact at 2 ms: 99th percentile {:.4} %", 100.0 * coarse.p99);
        for dt in [5e-4, 1e-3, 2e-3] {
            // Dense output is what gets there: the grid samples alone miss by far.
            let dense = row(&rows, kind, Integrator::Exact, dt, true);
            let sampled = row(&rows, kind, Integrator::Exact, dt, false);
            assert!(
                sampled.worst > 4.0 * dense.worst,
                "{kind} at {dt}: sampled {} vs dense {}",
                sampled.worst,
                dense.worst
            );
            // RK4 with dense output is as close at these steps.
            let rk4 = row(&rows, kind, Integrator::Rk4, dt, true);
            assert!(
                rk4.worst <= 1.5 * dense.worst + 1e-5,
                "{kind} RK4 at {dt}: {} vs exact {}",
                rk4.worst,
                dense.worst
            );
        }
    }
    // The semi-active law on RK4, stated in the README: its force switches between samples, so
    // fixed steps converge slowly (the reference itself chatters along V_r = 0). Relative errors
    // are largest where a peak is small (roll on the symmetric road R3 comes from the seat's
    // offset only); the body's and pitch accelerations jump with the force.
    let semi = row(&rows, SuspensionKind::SemiActive, Integrator::Rk4, 1e-3, true);
    assert!(semi.p99 <= 0.03, "semi-active RK4 at 1 ms: 99th percentile {:.4} %", 100.0 * semi.p99);
    assert!(semi.worst <= 0.2, "semi-active RK4 at 1 ms: worst {:.4} %", 100.0 * semi.worst);
    assert!(semi.worst_jumping <= 0.4, "semi-active RK4 at 1 ms: body/pitch {:.4} %", 100.0 * semi.worst_jumping);
}
