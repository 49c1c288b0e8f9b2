//! Named quantities of one simulated design: what can be an objective, a constraint or a report.
//!
//! The set is open: a metric is a name with a unit and a way to read it off a [`Response`];
//! objectives and constraints are chosen by name, so adding a metric needs no change elsewhere.

use serde::{Deserialize, Serialize};

use crate::simulate::{Response, channel, sums};

/// How a metric is read off the channel peaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    Peak(usize),
    LargestPeak(&'static [usize]),
    /// Root mean square from a sum of squares.
    Rms(usize),
    /// Largest r.m.s. of several sums of squares.
    LargestRms(&'static [usize]),
    /// Vibration dose value (sum of a^4 dt)^(1/4).
    Vdv(usize),
}

/// A named metric of a simulated design.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Metric(usize);

const TABLE: &[(&str, &str, Source)] = &[
    ("max_seat_acc", "m/s^2", Source::Peak(channel::SEAT_ACC)),
    ("max_roll", "rad", Source::Peak(channel::ROLL)),
    ("max_body_acc", "m/s^2", Source::Peak(channel::BODY_ACC)),
    ("max_pitch_acc", "rad/s^2", Source::Peak(channel::PITCH_ACC)),
    ("max_pitch", "rad", Source::Peak(channel::PITCH)),
    ("max_suspension_deflection", "m", Source::LargestPeak(&channel::SUSPENSION)),
    ("max_tyre_deflection", "m", Source::LargestPeak(&channel::TYRE)),
    ("max_susp_defl_11", "m", Source::Peak(channel::SUSPENSION[0])),
    ("max_susp_defl_12", "m", Source::Peak(channel::SUSPENSION[1])),
    ("max_susp_defl_21", "m", Source::Peak(channel::SUSPENSION[2])),
    ("max_susp_defl_22", "m", Source::Peak(channel::SUSPENSION[3])),
    ("max_tyre_defl_11", "m", Source::Peak(channel::TYRE[0])),
    ("max_tyre_defl_12", "m", Source::Peak(channel::TYRE[1])),
    ("max_tyre_defl_21", "m", Source::Peak(channel::TYRE[2])),
    ("max_tyre_defl_22", "m", Source::Peak(channel::TYRE[3])),
    ("max_actuator_power", "W", Source::Peak(channel::ACTUATOR_POWER)),
    ("rms_seat_acc", "m/s^2", Source::Rms(sums::SEAT_ACC_SQ)),
    ("weighted_rms_seat_acc", "m/s^2", Source::Rms(sums::WEIGHTED_SQ)),
    ("vdv_seat", "m/s^1.75", Source::Vdv(sums::WEIGHTED_4)),
    ("rms_tyre_deflection", "m", Source::LargestRms(&sums::TYRE_SQ)),
];

impl Metric {
    pub const MAX_SEAT_ACC: Metric = Metric(0);
    pub const MAX_ROLL: Metric = Metric(1);
    pub const MAX_SUSPENSION_DEFLECTION: Metric = Metric(5);
    pub const MAX_TYRE_DEFLECTION: Metric = Metric(6);

    pub fn all() -> impl Iterator<Item = Metric> {
        (0..TABLE.len()).map(Metric)
    }

    pub fn name(self) -> &'static str {
        TABLE[self.0].0
    }

    pub fn unit(self) -> &'static str {
        TABLE[self.0].1
    }

    pub fn from_name(name: &str) -> Result<Metric, UnknownMetric> {
        Self::all().find(|m| m.name() == name).ok_or_else(|| UnknownMetric(name.to_string()))
    }

    /// Whether the metric needs the comfort sums (`PreparedScenario::comfort`).
    pub fn needs_comfort(self) -> bool {
        matches!(TABLE[self.0].2, Source::Rms(_) | Source::LargestRms(_) | Source::Vdv(_))
    }

    pub fn value(self, response: &Response) -> f64 {
        let largest = |values: &mut dyn Iterator<Item = f64>| max_or_nan(values);
        let sum = |i: usize| response.sums.map_or(f64::NAN, |s| s[i]);
        let rms = |i: usize| (sum(i) / response.samples as f64).sqrt();
        match TABLE[self.0].2 {
            Source::Peak(c) => response.peaks[c],
            Source::LargestPeak(cs) => largest(&mut cs.iter().map(|&c| response.peaks[c])),
            Source::Rms(i) => rms(i),
            Source::LargestRms(is) => largest(&mut is.iter().map(|&i| rms(i))),
            Source::Vdv(i) => libm::pow(sum(i) * response.dt_s, 0.25),
        }
    }
}

impl Serialize for Metric {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Metric {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Metric::from_name(&name).map_err(serde::de::Error::custom)
    }
}

/// An inequality `metric - limit <= 0` under a name of its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    pub name: String,
    pub metric: Metric,
    pub limit: f64,
}

impl ConstraintSpec {
    /// The paper's two constraints: tyre deflection <= 0.05 m, suspension travel <= 0.127 m.
    pub fn paper() -> Vec<ConstraintSpec> {
        vec![
            ConstraintSpec { name: "tyre_deflection".into(), metric: Metric::MAX_TYRE_DEFLECTION, limit: 0.05 },
            ConstraintSpec {
                name: "suspension_travel".into(),
                metric: Metric::MAX_SUSPENSION_DEFLECTION,
                limit: 0.127,
            },
        ]
    }

    /// The constraint value: <= 0 is feasible.
    pub fn value(&self, response: &Response) -> f64 {
        self.metric.value(response) - self.limit
    }
}

/// A metric name that is not one of [`Metric::all`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown metric `{0}`; known metrics: {known}", known = Metric::all().map(Metric::name).collect::<Vec<_>>().join(", "))]
pub struct UnknownMetric(pub String);

/// The largest value, or NaN if any is NaN: a failed simulation must never look feasible (nor
/// the best of several roads).
pub fn max_or_nan(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(f64::NEG_INFINITY, |a, b| if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) })
}
