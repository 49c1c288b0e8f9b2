//! Which design of a front is the chosen one (`--pick`).

use serde::{Deserialize, Serialize};

/// How the chosen design of a front is picked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Pick {
    /// The front member farthest from the line through its two extremes (normalised objectives).
    #[default]
    Knee,
    /// The smallest peak seat acceleration (first objective).
    MinSeat,
    /// The smallest peak roll (second objective).
    MinRoll,
}

/// Index of the chosen design among objective vectors (first two objectives).
///
/// The knee is the member farthest from the straight line through the front's two extreme
/// designs, with both objectives scaled to [0, 1] over the front; ties go to the earlier member.
pub fn pick(objectives: &[Vec<f64>], how: Pick) -> Option<usize> {
    if objectives.is_empty() {
        return None;
    }
    let by = |k: usize| (0..objectives.len()).min_by(|&a, &b| objectives[a][k].total_cmp(&objectives[b][k]));
    match how {
        Pick::MinSeat => by(0),
        Pick::MinRoll => by(1),
        Pick::Knee => {
            let (a, b) = (by(0)?, by(1)?);
            let span = |k: usize| {
                let lo = objectives.iter().map(|o| o[k]).fold(f64::INFINITY, f64::min);
                let hi = objectives.iter().map(|o| o[k]).fold(f64::NEG_INFINITY, f64::max);
                (lo, if hi > lo { hi - lo } else { 1.0 })
            };
            let ((l0, s0), (l1, s1)) = (span(0), span(1));
            let norm = |o: &Vec<f64>| ((o[0] - l0) / s0, (o[1] - l1) / s1);
            let (pa, pb) = (norm(&objectives[a]), norm(&objectives[b]));
            let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
            let length = (dx * dx + dy * dy).sqrt();
            if length == 0.0 {
                return Some(a);
            }
            // Distance from the line through the two extremes, in normalised objectives.
            (0..objectives.len()).max_by(|&i, &k| {
                let d = |i: usize| {
                    let p = norm(&objectives[i]);
                    ((p.0 - pa.0) * dy - (p.1 - pa.1) * dx).abs() / length
                };
                d(i).total_cmp(&d(k)).then(k.cmp(&i))
            })
        }
    }
}
