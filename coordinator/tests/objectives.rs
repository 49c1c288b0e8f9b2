//! Objective selection beyond the paper: three objectives end to end, comfort metrics as
//! objectives and constraints, and refusals of bad selections.

use std::process::Command;

use common::design::SuspensionKind;
use common::metrics::{ConstraintSpec, Metric};
use common::problems::{ProblemSpec, SuspensionSpec};
use common::simulate::{Scenario, SimSettings};
use coordinator::evaluator::DirectEvaluator;
use coordinator::indicators::hypervolume;
use coordinator::optimizer::Nsga2Params;
use coordinator::optimizer::sorting::dominates;
use coordinator::run::{RunState, optimise_from};

#[test]
fn a_three_objective_run_ends_with_a_front_that_dominates_its_first() {
    let objectives = vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL, Metric::from_name("weighted_rms_seat_acc").unwrap()];
    let spec = ProblemSpec::Suspension(Box::new(SuspensionSpec {
        kind: SuspensionKind::SemiActive,
        scenario: Scenario { sim: SimSettings { t_end_s: 4.0, ..SimSettings::default() }, ..Scenario::default() },
        design_space: Default::default(),
        objectives,
        constraints: ConstraintSpec::paper(),
        robust: None,
    }));
    let problem: std::sync::Arc<dyn common::problems::Problem> = std::sync::Arc::from(spec.build().unwrap());
    let state = RunState::new(
        problem.as_ref(),
        Nsga2Params { pop_size: 32, generations: 25, seed: 4, ..Nsga2Params::default() },
    )
    .unwrap();
    let mut first: Option<Vec<Vec<f64>>> = None;
    let outcome = optimise_from(state, &mut DirectEvaluator::new(problem.clone(), 0), &mut |s, _| {
        if first.is_none() {
            first = Some(s.optimizer.front().iter().map(|p| p.objectives.clone()).collect());
        }
        Ok(true)
    })
    .unwrap();
    let first = first.unwrap();
    let last = outcome.front_objectives();
    assert!(!first.is_empty() && !last.is_empty());
    assert!(last.iter().all(|p| p.len() == 3));
    for p in &first {
        assert!(last.iter().any(|q| q == p || dominates(q, p)), "initial {p:?} is not dominated by the final front");
    }
    // and strictly better as a whole: the 3-D hypervolume grows (reference: the first front's worst, +10 %)
    let reference: Vec<f64> =
        (0..3).map(|k| 1.1 * first.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max)).collect();
    assert!(hypervolume(&last, &reference) > hypervolume(&first, &reference));
}

#[test]
fn objectives_and_constraints_are_chosen_by_name_on_the_command_line() {
    let dir = std::env::temp_dir().join(format!("objectives-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args([
            "run",
            "--suspension",
            "passive",
            "--pop",
            "12",
            "--generations",
            "3",
            "--t-end",
            "2",
            "--quiet",
            "--no-plots",
        ])
        .args(["--objectives", "vdv_seat,rms_tyre_deflection", "--constraints", "max_suspension_deflection<=0.127"])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let header = std::fs::read_to_string(dir.join("front.csv")).unwrap().lines().next().unwrap().to_string();
    assert!(header.ends_with(",vdv_seat,rms_tyre_deflection,suspension_travel"), "{header}");
    std::fs::remove_dir_all(&dir).ok();
    for (flag, value, expected) in [
        ("--objectives", "max_seat_acc,comfort", "unknown metric `comfort`"),
        ("--objectives", "max_seat_acc", "give two or more objectives"),
        ("--constraints", "max_roll<0.1", "not of the form metric<=limit"),
        ("--constraints", "max_roll<=wide", "is not a number"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["run", flag, value, "--print-config"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        // --print-config reports the effective configuration only when it is valid
        if expected == "give two or more objectives" {
            let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
                .args(["run", flag, value, "--out", "/nonexistent/x"])
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success() && err.contains(expected), "{flag} {value}: {err}");
        } else {
            assert!(!out.status.success() && err.contains(expected), "{flag} {value}: {err}");
        }
    }
}

#[test]
fn robust_scores_are_the_worst_or_the_mean_over_the_roads() {
    use common::problems::{Aggregate, Robust};
    use common::road::RoadProfile;
    let roads = [
        RoadProfile::preset("R1").unwrap(),
        RoadProfile::preset("R7").unwrap(),
        RoadProfile::iso8608("iso8608:C:5", 0).unwrap().unwrap(),
    ];
    let spec = |road: &RoadProfile, robust: Option<Robust>| {
        ProblemSpec::Suspension(Box::new(SuspensionSpec {
            kind: SuspensionKind::Active,
            scenario: Scenario { road: road.clone(), ..Scenario::default() },
            design_space: Default::default(),
            objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL],
            constraints: ConstraintSpec::paper(),
            robust,
        }))
        .build()
        .unwrap()
    };
    let x: Vec<f64> = spec(&roads[0], None).bounds().iter().map(|(l, u)| l + 0.3 * (u - l)).collect();
    let single: Vec<_> =
        roads.iter().map(|r| spec(r, None).evaluate_batch(std::slice::from_ref(&x))[0].clone().unwrap()).collect();
    for aggregate in [Aggregate::Worst, Aggregate::Mean] {
        let robust = spec(&roads[0], Some(Robust { roads: roads[1..].to_vec(), aggregate }));
        let scores = robust.evaluate_batch(std::slice::from_ref(&x))[0].clone().unwrap();
        for k in 0..2 {
            let values: Vec<f64> = single.iter().map(|s| s.objectives[k]).collect();
            let expected = match aggregate {
                Aggregate::Worst => values.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                Aggregate::Mean => values.iter().sum::<f64>() / 3.0,
            };
            assert_eq!(scores.objectives[k], expected, "{aggregate:?} objective {k}");
        }
        for k in 0..2 {
            let worst = single.iter().map(|s| s.constraints[k]).fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(scores.constraints[k], worst, "constraints hold on every road");
        }
    }
}

#[test]
fn a_robust_study_reports_both_designs_on_held_out_roads() {
    let dir = std::env::temp_dir().join(format!("robust-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["run", "--suspension", "semi-active", "--robust", "mean", "--robust-roads", "iso8608:C:1,R7"])
        .args(["--pop", "12", "--generations", "3", "--quiet", "--no-plots", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(dir.join("semi-active").join("front.csv").exists());
    assert!(dir.join("semi-active-robust").join("front.csv").exists());
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("## Robust designs on roads neither was tuned on"), "{report}");
    assert!(report.contains("| semi-active | iso8608:C:101 |") && report.contains("worst of these"));
    std::fs::remove_dir_all(&dir).ok();
}
