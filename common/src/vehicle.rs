//! Vehicle parameters of the paper's Table 1, as data with those defaults.

use serde::{Deserialize, Serialize};

/// Corner order used everywhere: (11, 12, 21, 22) = front-left, front-right, rear-left, rear-right.
pub const CORNERS: [&str; 4] = ["11", "12", "21", "22"];
/// Number of wheels / suspension corners.
pub const N_CORNERS: usize = 4;

/// The fixed (not designed) parameters of the 8-DOF full car.
///
/// Every field can be overridden from the `[vehicle]` table of a TOML file; an unknown key is an
/// error, so a typo never silently falls back to a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Driver (seat) mass m_c, kg.
    pub m_c: f64,
    /// Sprung (body) mass m_s, kg.
    pub m_s: f64,
    /// Unsprung mass of each wheel m_ij, kg.
    pub m_wheel: f64,
    /// Pitch inertia I_sy, kg m^2.
    pub i_sy: f64,
    /// Roll inertia I_sx, kg m^2 (Table 1 gives the same value as I_sy; see model.md item 11).
    pub i_sx: f64,
    /// Tyre stiffness K_pij, N/m.
    pub k_tyre: f64,
    /// Distance from the centre of gravity to the front axle l_f, m.
    pub l_f: f64,
    /// Distance from the centre of gravity to the rear axle l_r, m.
    pub l_r: f64,
    /// Lateral distance of the front-left corner a, m.
    pub a: f64,
    /// Lateral distance of the front-right corner b, m.
    pub b: f64,
    /// Lateral distance of the rear-left corner c, m.
    pub c: f64,
    /// Lateral distance of the rear-right corner d, m.
    pub d: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            m_c: 75.0,
            m_s: 730.0,
            m_wheel: 40.0,
            i_sy: 1230.0,
            i_sx: 1230.0,
            k_tyre: 175_500.0,
            l_f: 1.011,
            l_r: 1.803,
            a: 0.761,
            b: 0.761,
            c: 0.755,
            d: 0.755,
        }
    }
}

impl VehicleParams {
    /// Wheelbase l_f + l_r, m.
    pub fn wheelbase_m(&self) -> f64 {
        self.l_f + self.l_r
    }

    /// Longitudinal lever of each corner on the pitch angle: z_sij = z_s + alpha_ij theta + beta_ij phi.
    pub fn pitch_levers(&self) -> [f64; N_CORNERS] {
        [-self.l_f, -self.l_f, self.l_r, self.l_r]
    }

    /// Lateral lever of each corner on the roll angle (positive roll raises the left side).
    pub fn roll_levers(&self) -> [f64; N_CORNERS] {
        [self.a, -self.b, self.c, -self.d]
    }

    /// Checks that every parameter is finite and physically meaningful.
    pub fn validate(&self) -> Result<(), VehicleError> {
        let positive = [
            ("m_c", self.m_c),
            ("m_s", self.m_s),
            ("m_wheel", self.m_wheel),
            ("i_sy", self.i_sy),
            ("i_sx", self.i_sx),
            ("k_tyre", self.k_tyre),
        ];
        for (name, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return Err(VehicleError::NotPositive { name, value });
            }
        }
        let lengths =
            [("l_f", self.l_f), ("l_r", self.l_r), ("a", self.a), ("b", self.b), ("c", self.c), ("d", self.d)];
        for (name, value) in lengths {
            if !value.is_finite() || value < 0.0 {
                return Err(VehicleError::NotALength { name, value });
            }
        }
        if self.wheelbase_m() <= 0.0 {
            return Err(VehicleError::NoWheelbase);
        }
        Ok(())
    }
}

/// A vehicle parameter that is not physically meaningful.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VehicleError {
    #[error("vehicle.{name} must be a finite positive number, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("vehicle.{name} must be a finite length >= 0, got {value}")]
    NotALength { name: &'static str, value: f64 },
    #[error("vehicle wheelbase l_f + l_r must be > 0")]
    NoWheelbase,
}
