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

/// A deterministic road: bumps on the left and on the right track (they may overlap; heights add).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadProfile {
    #[serde(default)]
    pub left: Vec<Bump>,
    #[serde(default)]
    pub right: Vec<Bump>,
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
        Some(Self { left, right })
    }

    /// The default road, R1.
    pub fn default_double_bump() -> Self {
        Self::preset("R1").expect("R1 exists")
    }

    /// Checks every bump: finite, with a positive length.
    pub fn validate(&self) -> Result<(), String> {
        for (track, bumps) in [("left", &self.left), ("right", &self.right)] {
            for (i, b) in bumps.iter().enumerate() {
                if !(b.height_m.is_finite() && b.start_m.is_finite()) {
                    return Err(format!("road {track}[{i}]: height_m and start_m must be finite"));
                }
                if !(b.length_m.is_finite() && b.length_m > 0.0) {
                    return Err(format!("road {track}[{i}]: length_m must be > 0, got {}", b.length_m));
                }
            }
        }
        Ok(())
    }

    /// Height of the left (`0`) or right (`1`) track at distance `x_m`.
    pub fn track_height(&self, track: usize, x_m: f64) -> f64 {
        let bumps = if track == 0 { &self.left } else { &self.right };
        bumps.iter().map(|b| b.height_at(x_m)).sum()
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
