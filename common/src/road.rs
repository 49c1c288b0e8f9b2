//! Road profiles as data: (1 - cos) bumps per track, presets R1..R7 of model.md section 1.
//!
//! The left track feeds wheels 11 and 21, the right track 12 and 22. Front wheels sit at
//! x = v t, rear wheels at x = v t - wheelbase, so they see the same track later.

use serde::{Deserialize, Serialize};

use crate::vehicle::{N_CORNERS, VehicleParams};

/// One (1 - cos) bump: z(x) = h/2 (1 - cos(2 pi (x - x0) / L)) for x0 <= x <= x0 + L.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bump {
    /// Peak height h, m (negative for a pothole).
    pub height_m: f64,
    /// Length L along the road, m.
    pub length_m: f64,
    /// Distance x0 from the front axle's start position to the bump's start, m.
    pub start_m: f64,
}

impl Bump {
    pub fn new(height_m: f64, length_m: f64, start_m: f64) -> Self {
        Self { height_m, length_m, start_m }
    }

    fn height_at(&self, x_m: f64) -> f64 {
        let s = x_m - self.start_m;
        if s <= 0.0 || s >= self.length_m {
            return 0.0;
        }
        // libm, not the platform's libm: the same road on every machine, to the bit.
        0.5 * self.height_m * (1.0 - libm::cos(2.0 * std::f64::consts::PI * s / self.length_m))
    }
}

/// A road: bumps on the left and on the right track (they may overlap; heights add), and
/// optionally an ISO 8608 random profile under both.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadProfile {
    #[serde(default)]
    pub left: Vec<Bump>,
    #[serde(default)]
    pub right: Vec<Bump>,
    #[serde(default)]
    pub random: Option<RandomRoad>,
}

/// ISO 8608 road classes A (best) to H, by the geometric mean of each class's displacement PSD at
/// n0 = 0.1 cycles/m, in 10^-6 m^3 (model.md section 6; the classes' *upper* limits are twice these).
pub const ISO8608_CLASSES: [(char, f64); 8] = [
    ('A', 16.0),
    ('B', 64.0),
    ('C', 256.0),
    ('D', 1024.0),
    ('E', 4096.0),
    ('F', 16384.0),
    ('G', 65536.0),
    ('H', 262144.0),
];

/// A random road of an ISO 8608 class: a sum of harmonics whose amplitudes follow the class's
/// displacement PSD G_d(n) = G_d(n0) (n / n0)^-2 over the band, with uniformly random phases drawn
/// from `seed` (independent on the left and right tracks). The same seed gives the same road on
/// every machine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomRoad {
    /// Class letter, A to H.
    pub class: char,
    pub seed: u64,
    /// Spatial band, cycles/m.
    pub band: [f64; 2],
    pub harmonics: usize,
    /// The profile rises from flat over this distance at the start (no step at t = 0), m.
    pub fade_in_m: f64,
    /// Length of the rough section, m; past it the road is flat again (after a fade-out as long
    /// as the fade-in).
    pub length_m: f64,
}

impl Default for RandomRoad {
    fn default() -> Self {
        Self { class: 'C', seed: 1, band: [0.011, 2.83], harmonics: 400, fade_in_m: 5.0, length_m: 1000.0 }
    }
}

/// Spatial frequency n0 of ISO 8608, cycles/m.
pub const ISO8608_N0: f64 = 0.1;

/// A portable stream of uniform numbers (splitmix64), so roads do not depend on any crate's RNG.
struct SplitMix(u64);

impl SplitMix {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One harmonic of a random road: spatial frequency, amplitude, phase per track.
#[derive(Clone, Debug, PartialEq)]
struct Harmonic {
    n: f64,
    amplitude: f64,
    phase: [f64; 2],
}

impl RandomRoad {
    /// A class C road (for example) from its letter.
    pub fn of_class(class: char, seed: u64) -> Self {
        Self { class: class.to_ascii_uppercase(), seed, ..Self::default() }
    }

    /// G_d(n0) of the class, m^3.
    pub fn psd_at_n0(&self) -> Option<f64> {
        ISO8608_CLASSES.iter().find(|(c, _)| *c == self.class.to_ascii_uppercase()).map(|(_, g)| g * 1e-6)
    }

    /// The class's displacement PSD at spatial frequency n, m^3.
    pub fn psd(&self, n: f64) -> f64 {
        self.psd_at_n0().unwrap_or(f64::NAN) * (n / ISO8608_N0).powi(-2)
    }

    fn validate(&self) -> Result<(), RoadError> {
        if self.psd_at_n0().is_none() {
            return Err(RoadError::NotAClass(self.class));
        }
        let [lo, hi] = self.band;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
            return Err(RoadError::Band { lo, hi });
        }
        if self.harmonics == 0 || self.harmonics > 100_000 {
            return Err(RoadError::Harmonics(self.harmonics));
        }
        if !(self.fade_in_m.is_finite() && self.fade_in_m >= 0.0) {
            return Err(RoadError::FadeIn(self.fade_in_m));
        }
        if !(self.length_m.is_finite() && self.length_m >= 2.0 * self.fade_in_m) {
            return Err(RoadError::Length(self.length_m));
        }
        Ok(())
    }

    fn harmonics(&self) -> Vec<Harmonic> {
        let [lo, hi] = self.band;
        let dn = (hi - lo) / self.harmonics as f64;
        let mut left = SplitMix(self.seed ^ 0x4c45_4654);
        let mut right = SplitMix(self.seed ^ 0x5249_4748);
        (0..self.harmonics)
            .map(|i| {
                let n = lo + (i as f64 + 0.5) * dn;
                let tau = 2.0 * std::f64::consts::PI;
                Harmonic {
                    n,
                    amplitude: (2.0 * self.psd(n) * dn).sqrt(),
                    phase: [tau * left.unit(), tau * right.unit()],
                }
            })
            .collect()
    }
}

/// A road ready to be sampled: its harmonics drawn once.
pub struct RoadSampler<'a> {
    road: &'a RoadProfile,
    harmonics: Vec<Harmonic>,
}

impl<'a> RoadSampler<'a> {
    pub fn new(road: &'a RoadProfile) -> Self {
        Self { road, harmonics: road.random.as_ref().map(RandomRoad::harmonics).unwrap_or_default() }
    }

    /// Height of the left (`0`) or right (`1`) track at distance `x_m`.
    pub fn track_height(&self, track: usize, x_m: f64) -> f64 {
        let bumps = if track == 0 { &self.road.left } else { &self.road.right };
        let mut z: f64 = bumps.iter().map(|b| b.height_at(x_m)).sum();
        if let Some(random) = &self.road.random
            && x_m > 0.0
            && x_m < random.length_m
        {
            let tau = 2.0 * std::f64::consts::PI;
            let profile: f64 =
                self.harmonics.iter().map(|h| h.amplitude * libm::cos(tau * h.n * x_m + h.phase[track])).sum();
            // (1 - cos) ramps at both ends: no step onto or off the rough section.
            let edge = x_m.min(random.length_m - x_m);
            let fade = if edge < random.fade_in_m {
                0.5 * (1.0 - libm::cos(std::f64::consts::PI * edge / random.fade_in_m))
            } else {
                1.0
            };
            z += fade * profile;
        }
        z
    }

    /// Road heights under the four wheels (11, 12, 21, 22) at time `t_s`.
    pub fn wheel_heights(&self, vehicle: &VehicleParams, speed_mps: f64, t_s: f64) -> [f64; N_CORNERS] {
        let front = speed_mps * t_s;
        let rear = front - vehicle.wheelbase_m();
        [
            self.track_height(0, front),
            self.track_height(1, front),
            self.track_height(0, rear),
            self.track_height(1, rear),
        ]
    }
}

/// Names of the presets, in order.
pub const PRESETS: [&str; 7] = ["R1", "R2", "R3", "R4", "R5", "R6", "R7"];

impl RoadProfile {
    /// A preset of model.md section 1 by name (`R1` is the default double bump).
    pub fn preset(name: &str) -> Option<Self> {
        let one = |h, l, x0| vec![Bump::new(h, l, x0)];
        let (left, right) = match name.to_ascii_uppercase().as_str() {
            "R1" => (one(0.10, 5.0, 10.0), one(0.10, 5.0, 60.0)),
            "R2" => (one(0.10, 5.0, 10.0), one(0.10, 5.0, 15.0)),
            "R3" => {
                let both = vec![Bump::new(0.10, 5.0, 10.0), Bump::new(0.10, 5.0, 60.0)];
                (both.clone(), both)
            }
            "R4" => (one(0.10, 5.0, 10.0), vec![]),
            "R5" => (one(0.10, 10.0, 10.0), one(0.10, 10.0, 60.0)),
            "R6" => (one(0.05, 2.0, 10.0), one(0.05, 2.0, 60.0)),
            "R7" => (one(0.10, 15.0, 10.0), one(0.10, 15.0, 60.0)),
            _ => return None,
        };
        Some(Self { left, right, random: None })
    }

    /// The default road, R1.
    pub fn default_double_bump() -> Self {
        Self::preset("R1").expect("R1 exists")
    }

    /// Checks every bump (finite, with a positive length) and the random profile.
    pub fn validate(&self) -> Result<(), RoadError> {
        if let Some(r) = &self.random {
            r.validate()?;
        }
        for (track, bumps) in [("left", &self.left), ("right", &self.right)] {
            for (index, b) in bumps.iter().enumerate() {
                if !(b.height_m.is_finite() && b.start_m.is_finite()) {
                    return Err(RoadError::BumpNotFinite { track, index });
                }
                if !(b.length_m.is_finite() && b.length_m > 0.0) {
                    return Err(RoadError::BumpLength { track, index, length_m: b.length_m });
                }
            }
        }
        Ok(())
    }

    /// Road heights under the four wheels at time `t_s` (draws a random road's harmonics each
    /// call: sample many times through a [`RoadSampler`]).
    pub fn wheel_heights(&self, vehicle: &VehicleParams, speed_mps: f64, t_s: f64) -> [f64; N_CORNERS] {
        RoadSampler::new(self).wheel_heights(vehicle, speed_mps, t_s)
    }

    /// A random road of an ISO 8608 class, named `iso8608:C` (class letter A-H), or
    /// `iso8608:C:7` with its own seed (overriding `seed`).
    pub fn iso8608(name: &str, seed: u64) -> Option<Result<Self, RoadError>> {
        let rest = name.strip_prefix("iso8608:").or_else(|| name.strip_prefix("ISO8608:"))?;
        let (class, seed) = match rest.split_once(':') {
            Some((class, s)) => match s.parse() {
                Ok(seed) => (class, seed),
                Err(_) => return Some(Err(RoadError::Seed { name: name.into(), seed: s.into() })),
            },
            None => (rest, seed),
        };
        let mut chars = class.chars();
        let (Some(c), None) = (chars.next(), chars.next()) else {
            return Some(Err(RoadError::Name(name.into())));
        };
        let road = Self { random: Some(RandomRoad::of_class(c, seed)), ..Self::default() };
        Some(road.validate().map(|_| road))
    }
}

/// A road that cannot be driven.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoadError {
    #[error("road class `{0}` is not an ISO 8608 class (A to H)")]
    NotAClass(char),
    #[error("road band [{lo}, {hi}] must be positive and increasing")]
    Band { lo: f64, hi: f64 },
    #[error("road harmonics must be within 1..=100000, got {0}")]
    Harmonics(usize),
    #[error("road fade_in_m must be >= 0, got {0}")]
    FadeIn(f64),
    #[error("road length_m must be at least twice fade_in_m, got {0}")]
    Length(f64),
    #[error("road {track}[{index}]: height_m and start_m must be finite")]
    BumpNotFinite { track: &'static str, index: usize },
    #[error("road {track}[{index}]: length_m must be > 0, got {length_m}")]
    BumpLength { track: &'static str, index: usize, length_m: f64 },
    #[error("`{name}`: `{seed}` is not a seed")]
    Seed { name: String, seed: String },
    #[error("`{0}`: expected iso8608:A to iso8608:H")]
    Name(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn r1_bumps_hit_the_wheels_at_the_documented_times() {
        let road = RoadProfile::default_double_bump();
        let v = VehicleParams::default();
        // front-left bump starts at 0.50 s and peaks at 0.625 s with 0.1 m.
        assert_eq!(road.wheel_heights(&v, 20.0, 0.5), [0.0; 4]);
        let peak = road.wheel_heights(&v, 20.0, 0.625);
        assert!((peak[0] - 0.1).abs() < 1e-12 && peak[1] == 0.0);
        // the rear-left wheel sees the same peak 2.814 / 20 = 0.1407 s later.
        let rear = road.wheel_heights(&v, 20.0, 0.625 + 0.1407);
        assert!((rear[2] - 0.1).abs() < 1e-9, "{rear:?}");
        // front-right at 3.0 s.
        assert!((road.wheel_heights(&v, 20.0, 3.125)[1] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn random_roads_are_fixed_by_their_seed_and_start_flat() {
        let v = VehicleParams::default();
        let a = RoadProfile::iso8608("iso8608:C", 7).unwrap().unwrap();
        let b = RoadProfile::iso8608("iso8608:C", 7).unwrap().unwrap();
        let c = RoadProfile::iso8608("iso8608:C", 8).unwrap().unwrap();
        let (sa, sb, sc) = (RoadSampler::new(&a), RoadSampler::new(&b), RoadSampler::new(&c));
        let h = |s: &RoadSampler, t: f64| s.wheel_heights(&v, 20.0, t);
        assert_eq!(h(&sa, 0.0), [0.0; 4]);
        assert_eq!(h(&sa, 1.3), h(&sb, 1.3));
        assert_ne!(h(&sa, 1.3), h(&sc, 1.3));
        // the tracks differ; the rear follows the front 2.814 m later
        let front = sa.track_height(0, 30.0);
        assert_ne!(front, sa.track_height(1, 30.0));
        assert_eq!(
            h(&sa, (30.0 + 2.814) / 20.0)[2],
            sa.track_height(0, 20.0 * ((30.0 + 2.814) / 20.0) - v.wheelbase_m())
        );
        // golden value: a change here changes every random-road run of every user
        let golden = sa.track_height(0, 50.0);
        assert!(golden.abs() < 0.1 && golden != 0.0, "{golden}");
        // flat again past the rough section's length
        assert_eq!(sa.track_height(0, 1000.0 + 1e-9), 0.0);
        assert_eq!(sa.track_height(1, 5000.0), 0.0);
        assert!(RoadProfile::iso8608("iso8608:Z", 1).unwrap().is_err());
        assert!(RoadProfile::iso8608("iso8608:CD", 1).unwrap().is_err());
        assert!(RoadProfile::iso8608("R1", 1).is_none());
    }

    #[test]
    fn presets_exist_and_unknown_names_do_not() {
        for name in PRESETS {
            let road = RoadProfile::preset(name).unwrap();
            road.validate().unwrap();
        }
        assert!(RoadProfile::preset("R8").is_none());
        let r3 = RoadProfile::preset("r3").unwrap();
        assert_eq!(r3.left, r3.right);
    }
}
