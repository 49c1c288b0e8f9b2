//! `report.md`: the chosen designs beside the paper's numbers, reductions against passive, the
//! designs' values, the robust comparison on held-out roads, and where the figures are.

use std::fmt::Write;

use anyhow::Result;

use common::design::SuspensionKind;
use common::road::{Bump, RoadProfile};
use common::simulate::Integrator;

use super::Chosen;
use crate::config::RunConfig;
use crate::indicators::{NORMALISED_REFERENCE, hypervolume, normalise};
use crate::jobs::problem_spec;
use crate::report::pick::Pick;

/// The paper's chosen designs (its Table 3), passive, active, semi-active.
pub(crate) const PAPER_SEAT: [f64; 3] = [3.06, 1.08, 1.2];
pub(crate) const PAPER_ROLL: [f64; 3] = [0.13, 0.06, 0.05];
pub(super) const PAPER_SEAT_REDUCTION: [&str; 3] = ["-", "65 %", "61 %"];
pub(super) const PAPER_ROLL_REDUCTION: [&str; 3] = ["-", "52 %", "55 %"];

/// What the report says of the road `name` (its profile, if it could be read): what it is, and
/// that it is not the paper's.
fn road_paragraph(name: &str, profile: Option<&RoadProfile>) -> String {
    let corrected = "and the paper's equations corrected for their sign and index errors. \
                     Our numbers therefore differ from the paper's; both are shown side by side.";
    let what = match profile {
        Some(p) if RoadProfile::preset("R1").as_ref() == Some(p) => {
            return format!(
                "**Our road is not the paper's.** The paper's double-bump road (its Figure 2) is not published; this \
                 study uses a documented reconstruction (R1: {}), {corrected}",
                describe_road(p)
            );
        }
        Some(p) => describe_road(p),
        None => "a road that could not be read back".into(),
    };
    format!(
        "**Our road is not the paper's.** The paper's double-bump road (its Figure 2) is not published, and this study \
         does not use our reconstruction of it (R1) either but road `{name}`: {what}; {corrected}"
    )
}

/// A road in words: its bumps per track, and its random profile.
pub(super) fn describe_road(road: &RoadProfile) -> String {
    let track = |bumps: &[Bump], wheels: &str| match bumps {
        [] => None,
        [b] => Some(format!(
            "a {} m x {} m (1 - cos) bump under the {wheels} wheels at {} m",
            b.height_m, b.length_m, b.start_m
        )),
        [b, more @ ..] if more.len() < 3 => {
            let at: Vec<String> = bumps.iter().map(|b| format!("{} m", b.start_m)).collect();
            let same = more.iter().all(|m| (m.height_m, m.length_m) == (b.height_m, b.length_m));
            Some(if same {
                format!(
                    "{} {} m x {} m (1 - cos) bumps under the {wheels} wheels at {}",
                    bumps.len(),
                    b.height_m,
                    b.length_m,
                    at.join(", ")
                )
            } else {
                format!("{} (1 - cos) bumps under the {wheels} wheels at {}", bumps.len(), at.join(", "))
            })
        }
        _ => {
            let (lo, hi) = bumps
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), b| (l.min(b.height_m), h.max(b.height_m)));
            let (first, last) =
                bumps.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(f, l), b| (f.min(b.start_m), l.max(b.start_m)));
            Some(format!(
                "{} (1 - cos) bumps of {lo} m to {hi} m under the {wheels} wheels from {first} m to {last} m",
                bumps.len()
            ))
        }
    };
    let mut parts: Vec<String> =
        [track(&road.left, "left"), track(&road.right, "right")].into_iter().flatten().collect();
    if let Some(random) = &road.random {
        parts.push(format!(
            "an ISO 8608 class {} random profile under both tracks ({} m, seed {}, {} harmonics)",
            random.class, random.length_m, random.seed, random.harmonics
        ));
    }
    match parts.len() {
        0 => "a flat road".into(),
        _ => parts.join(" and "),
    }
}

/// The report's first paragraphs: the search, the scenario as configured (road, speed, time
/// grid and integrator of each law), and what the road is.
fn setup(config: &RunConfig) -> String {
    let o = &config.optimizer;
    let mut r = String::new();
    let _ = writeln!(
        r,
        "NSGA-II, population {}, {} generations ({} evaluations per suspension), seed {}; road `{}` at {} m/s for {} s; {}. \
         The full configuration is in `config.toml`.\n",
        o.pop_size,
        o.generations,
        o.pop_size * o.generations,
        o.seed,
        config.road.name,
        config.road.speed_mps,
        config.simulation.t_end_s,
        time_grids(config)
    );
    let _ = writeln!(r, "{}\n", road_paragraph(&config.road.name, config.road_profile().ok().as_ref()));
    r
}

/// Each law's step and integrator, laws with the same ones named together: "passive and active
/// at dt = 0.002 s with RK4, semi-active at dt = 0.001 s with RK4".
fn time_grids(config: &RunConfig) -> String {
    let mut groups: Vec<(Vec<&str>, f64, Integrator)> = Vec::new();
    for kind in config.problem.suspension.kinds() {
        let sim = config.simulation.settings(kind);
        match groups.iter_mut().find(|(_, dt, i)| *dt == sim.dt_s && *i == sim.integrator) {
            Some((names, ..)) => names.push(kind.name()),
            None => groups.push((vec![kind.name()], sim.dt_s, sim.integrator)),
        }
    }
    let clauses: Vec<String> = groups
        .iter()
        .map(|(names, dt, integrator)| {
            let integrator = match integrator {
                Integrator::Rk4 => "RK4",
                Integrator::Exact => "the exact integrator (the road quadratic over each step)",
            };
            format!("{} at dt = {dt} s with {integrator}", names.join(" and "))
        })
        .collect();
    clauses.join(", ")
}

pub(super) fn suspension_report(config: &RunConfig, chosen: &[Chosen]) -> String {
    let mut r = String::new();
    let _ = writeln!(r, "# Suspension study\n");
    r.push_str(&setup(config));
    let _ = writeln!(r, "## Chosen designs compared with the paper\n");
    let _ = writeln!(
        r,
        "The chosen design of each front is its **{}** (knee: the member farthest from the straight line through the \
         front's two extreme designs, with both objectives scaled to [0, 1] over the front).\n",
        match config.output.pick {
            Pick::Knee => "knee",
            Pick::MinSeat => "lowest peak seat acceleration",
            Pick::MinRoll => "lowest peak roll",
        }
    );
    let _ = writeln!(
        r,
        "| suspension | peak seat acc. (m/s²) | paper | peak roll (rad) | paper | seat reduction vs passive | paper | roll reduction vs passive | paper |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|---|");
    let passive = chosen.iter().find(|c| c.kind == SuspensionKind::Passive);
    for c in chosen {
        let i = SuspensionKind::ALL.iter().position(|k| *k == c.kind).expect("a kind");
        let reduction = |k: usize| match passive {
            Some(p) if c.kind != SuspensionKind::Passive => {
                format!("{:.0} %", 100.0 * (1.0 - c.objectives[k] / p.objectives[k]))
            }
            _ => "-".into(),
        };
        let _ = writeln!(
            r,
            "| {} | {:.3} | {} | {:.4} | {} | {} | {} | {} | {} |",
            c.kind,
            c.objectives[0],
            PAPER_SEAT[i],
            c.objectives[1],
            PAPER_ROLL[i],
            reduction(0),
            PAPER_SEAT_REDUCTION[i],
            reduction(1),
            PAPER_ROLL_REDUCTION[i]
        );
    }
    let _ = writeln!(r, "\n## The chosen designs\n");
    let mut header = "| variable |".to_string();
    let mut rule = "|---|".to_string();
    for c in chosen {
        let _ = write!(header, " {} |", c.kind);
        rule.push_str("---|");
    }
    let _ = writeln!(r, "{header}\n{rule}");
    for (v, (name, _)) in chosen[0].variables.iter().enumerate() {
        let mut row = format!("| {name} |");
        for c in chosen {
            let value = c.variables.iter().find(|(n, _)| n == name).map(|(_, x)| *x);
            let _ = write!(row, " {} |", value.map_or("-".into(), |x| format!("{x:.4}")));
        }
        let _ = v;
        let _ = writeln!(r, "{row}");
    }
    let names: Vec<&str> = config.objectives.constraints.iter().map(|c| c.name.as_str()).collect();
    for (k, name) in names.iter().enumerate() {
        let mut row = format!("| constraint {name} (<= 0) |");
        for c in chosen {
            let _ = write!(row, " {:.4} |", c.constraints.get(k).copied().unwrap_or(f64::NAN));
        }
        let _ = writeln!(r, "{row}");
    }
    let mut sizes = "| designs on the front |".to_string();
    for c in chosen {
        let _ = write!(sizes, " {} |", c.front_objectives.len());
    }
    let _ = writeln!(r, "{sizes}");
    let _ = write!(r, "{}", fronts_on_one_scale(chosen));
    let _ = writeln!(r, "\n## Figures\n");
    let _ = writeln!(
        r,
        "- Pareto fronts, overlaid: ![fronts](fronts.svg) (`fronts.png`); one per kind: `front-<kind>.svg`."
    );
    let _ = writeln!(r, "- Time responses of the chosen designs: ![responses](responses.svg) (`responses.png`).");
    let _ = writeln!(
        r,
        "- Hypervolume against evaluations, one panel per kind (each on its own scale): ![hypervolume](hypervolume.svg)."
    );
    let _ = writeln!(
        r,
        "\nPer kind, `front.csv`/`front.json` hold the front, `history.csv` the history, `chosen.json` and `response.csv` the chosen design and its time response."
    );
    r
}

/// The final fronts' hypervolumes with one normalisation for every kind (ideal and nadir over
/// all their members, reference 1.1), so that kinds can be compared, unlike the history's.
fn fronts_on_one_scale(chosen: &[Chosen]) -> String {
    let fronts: Vec<&Vec<Vec<f64>>> = chosen.iter().map(|c| &c.front_objectives).collect();
    let n = chosen[0].objective_names.len();
    let all = || fronts.iter().flat_map(|f| f.iter()).filter(|o| o.len() == n);
    let ideal: Vec<f64> = (0..n).map(|k| all().map(|o| o[k]).fold(f64::INFINITY, f64::min)).collect();
    let nadir: Vec<f64> = (0..n).map(|k| all().map(|o| o[k]).fold(f64::NEG_INFINITY, f64::max)).collect();
    if ideal.iter().zip(&nadir).any(|(lo, hi)| !(lo.is_finite() && hi.is_finite() && hi > lo)) {
        return String::new();
    }
    let reference = vec![NORMALISED_REFERENCE; n];
    let mut r = String::new();
    let _ = writeln!(r, "\n## The fronts on one scale\n");
    let _ = writeln!(
        r,
        "Hypervolume of each final front with every objective scaled to [0, 1] over all the kinds' fronts together \
         (reference point {NORMALISED_REFERENCE} in every objective): larger is better, and kinds compare directly.\n"
    );
    let _ = writeln!(r, "| suspension | hypervolume |\n|---|---|");
    for c in chosen {
        let hv = hypervolume(&normalise(&c.front_objectives, &ideal, &nadir), &reference);
        let _ = writeln!(r, "| {} | {hv:.4} |", c.kind);
    }
    r
}

/// The report's comparison of each kind's paper optimum with its robust optimum on roads
/// neither was tuned on.
pub(super) fn robust_section(config: &RunConfig, chosen: &[Chosen], robust: &[Chosen]) -> Result<String> {
    let mut r = String::new();
    let names: Vec<String> = config.objectives.objectives.iter().map(|m| m.name().to_string()).collect();
    let _ = writeln!(r, "\n## Robust designs on roads neither was tuned on\n");
    let aggregate = match config.robust.aggregate {
        Some(common::problems::Aggregate::Mean) => "mean",
        _ => "worst case",
    };
    let _ = writeln!(
        r,
        "Each kind was also optimised over its road plus {} ({aggregate} of each objective over the roads; constraints on every road). Both chosen designs are scored here on {}.\n",
        config.robust.roads.join(", "),
        config.robust.held_out.join(", ")
    );
    let header: String = names.iter().map(|n| format!(" paper's design: {n} | robust design: {n} |")).collect();
    let _ = writeln!(r, "| suspension | road |{header}");
    let _ = writeln!(r, "|---|---|{}", "---|---|".repeat(names.len()));
    for paper in chosen {
        let Some(rob) = robust.iter().find(|c| c.kind == paper.kind) else { continue };
        let mut worst = [vec![f64::NEG_INFINITY; names.len()], vec![f64::NEG_INFINITY; names.len()]];
        for road in &config.robust.held_out {
            let mut cfg = config.clone();
            cfg.road.name = road.clone();
            let problem = problem_spec(&cfg, Some(paper.kind), false)?.build()?;
            let scores = problem.evaluate_batch(&[paper.x.clone(), rob.x.clone()]);
            let mut row = format!("| {} | {road} |", paper.kind);
            let values: Vec<Vec<f64>> = scores
                .iter()
                .map(|s| s.as_ref().map(|s| s.objectives.clone()).unwrap_or(vec![f64::NAN; names.len()]))
                .collect();
            for k in 0..names.len() {
                let _ = write!(row, " {:.4} | {:.4} |", values[0][k], values[1][k]);
                for d in 0..2 {
                    worst[d][k] = worst[d][k].max(values[d][k]);
                }
            }
            let _ = writeln!(r, "{row}");
        }
        let mut row = format!("| {} | **worst of these** |", paper.kind);
        for (paper_worst, robust_worst) in worst[0].iter().zip(&worst[1]) {
            let _ = write!(row, " **{paper_worst:.4}** | **{robust_worst:.4}** |");
        }
        let _ = writeln!(r, "{row}");
    }
    let _ = writeln!(r, "\nThe robust runs' files are in `<kind>-robust/`.");
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_names_the_road_and_integrator_configured() {
        let mut config = RunConfig::default();
        let text = setup(&config);
        assert!(
            text.contains(
                "road `R1` at 20 m/s for 5 s; passive and active at dt = 0.002 s with RK4, semi-active at dt = 0.001 s \
                 with RK4."
            ),
            "{text}"
        );
        assert!(
            text.contains("documented reconstruction (R1: a 0.1 m x 5 m (1 - cos) bump under the left wheels at 10 m")
        );

        config.road.name = "R4".into();
        config.problem.suspension = crate::config::SuspensionChoice::One(SuspensionKind::Active);
        config.simulation.integrator = Integrator::Exact;
        config.simulation.dt_s = Some(5e-4);
        let text = setup(&config);
        assert!(
            text.contains(
                "road `R4` at 20 m/s for 5 s; active at dt = 0.0005 s with the exact integrator (the road quadratic over \
                 each step)."
            ),
            "{text}"
        );
        assert!(text.contains("road `R4`: a 0.1 m x 5 m (1 - cos) bump under the left wheels at 10 m;"), "{text}");
        assert!(!text.contains("R1:") && !text.contains("right wheels"), "no word of R1's bumps: {text}");

        config.road.name = "iso8608:D".into();
        let text = setup(&config);
        assert!(
            text.contains("an ISO 8608 class D random profile under both tracks (1000 m, seed 1, 400 harmonics)"),
            "{text}"
        );
        assert!(text.contains("Our road is not the paper's"));
    }

    #[test]
    fn many_bumps_are_summarised() {
        let bumps: Vec<Bump> = (0..6).map(|i| Bump::new(0.02 + 0.01 * i as f64, 1.0, 10.0 * i as f64)).collect();
        let road = RoadProfile { left: bumps.clone(), right: bumps[..2].to_vec(), random: None };
        let text = describe_road(&road);
        assert!(
            text.starts_with("6 (1 - cos) bumps of 0.02 m to 0.07 m under the left wheels from 0 m to 50 m"),
            "{text}"
        );
        assert!(text.ends_with("and 2 (1 - cos) bumps under the right wheels at 0 m, 10 m"), "{text}");
        assert_eq!(describe_road(&RoadProfile::default()), "a flat road");
    }
}
