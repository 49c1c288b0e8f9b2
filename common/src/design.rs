//! The design space of the paper's Table 2 (plus skyhook gains) and the physical design it decodes to.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::vehicle::N_CORNERS;

/// Which suspension law acts in parallel with the passive spring and damper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum SuspensionKind {
    /// Spring and damper only.
    Passive,
    /// Skyhook: F_a = g * (absolute body-corner velocity), power injected as needed.
    Active,
    /// Redfield's clipped skyhook: the skyhook force only where it dissipates power.
    SemiActive,
}

impl SuspensionKind {
    pub const ALL: [SuspensionKind; 3] = [Self::Passive, Self::Active, Self::SemiActive];

    pub fn name(self) -> &'static str {
        match self {
            Self::Passive => "passive",
            Self::Active => "active",
            Self::SemiActive => "semi-active",
        }
    }

    /// Whether the design has skyhook gains.
    pub fn has_gains(self) -> bool {
        self != Self::Passive
    }
}

impl fmt::Display for SuspensionKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SuspensionKind {
    type Err = UnknownSuspension;
    fn from_str(s: &str) -> Result<Self, UnknownSuspension> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownSuspension(s.to_string()))
    }
}

/// A suspension law that does not exist.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown suspension `{0}` (expected passive, active or semi-active)")]
pub struct UnknownSuspension(pub String);

/// Whether the left and right corners of an axle share their spring, damper and gain.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CornerLayout {
    /// One value per axle (the paper's Table 2).
    #[default]
    Symmetric,
    /// One value per corner 11, 12, 21, 22.
    PerCorner,
}

/// The `[design_space]` table of a configuration file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DesignSpaceConfig {
    pub layout: CornerLayout,
    /// Bounds overriding the defaults, by variable name: `g_front = [0, 8000]`. In the per-corner
    /// layout an axle name (`k_front`) sets the bounds of both of its corners.
    pub bounds: BTreeMap<String, [f64; 2]>,
}

/// One design variable with its bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DesignVariable {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
}

/// What a design variable sets in the physical design.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Spring(usize),
    Damper(usize),
    Gain(usize),
    SeatSpring,
    SeatDamper,
    SeatX,
    SeatY,
}

/// The physical values of one design, resolved per corner.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuspensionDesign {
    /// Suspension spring stiffness per corner K_sij, N/m.
    pub k: [f64; N_CORNERS],
    /// Suspension damping per corner C_sij, N s/m.
    pub c: [f64; N_CORNERS],
    /// Skyhook gain per corner g_ij, N s/m (zero for passive).
    pub g: [f64; N_CORNERS],
    /// Seat stiffness K_ss, N/m.
    pub k_seat: f64,
    /// Seat damping C_ss, N s/m.
    pub c_seat: f64,
    /// Longitudinal seat position r_x, m (positive towards the front).
    pub r_x: f64,
    /// Lateral seat position r_y, m (positive towards the left).
    pub r_y: f64,
}

impl SuspensionDesign {
    /// The mid-range design of model.md, section 3 (used by tests and examples).
    pub fn mid_range() -> Self {
        Self {
            k: [21_500.0, 21_500.0, 25_000.0, 25_000.0],
            c: [1_250.0; 4],
            g: [0.0; 4],
            k_seat: 100_000.0,
            c_seat: 2_250.0,
            r_x: 0.35,
            r_y: 0.45,
        }
    }

    /// The same design with the given skyhook gains front and rear.
    pub fn with_gains(mut self, front: f64, rear: f64) -> Self {
        self.g = [front, front, rear, rear];
        self
    }
}

/// Errors in building a design space or reading a design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    #[error("unknown design variable `{name}`; the {kind} design has: {valid}")]
    UnknownVariable { name: String, kind: SuspensionKind, valid: String },
    #[error("missing design variable(s): {0}")]
    Missing(String),
    #[error("design variable `{0}` is given twice")]
    Duplicate(String),
    #[error("design variable `{name}`: `{text}` is not a number")]
    NotANumber { name: String, text: String },
    #[error("design variable `{name}` is {value}: values must be finite")]
    NotFinite { name: String, value: f64 },
    #[error("design variable `{name}` = {value} is below its lower bound {lower}")]
    BelowLower { name: String, value: f64, lower: f64 },
    #[error("design variable `{name}` = {value} is above its upper bound {upper}")]
    AboveUpper { name: String, value: f64, upper: f64 },
    #[error("bounds of `{name}`: lower {lower} must be finite and below upper {upper}")]
    BadBounds { name: String, lower: f64, upper: f64 },
    #[error("`{0}` is not of the form name=value")]
    Syntax(String),
    #[error("expected {expected} design values, got {got}")]
    WrongLength { expected: usize, got: usize },
}

/// The searchable variables of one suspension kind and layout, and how they map onto a design.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignSpace {
    kind: SuspensionKind,
    layout: CornerLayout,
    variables: Vec<DesignVariable>,
    targets: Vec<Vec<Target>>,
}

/// Table 2 bounds (and the skyhook gain bounds, which the paper does not give).
fn default_bounds(axle_name: &str) -> [f64; 2] {
    match axle_name {
        "k_front" => [13_000.0, 30_000.0],
        "c_front" => [500.0, 2_000.0],
        "k_rear" => [20_000.0, 30_000.0],
        "c_rear" => [500.0, 2_000.0],
        "k_seat" => [50_000.0, 150_000.0],
        "c_seat" => [500.0, 4_000.0],
        "r_x" => [0.0, 0.7],
        "r_y" => [0.2, 0.7],
        "g_front" | "g_rear" => [0.0, 5_000.0],
        other => unreachable!("no default bounds for {other}"),
    }
}

impl DesignSpace {
    /// The paper's design space for `kind`, left/right symmetric, with default bounds.
    pub fn paper(kind: SuspensionKind) -> Self {
        Self::new(kind, &DesignSpaceConfig::default()).expect("default bounds are valid")
    }

    pub fn new(kind: SuspensionKind, config: &DesignSpaceConfig) -> Result<Self, DesignError> {
        // (variable name, axle name for default bounds, what it sets)
        let mut spec: Vec<(String, &str, Vec<Target>)> = Vec::new();
        let axles: [(&str, [usize; 2]); 2] = [("front", [0, 1]), ("rear", [2, 3])];
        let per_axle = |prefix: &str, make: fn(usize) -> Target, spec: &mut Vec<(String, &str, Vec<Target>)>| {
            for (axle, corners) in axles {
                let axle_name: &'static str = match (prefix, axle) {
                    ("k", "front") => "k_front",
                    ("k", _) => "k_rear",
                    ("c", "front") => "c_front",
                    ("c", _) => "c_rear",
                    ("g", "front") => "g_front",
                    _ => "g_rear",
                };
                match config.layout {
                    CornerLayout::Symmetric => {
                        spec.push((axle_name.to_string(), axle_name, corners.iter().map(|&i| make(i)).collect()))
                    }
                    CornerLayout::PerCorner => {
                        for i in corners {
                            spec.push((format!("{prefix}_{}", crate::vehicle::CORNERS[i]), axle_name, vec![make(i)]));
                        }
                    }
                }
            }
        };
        per_axle("k", Target::Spring, &mut spec);
        per_axle("c", Target::Damper, &mut spec);
        // Symmetric order follows the issue: k_front c_front k_rear c_rear.
        if config.layout == CornerLayout::Symmetric {
            spec.swap(1, 2);
        }
        spec.push(("k_seat".into(), "k_seat", vec![Target::SeatSpring]));
        spec.push(("c_seat".into(), "c_seat", vec![Target::SeatDamper]));
        spec.push(("r_x".into(), "r_x", vec![Target::SeatX]));
        spec.push(("r_y".into(), "r_y", vec![Target::SeatY]));
        if kind.has_gains() {
            per_axle("g", Target::Gain, &mut spec);
        }

        let names: Vec<&str> = spec.iter().map(|(n, _, _)| n.as_str()).collect();
        for name in config.bounds.keys() {
            let is_axle_alias =
                config.layout == CornerLayout::PerCorner && spec.iter().any(|(_, axle, _)| axle == name);
            if !names.contains(&name.as_str()) && !is_axle_alias {
                return Err(DesignError::UnknownVariable { name: name.clone(), kind, valid: names.join(" ") });
            }
        }
        let mut variables = Vec::with_capacity(spec.len());
        let mut targets = Vec::with_capacity(spec.len());
        for (name, axle, target) in spec {
            let [lower, upper] = config
                .bounds
                .get(&name)
                .or_else(|| config.bounds.get(axle))
                .copied()
                .unwrap_or_else(|| default_bounds(axle));
            if !(lower.is_finite() && upper.is_finite() && lower < upper) {
                return Err(DesignError::BadBounds { name, lower, upper });
            }
            variables.push(DesignVariable { name, lower, upper });
            targets.push(target);
        }
        Ok(Self { kind, layout: config.layout, variables, targets })
    }

    pub fn kind(&self) -> SuspensionKind {
        self.kind
    }

    pub fn layout(&self) -> CornerLayout {
        self.layout
    }

    pub fn variables(&self) -> &[DesignVariable] {
        &self.variables
    }

    pub fn n_vars(&self) -> usize {
        self.variables.len()
    }

    pub fn names(&self) -> Vec<&str> {
        self.variables.iter().map(|v| v.name.as_str()).collect()
    }

    /// Checks one value against its variable's bounds.
    fn check(&self, index: usize, value: f64) -> Result<(), DesignError> {
        let var = &self.variables[index];
        let name = var.name.clone();
        if !value.is_finite() {
            return Err(DesignError::NotFinite { name, value });
        }
        if value < var.lower {
            return Err(DesignError::BelowLower { name, value, lower: var.lower });
        }
        if value > var.upper {
            return Err(DesignError::AboveUpper { name, value, upper: var.upper });
        }
        Ok(())
    }

    /// Checks a whole design vector: its length, and every value finite and within bounds.
    pub fn validate(&self, x: &[f64]) -> Result<(), DesignError> {
        if x.len() != self.n_vars() {
            return Err(DesignError::WrongLength { expected: self.n_vars(), got: x.len() });
        }
        x.iter().enumerate().try_for_each(|(i, &v)| self.check(i, v))
    }

    /// Decodes a design vector (in the order of [`Self::variables`]) into physical values.
    /// The vector is not bounds-checked here: call [`Self::validate`] on untrusted input.
    pub fn decode(&self, x: &[f64]) -> SuspensionDesign {
        assert_eq!(x.len(), self.n_vars(), "design vector length");
        let mut d =
            SuspensionDesign { k: [0.0; 4], c: [0.0; 4], g: [0.0; 4], k_seat: 0.0, c_seat: 0.0, r_x: 0.0, r_y: 0.0 };
        for (value, targets) in x.iter().zip(&self.targets) {
            for target in targets {
                match *target {
                    Target::Spring(i) => d.k[i] = *value,
                    Target::Damper(i) => d.c[i] = *value,
                    Target::Gain(i) => d.g[i] = *value,
                    Target::SeatSpring => d.k_seat = *value,
                    Target::SeatDamper => d.c_seat = *value,
                    Target::SeatX => d.r_x = *value,
                    Target::SeatY => d.r_y = *value,
                }
            }
        }
        d
    }

    /// Parses `k_front=21500,c_front=1250,...`: every variable exactly once, finite, within bounds.
    pub fn parse_assignments(&self, text: &str) -> Result<Vec<f64>, DesignError> {
        let mut values: Vec<Option<f64>> = vec![None; self.n_vars()];
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (name, value_text) = item.split_once('=').ok_or_else(|| DesignError::Syntax(item.to_string()))?;
            let (name, value_text) = (name.trim(), value_text.trim());
            let index = self.variables.iter().position(|v| v.name == name).ok_or_else(|| {
                DesignError::UnknownVariable { name: name.to_string(), kind: self.kind, valid: self.names().join(" ") }
            })?;
            let value: f64 = value_text
                .parse()
                .map_err(|_| DesignError::NotANumber { name: name.to_string(), text: value_text.to_string() })?;
            self.check(index, value)?;
            if values[index].replace(value).is_some() {
                return Err(DesignError::Duplicate(name.to_string()));
            }
        }
        let missing: Vec<&str> =
            values.iter().zip(&self.variables).filter(|(v, _)| v.is_none()).map(|(_, var)| var.name.as_str()).collect();
        if !missing.is_empty() {
            return Err(DesignError::Missing(missing.join(", ")));
        }
        Ok(values.into_iter().map(|v| v.expect("checked above")).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_names_follow_table_2() {
        let space = DesignSpace::paper(SuspensionKind::Active);
        assert_eq!(
            space.names(),
            ["k_front", "c_front", "k_rear", "c_rear", "k_seat", "c_seat", "r_x", "r_y", "g_front", "g_rear"]
        );
        assert_eq!(DesignSpace::paper(SuspensionKind::Passive).n_vars(), 8);
    }

    #[test]
    fn per_corner_has_one_value_per_corner() {
        let config = DesignSpaceConfig { layout: CornerLayout::PerCorner, ..Default::default() };
        let space = DesignSpace::new(SuspensionKind::SemiActive, &config).unwrap();
        assert_eq!(space.n_vars(), 16);
        let x: Vec<f64> = space.variables().iter().map(|v| 0.5 * (v.lower + v.upper)).collect();
        let mut y = x.clone();
        let k12 = space.names().iter().position(|n| *n == "k_12").unwrap();
        y[k12] = 14_000.0;
        let d = space.decode(&y);
        assert_eq!(d.k[1], 14_000.0);
        assert_eq!(d.k[0], x[space.names().iter().position(|n| *n == "k_11").unwrap()]);
    }

    #[test]
    fn parse_reports_each_kind_of_bad_input() {
        let space = DesignSpace::paper(SuspensionKind::Passive);
        let good = "k_front=21500,c_front=1250,k_rear=25000,c_rear=1250,k_seat=100000,c_seat=2250,r_x=0.35,r_y=0.45";
        let x = space.parse_assignments(good).unwrap();
        assert_eq!(space.decode(&x), SuspensionDesign::mid_range());
        let err = |t: &str| space.parse_assignments(t).unwrap_err().to_string();
        assert!(err(&format!("{good},zeta=1")).contains("unknown design variable `zeta`"));
        assert!(err("k_front=21500").contains("missing design variable(s): c_front"));
        assert!(err(&good.replace("r_x=0.35", "r_x=NaN")).contains("must be finite"));
        assert!(err(&good.replace("r_x=0.35", "r_x=inf")).contains("must be finite"));
        assert!(err(&good.replace("r_y=0.45", "r_y=0.1")).contains("below its lower bound 0.2"));
        assert!(err(&good.replace("k_seat=100000", "k_seat=2e5")).contains("above its upper bound 150000"));
        assert!(err(&good.replace("c_rear=1250", "c_rear=soft")).contains("not a number"));
        assert!(err(&format!("{good},r_x=0.3")).contains("given twice"));
    }

    #[test]
    fn configured_bounds_are_checked() {
        let mut config = DesignSpaceConfig::default();
        config.bounds.insert("g_front".into(), [0.0, 8000.0]);
        let space = DesignSpace::new(SuspensionKind::Active, &config).unwrap();
        assert_eq!(space.variables()[8].upper, 8000.0);
        config.bounds.insert("g_rear".into(), [10.0, 5.0]);
        assert!(matches!(DesignSpace::new(SuspensionKind::Active, &config), Err(DesignError::BadBounds { .. })));
        let mut config = DesignSpaceConfig::default();
        config.bounds.insert("g_front".into(), [0.0, 1.0]);
        let err = DesignSpace::new(SuspensionKind::Passive, &config).unwrap_err();
        assert!(err.to_string().contains("unknown design variable `g_front`"), "{err}");
    }
}
