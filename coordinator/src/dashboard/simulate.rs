//! A front member's time responses, simulated by the dashboard itself with the run's scenario
//! (from its meta), so no worker is disturbed: seat acceleration, roll, suspension and tyre
//! deflections, thinned for the page (each bucket keeps its smallest and largest sample, so peaks
//! survive), beside the run's constraint limits and the paper's chosen peaks. A run's meta may
//! ask for far more than a page needs (the protocol's budget allows 2,000,000 steps, and a trace
//! keeps every one), so the cost is checked before anything runs ([`check_cost`]).

use serde_json::{Value, json};

use common::design::{DesignSpace, SuspensionKind};
use common::metrics::Metric;
use common::model::N_STATE;
use common::problems::{ProblemSpec, SuspensionSpec};
use common::simulate::{Trace, channel, simulate_traced};

use crate::report::{PAPER_ROLL, PAPER_SEAT};

/// Samples per channel sent to the page at most.
pub const MAX_SAMPLES: usize = 1200;
/// Time steps of one simulation at most: ten times the paper's scenario (5 s at 1 ms); a trace of
/// this many steps is about 12 MB.
pub const MAX_STEPS: f64 = 50_000.0;
/// Road terms evaluated over one simulation at most (harmonics and bumps, twice a step): ten
/// times an ISO 8608 road of the default 400 harmonics over the paper's scenario.
pub const MAX_ROAD_TERMS: f64 = 4e7;

/// Whether design responses of `spec` are cheap enough to simulate here, or why not.
pub fn check_cost(spec: &SuspensionSpec) -> Result<(), String> {
    let sim = &spec.scenario.sim;
    let steps = sim.t_end_s / sim.dt_s;
    if !(steps.is_finite() && steps <= MAX_STEPS) {
        return Err(format!("this run's scenario has {steps:.0} steps; the dashboard simulates at most {MAX_STEPS}"));
    }
    let road = &spec.scenario.road;
    let terms = road.random.as_ref().map_or(0, |r| r.harmonics) + road.left.len() + road.right.len();
    let work = 2.0 * steps * terms as f64;
    if work > MAX_ROAD_TERMS {
        return Err(format!(
            "this run's road takes {work:.0} terms to sample; the dashboard samples at most {MAX_ROAD_TERMS}"
        ));
    }
    Ok(())
}

/// One chart of the page: its channels and the metric whose limit applies.
struct Panel {
    key: &'static str,
    title: &'static str,
    unit: &'static str,
    channels: &'static [usize],
    limited: Option<Metric>,
}

const PANELS: [Panel; 4] = [
    Panel { key: "seat_acc", title: "Seat acceleration", unit: "m/s²", channels: &[channel::SEAT_ACC], limited: None },
    Panel { key: "roll", title: "Roll angle", unit: "rad", channels: &[channel::ROLL], limited: None },
    Panel {
        key: "suspension",
        title: "Suspension deflections",
        unit: "m",
        channels: &channel::SUSPENSION,
        limited: Some(Metric::MAX_SUSPENSION_DEFLECTION),
    },
    Panel {
        key: "tyre",
        title: "Tyre deflections",
        unit: "m",
        channels: &channel::TYRE,
        limited: Some(Metric::MAX_TYRE_DEFLECTION),
    },
];

/// Corner names of the four deflection channels, in their order.
const CORNERS: [&str; 4] = ["11 front left", "12 front right", "21 rear left", "22 rear right"];

/// Min and max of each bucket of `values`, in time order: at most about `max` points.
pub fn envelope(t: &[f64], values: &[f64], max: usize) -> Vec<[f64; 2]> {
    let bucket = values.len().div_ceil((max / 2).max(1)).max(1);
    let mut out = Vec::with_capacity(2 * values.len().div_ceil(bucket));
    for start in (0..values.len()).step_by(bucket) {
        let end = (start + bucket).min(values.len());
        let by = |better: fn(f64, f64) -> bool| {
            (start..end).fold(start, |best, i| if better(values[i], values[best]) { i } else { best })
        };
        let (lo, hi) = (by(|a, b| a < b), by(|a, b| a > b));
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push([t[a], values[a]]);
        if b != a {
            out.push([t[b], values[b]]);
        }
    }
    out
}

/// The time responses of design `x` of the suspension problem `spec`.
pub fn responses(spec: &SuspensionSpec, x: &[f64]) -> Result<Value, String> {
    check_cost(spec)?;
    let space = DesignSpace::new(spec.kind, &spec.design_space).map_err(|e| e.to_string())?;
    space.validate(x).map_err(|e| e.to_string())?;
    let prepared = spec.scenario.prepare().map_err(|e| e.to_string())?;
    let (response, trace) = simulate_traced(&prepared, spec.kind, &space.decode(x), &[0.0; N_STATE]);
    let kind_index = SuspensionKind::ALL.iter().position(|k| *k == spec.kind);
    let panels: Vec<Value> = PANELS
        .iter()
        .map(|&Panel { key, title, unit, channels, limited }| {
            let limit = limited.and_then(|m| spec.constraints.iter().find(|c| c.metric == m)).map(|c| c.limit);
            // The paper's chosen design's peak, on the paper's (unpublished) road: a reference, not a limit.
            let paper = match key {
                "seat_acc" => kind_index.map(|i| PAPER_SEAT[i]),
                "roll" => kind_index.map(|i| PAPER_ROLL[i]),
                _ => None,
            };
            let series: Vec<Value> = channels
                .iter()
                .enumerate()
                .map(|(k, &ch)| {
                    let name = if channels.len() == 4 { CORNERS[k] } else { title };
                    json!({"name": name, "points": trace_envelope(&trace, ch), "peak": response.peaks[ch]})
                })
                .collect();
            json!({"key": key, "title": title, "unit": unit, "limit": limit, "paper": paper, "series": series})
        })
        .collect();
    let objectives: Vec<Value> =
        spec.objectives.iter().map(|m| json!({"name": m.name(), "value": m.value(&response)})).collect();
    Ok(
        json!({"kind": spec.kind.name(), "panels": panels, "objectives": objectives, "t_end_s": spec.scenario.sim.t_end_s}),
    )
}

fn trace_envelope(trace: &Trace, ch: usize) -> Vec<[f64; 2]> {
    let values: Vec<f64> = trace.channels.iter().map(|row| row[ch]).collect();
    envelope(&trace.t_s, &values, MAX_SAMPLES)
}

/// The suspension problem of a run whose designs can be simulated here, or why not.
pub fn simulable(problem: &ProblemSpec) -> Result<&SuspensionSpec, String> {
    match problem {
        ProblemSpec::Suspension(spec) => check_cost(spec).map(|()| spec.as_ref()),
        _ => Err("this run's problem is not a suspension: it has no time responses".into()),
    }
}

/// The time responses of design `x` of a run's problem, if it is a suspension problem cheap
/// enough to simulate.
pub fn simulate(problem: &ProblemSpec, x: &[f64]) -> Result<Value, String> {
    simulable(problem).and_then(|spec| responses(spec, x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_the_peaks_and_the_bound() {
        let t: Vec<f64> = (0..5001).map(|i| i as f64 * 1e-3).collect();
        let v: Vec<f64> =
            t.iter().map(|t| (40.0 * t).sin() * if (2.5..2.501).contains(t) { 9.0 } else { 1.0 }).collect();
        let e = envelope(&t, &v, 1000);
        assert!(e.len() <= 1002, "{}", e.len());
        let peak = e.iter().map(|p| p[1].abs()).fold(0.0, f64::max);
        assert_eq!(peak, v.iter().map(|x| x.abs()).fold(0.0, f64::max));
        assert!(e.windows(2).all(|w| w[0][0] < w[1][0]), "in time order");
        assert_eq!(envelope(&t[..3], &v[..3], 1000).len(), 3);
    }

    #[test]
    fn a_simulated_front_member_gives_back_its_objectives() {
        let config = crate::config::RunConfig::default();
        let spec = crate::jobs::problem_spec(&config, Some(SuspensionKind::Active), false).unwrap();
        let problem = spec.build().unwrap();
        let x: Vec<f64> = problem.bounds().iter().map(|(l, u)| 0.3 * l + 0.7 * u).collect();
        let scores = problem.evaluate_batch(std::slice::from_ref(&x)).remove(0).unwrap();
        let shown = simulate(&spec, &x).unwrap();
        let objectives: Vec<f64> =
            shown["objectives"].as_array().unwrap().iter().map(|o| o["value"].as_f64().unwrap()).collect();
        assert_eq!(objectives, scores.objectives, "the dashboard simulates what the run scored");
        let panels = shown["panels"].as_array().unwrap();
        assert_eq!(panels.len(), 4);
        assert_eq!(panels[2]["limit"], 0.127);
        assert_eq!(panels[3]["limit"], 0.05);
        assert_eq!(panels[0]["paper"], 1.08);
        assert_eq!(panels[3]["series"].as_array().unwrap().len(), 4);
        assert!(simulate(&ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1), &[0.5; 30]).is_err());
    }

    #[test]
    fn a_costly_scenario_is_refused_before_it_runs() {
        let config = crate::config::RunConfig::default();
        let ProblemSpec::Suspension(mut paper) =
            crate::jobs::problem_spec(&config, Some(SuspensionKind::Passive), false).unwrap()
        else {
            unreachable!()
        };
        // At 1 ms (the figures below are steps at that step).
        paper.scenario.sim.dt_s = 1e-3;
        assert!(check_cost(&paper).is_ok(), "the paper's scenario");
        // Within the protocol's budget (so a worker would build it), but not a page's.
        let mut long = paper.clone();
        long.scenario.sim.t_end_s = 2000.0;
        assert!(ProblemSpec::Suspension(long.clone()).check_budget().is_ok());
        let why = simulate(&ProblemSpec::Suspension(long), &[0.5; 4]).unwrap_err();
        assert!(why.contains("2000000 steps"), "{why}");
        let mut rough = paper.clone();
        rough.scenario.road.random = Some(common::road::RandomRoad { harmonics: 5000, ..Default::default() });
        assert!(check_cost(&rough).unwrap_err().contains("terms"));
        let mut nan = *paper;
        nan.scenario.sim.dt_s = 0.0;
        assert!(check_cost(&nan).is_err(), "infinitely many steps");
    }
}
