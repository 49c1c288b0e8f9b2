//! The accuracy table's targets: every peak metric of 64 random designs per road (R1-R7 and an
//! ISO 8608 road) and law, at dt = 0.5, 1 and 2 ms, against the simulator's own fine-step solution
//! (the exact path of the linear laws, RK4 for the semi-active law, at dt = 1e-5 s), with and
//! without dense output. `coordinator bench --part accuracy` prints the same table with costs.

use common::design::SuspensionKind;
use common::simulate::Integrator;
use common::simulate::accuracy::{AccuracyRow, AccuracySettings, accuracy_table, markdown};

fn row<'a>(rows: &'a [AccuracyRow], kind: SuspensionKind, integrator: Integrator, dt_s: f64, dense: bool) -> &'a AccuracyRow {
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
        for (dt, target) in [(1e-3, 5e-4), (2e-3, 1e-3)] {
            let dense = row(&rows, kind, Integrator::Exact, dt, true);
            assert!(dense.worst <= target, "{kind} exact at {dt} s: worst {:.4} % > {:.2} %", 100.0 * dense.worst, 100.0 * target);
            // Dense output is what gets there: the grid samples alone miss the target by far.
            let sampled = row(&rows, kind, Integrator::Exact, dt, false);
            assert!(sampled.worst > 2.0 * dense.worst, "{kind} at {dt}: sampled {} vs dense {}", sampled.worst, dense.worst);
        }
    }
    // The semi-active law on RK4 at 1 ms: the README states this figure.
    let semi = row(&rows, SuspensionKind::SemiActive, Integrator::Rk4, 1e-3, true);
    let semi_sampled = row(&rows, SuspensionKind::SemiActive, Integrator::Rk4, 1e-3, false);
    assert!(semi.worst < semi_sampled.worst, "semi-active: dense {} vs sampled {}", semi.worst, semi_sampled.worst);
    assert!(semi.worst <= 5e-3, "semi-active RK4 at 1 ms: worst {:.4} %", 100.0 * semi.worst);
}
