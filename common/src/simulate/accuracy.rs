//! The accuracy table: every peak metric at a coarse step against a fine-step solution computed
//! by the simulator itself (the exact path of the linear laws, RK4 for the semi-active law, both
//! at `fine_dt_s`), over random designs on the preset roads and an ISO 8608 road, with and
//! without dense output. `common/tests/accuracy.rs` holds the targets; `coordinator bench --part
//! accuracy` prints the table with each case's cost.

use crate::design::{DesignSpace, SuspensionDesign, SuspensionKind};
use crate::metrics::Metric;
use crate::road::{PRESETS, RoadProfile};

use super::{
    Integrator, PreparedScenario, Response, Scenario, ScenarioError, SimSettings, check_integrator, simulate_batch,
};

/// What the table covers.
#[derive(Clone, Debug, PartialEq)]
pub struct AccuracySettings {
    /// Random designs per road and law.
    pub designs_per_road: usize,
    /// Seed of the designs.
    pub seed: u64,
    /// Step of the reference solution, s.
    pub fine_dt_s: f64,
    /// Simulated time, s (5 s holds both bumps of every preset and their decay).
    pub t_end_s: f64,
    /// Coarse steps, s.
    pub dts_s: Vec<f64>,
    /// Roads are spread over this many threads.
    pub threads: usize,
}

impl Default for AccuracySettings {
    fn default() -> Self {
        Self {
            designs_per_road: 64,
            seed: 25,
            fine_dt_s: 1e-5,
            t_end_s: 5.0,
            dts_s: vec![5e-4, 1e-3, 2e-3],
            threads: 2,
        }
    }
}

/// One law, integrator, step and peak rule, over every road and design.
#[derive(Clone, Debug, PartialEq)]
pub struct AccuracyRow {
    pub kind: SuspensionKind,
    pub integrator: Integrator,
    pub dt_s: f64,
    /// Peaks refined between samples (`false`: the largest grid sample, as before dense output).
    pub dense: bool,
    /// The largest relative error of any peak metric of any design on any road, but those that
    /// jump under the law ([`jumps`]).
    pub worst: f64,
    /// Where it was: metric and road.
    pub worst_metric: &'static str,
    pub worst_road: String,
    /// The 99th percentile of the relative errors (every metric of every design and road).
    pub p99: f64,
    /// The largest relative error of the metrics that jump under the law (0 if none).
    pub worst_jumping: f64,
    /// Bracketed peaks that kept their sampled value, summed over designs and roads.
    pub fallbacks: u64,
    /// Designs simulated (roads times designs per road).
    pub evaluations: usize,
}

/// The roads of the table: the presets R1..R7 and an ISO 8608 class C road (seed 1).
pub fn roads() -> Vec<(String, RoadProfile)> {
    let mut roads: Vec<(String, RoadProfile)> =
        PRESETS.iter().map(|&n| (n.to_string(), RoadProfile::preset(n).expect("a preset"))).collect();
    let iso = RoadProfile::iso8608("iso8608:C", 1).expect("an ISO 8608 name").expect("a valid class");
    roads.push(("iso8608:C:1".into(), iso));
    roads
}

/// The metrics the table checks: every peak (not the comfort sums).
pub fn peak_metrics() -> Vec<Metric> {
    Metric::all().filter(|m| !m.needs_comfort()).collect()
}

/// The integrators of the table for a law (the exact path only for the linear laws).
pub fn integrators(kind: SuspensionKind) -> Vec<Integrator> {
    [Integrator::Exact, Integrator::Rk4].into_iter().filter(|&i| check_integrator(kind, i).is_ok()).collect()
}

/// `n` random designs of the paper's design space of `kind` (splitmix64, uniform in the bounds).
pub fn random_designs(kind: SuspensionKind, n: usize, state: &mut u64) -> Vec<SuspensionDesign> {
    let space = DesignSpace::paper(kind);
    let mut next = || {
        *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let x: Vec<f64> = space.variables().iter().map(|v| v.lower + next() * (v.upper - v.lower)).collect();
            space.decode(&x)
        })
        .collect()
}

/// Relative errors of every peak metric of `coarse` against `fine` (metrics whose reference is
/// exactly 0, such as a passive car's actuator power, are left out), with the metric's name.
pub fn relative_errors(coarse: &Response, fine: &Response, metrics: &[Metric]) -> Vec<(f64, &'static str)> {
    metrics
        .iter()
        .filter_map(|m| {
            let (c, f) = (m.value(coarse), m.value(fine));
            (f != 0.0).then(|| (((c - f) / f).abs(), m.name()))
        })
        .collect()
}

/// Metrics whose channel jumps under the law (the semi-active force switches between samples,
/// and with it the body's and the pitch acceleration): their peaks depend on where the grid
/// falls, so the table reports them apart.
pub fn jumps(kind: SuspensionKind, metric: &str) -> bool {
    kind == SuspensionKind::SemiActive && matches!(metric, "max_body_acc" | "max_pitch_acc")
}

/// Errors of one road and law: per case (same order as `cases`), every relative error with its
/// metric, and the fallbacks.
type RoadErrors = Vec<(Vec<(f64, &'static str)>, u64)>;

/// The cases of one law: every integrator and step, sampled and dense.
fn cases(kind: SuspensionKind, dts_s: &[f64]) -> Vec<(Integrator, f64, bool)> {
    let mut cases = Vec::new();
    for integrator in integrators(kind) {
        for &dt in dts_s {
            for dense in [false, true] {
                cases.push((integrator, dt, dense));
            }
        }
    }
    cases
}

/// `prep` with another integrator (the road sampled once serves both).
fn with_integrator(prep: &PreparedScenario, integrator: Integrator) -> PreparedScenario {
    let mut scenario = prep.scenario.clone();
    scenario.sim.integrator = integrator;
    PreparedScenario { scenario, ..prep.clone() }
}

/// Every law's errors on one road: the road is sampled once per step.
fn road_errors(
    settings: &AccuracySettings,
    road: &RoadProfile,
    designs: &[Vec<SuspensionDesign>],
) -> Result<Vec<RoadErrors>, ScenarioError> {
    let metrics = peak_metrics();
    let prepare = |dt_s| {
        Scenario {
            road: road.clone(),
            sim: SimSettings { t_end_s: settings.t_end_s, dt_s, integrator: Integrator::Exact },
            ..Scenario::default()
        }
        .prepare()
    };
    let fine = prepare(settings.fine_dt_s)?;
    let coarse: Vec<PreparedScenario> = settings.dts_s.iter().map(|&dt| prepare(dt)).collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    for (kind, designs) in SuspensionKind::ALL.into_iter().zip(designs) {
        // The reference: exact for the linear laws, RK4 for the semi-active one, at the fine step.
        let reference = simulate_batch(&with_integrator(&fine, integrators(kind)[0]), kind, designs);
        let mut per_case = Vec::new();
        for (integrator, dt, dense) in cases(kind, &settings.dts_s) {
            let index = settings.dts_s.iter().position(|&d| d == dt).expect("a step of the settings");
            let prep = with_integrator(&coarse[index], integrator).with_dense_peaks(dense);
            let results = simulate_batch(&prep, kind, designs);
            let errors: Vec<_> =
                results.iter().zip(&reference).flat_map(|(c, f)| relative_errors(c, f, &metrics)).collect();
            let fallbacks = results.iter().map(|r| r.peak_fallbacks as u64).sum();
            per_case.push((errors, fallbacks));
        }
        out.push(per_case);
    }
    Ok(out)
}

/// The table: one row per law, integrator, step and peak rule.
pub fn accuracy_table(settings: &AccuracySettings) -> Result<Vec<AccuracyRow>, ScenarioError> {
    let roads = roads();
    // designs[road][law], drawn in that order from one seeded stream.
    let mut state = settings.seed;
    let designs: Vec<Vec<Vec<SuspensionDesign>>> = roads
        .iter()
        .map(|_| {
            SuspensionKind::ALL.iter().map(|&k| random_designs(k, settings.designs_per_road, &mut state)).collect()
        })
        .collect();
    // Roads in parallel, each thread taking every `threads`-th road.
    let threads = settings.threads.clamp(1, roads.len());
    let per_road: Vec<Result<Vec<RoadErrors>, ScenarioError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (roads, designs) = (&roads, &designs);
                scope.spawn(move || {
                    (t..roads.len())
                        .step_by(threads)
                        .map(|r| (r, road_errors(settings, &roads[r].1, &designs[r])))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        let mut all: Vec<_> = handles.into_iter().flat_map(|h| h.join().expect("an accuracy thread")).collect();
        all.sort_by_key(|(r, _)| *r);
        all.into_iter().map(|(_, e)| e).collect()
    });
    let per_road = per_road.into_iter().collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    for (law, kind) in SuspensionKind::ALL.into_iter().enumerate() {
        for (i, (integrator, dt_s, dense)) in cases(kind, &settings.dts_s).into_iter().enumerate() {
            let mut all: Vec<f64> = Vec::new();
            let (mut worst, mut worst_metric, mut worst_road) = (0.0, "", String::new());
            let mut worst_jumping = 0.0f64;
            let mut fallbacks = 0;
            for (r, road) in per_road.iter().enumerate() {
                let (errors, f) = &road[law][i];
                fallbacks += f;
                for &(e, metric) in errors {
                    if jumps(kind, metric) {
                        worst_jumping = if e.is_nan() { e } else { worst_jumping.max(e) };
                        continue;
                    }
                    // NaN (a failed simulation) counts as the worst.
                    if e > worst || e.is_nan() {
                        (worst, worst_metric, worst_road) = (e, metric, roads[r].0.clone());
                    }
                    all.push(e);
                }
            }
            all.sort_by(f64::total_cmp);
            let p99 = all.get((all.len() * 99) / 100).copied().unwrap_or(f64::NAN);
            let evaluations = roads.len() * settings.designs_per_road;
            rows.push(AccuracyRow {
                kind,
                integrator,
                dt_s,
                dense,
                worst,
                worst_metric,
                worst_road,
                p99,
                worst_jumping,
                fallbacks,
                evaluations,
            });
        }
    }
    Ok(rows)
}

/// The table as Markdown (errors in %), with `cost` (µs per evaluation, if measured) per row.
pub fn markdown(rows: &[AccuracyRow], cost: &dyn Fn(&AccuracyRow) -> Option<f64>) -> String {
    let mut s = String::from(
        "| law | integrator | dt | peaks | worst error | where | 99th percentile | body, pitch acc. (jumps) | fallbacks | us/evaluation |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let integrator = match r.integrator {
            Integrator::Rk4 => "rk4",
            Integrator::Exact => "exact",
        };
        let cost = cost(r).map_or("-".to_string(), |c| format!("{c:.1}"));
        let jumping =
            if r.kind == SuspensionKind::SemiActive { format!("{:.2} %", 100.0 * r.worst_jumping) } else { "-".into() };
        s += &format!(
            "| {} | {integrator} | {} ms | {} | {:.4} % | {} on {} | {:.4} % | {jumping} | {} | {cost} |\n",
            r.kind,
            r.dt_s * 1e3,
            if r.dense { "dense" } else { "sampled" },
            100.0 * r.worst,
            r.worst_metric,
            r.worst_road,
            100.0 * r.p99,
            r.fallbacks,
        );
    }
    s
}
