//! The 8-DOF full car as matrices, M q'' + C q' + K q = B_r z_p + B_a F_a (model.md section 3).
//!
//! The matrices are built by virtual work from the kinematics (each spring and damper contributes
//! `k w w^T` for its stretch vector `w`), independently of the force-by-force right-hand side the
//! simulator steps. They serve the invariant tests, the natural frequencies and the exact
//! (matrix-exponential) discretisation used as the simulator's independent check.

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::vehicle::{N_CORNERS, VehicleParams};

/// Number of degrees of freedom.
pub const N_DOF: usize = 8;
/// Number of first-order states (positions then velocities).
pub const N_STATE: usize = 2 * N_DOF;

/// Named indices into the generalised coordinates q = [z_c, z_s, theta, phi, z_11, z_12, z_21, z_22].
pub mod dof {
    /// Seat (driver) vertical displacement z_c.
    pub const SEAT: usize = 0;
    /// Body vertical displacement z_s.
    pub const BODY: usize = 1;
    /// Body pitch angle theta (positive lowers the front).
    pub const PITCH: usize = 2;
    /// Body roll angle phi (positive raises the left side).
    pub const ROLL: usize = 3;
    /// Wheel vertical displacements z_11, z_12, z_21, z_22.
    pub const WHEELS: [usize; 4] = [4, 5, 6, 7];
    /// Offset of the velocity of coordinate `i` in the first-order state.
    pub const VEL: usize = super::N_DOF;
}

pub type Mat8 = SMatrix<f64, N_DOF, N_DOF>;
pub type Mat8x4 = SMatrix<f64, N_DOF, N_CORNERS>;
pub type Mat16 = SMatrix<f64, N_STATE, N_STATE>;
pub type Mat16x4 = SMatrix<f64, N_STATE, N_CORNERS>;
pub type Vec8 = SVector<f64, N_DOF>;
pub type Vec16 = SVector<f64, N_STATE>;

/// The linear(ised) full-car model for one design.
#[derive(Clone, Debug)]
pub struct FullCarModel {
    pub mass: Mat8,
    pub damping: Mat8,
    pub stiffness: Mat8,
    /// Road input matrix B_r (tyre stiffness on the wheel rows).
    pub road_input: Mat8x4,
    /// Actuator input matrix B_a: column i is (wheel i selector) - (body corner i row).
    pub actuator_input: Mat8x4,
    /// Body-corner displacement rows E: z_sij = E_i q.
    pub corner_rows: SMatrix<f64, N_CORNERS, N_DOF>,
    /// Skyhook gains per corner.
    pub gains: [f64; N_CORNERS],
}

/// Row vector of the body-corner displacement z_sij in terms of q.
fn corner_row(vehicle: &VehicleParams, corner: usize) -> SVector<f64, N_DOF> {
    let mut w = Vec8::zeros();
    w[dof::BODY] = 1.0;
    w[dof::PITCH] = vehicle.pitch_levers()[corner];
    w[dof::ROLL] = vehicle.roll_levers()[corner];
    w
}

impl FullCarModel {
    pub fn new(vehicle: &VehicleParams, design: &SuspensionDesign) -> Self {
        let mass = Mat8::from_diagonal(&Vec8::from_column_slice(&[
            vehicle.m_c,
            vehicle.m_s,
            vehicle.i_sy,
            vehicle.i_sx,
            vehicle.m_wheel,
            vehicle.m_wheel,
            vehicle.m_wheel,
            vehicle.m_wheel,
        ]));
        let mut stiffness = Mat8::zeros();
        let mut damping = Mat8::zeros();
        let mut corner_rows = SMatrix::<f64, N_CORNERS, N_DOF>::zeros();
        let mut actuator_input = Mat8x4::zeros();
        let mut road_input = Mat8x4::zeros();
        for i in 0..N_CORNERS {
            let e = corner_row(vehicle, i);
            corner_rows.set_row(i, &e.transpose());
            // Suspension stretch w = z_sij - z_ij.
            let mut w = e;
            w[dof::WHEELS[i]] -= 1.0;
            // k (w w^T), not (k w) w^T: the outer product first keeps the sum exactly symmetric.
            let outer = w * w.transpose();
            stiffness += outer * design.k[i];
            damping += outer * design.c[i];
            // The actuator pushes the wheel by +F_a and the body corner by -F_a: B_a column = -w.
            actuator_input.set_column(i, &(-w));
            // Tyre: stretch z_ij - z_pij, so K_p on the diagonal and K_p z_p as input.
            stiffness[(dof::WHEELS[i], dof::WHEELS[i])] += vehicle.k_tyre;
            road_input[(dof::WHEELS[i], i)] = vehicle.k_tyre;
        }
        // Seat stretch z_c - z_ps with z_ps = z_s - r_x theta + r_y phi.
        let mut w = Vec8::zeros();
        w[dof::SEAT] = 1.0;
        w[dof::BODY] = -1.0;
        w[dof::PITCH] = design.r_x;
        w[dof::ROLL] = -design.r_y;
        let outer = w * w.transpose();
        stiffness += outer * design.k_seat;
        damping += outer * design.c_seat;
        Self { mass, damping, stiffness, road_input, actuator_input, corner_rows, gains: design.g }
    }

    /// Velocity-feedback matrix of the closed loop: C for passive, C - B_a G E for skyhook.
    /// The semi-active law is not linear and has no such matrix.
    pub fn closed_loop_damping(&self, kind: SuspensionKind) -> Mat8 {
        match kind {
            SuspensionKind::Passive => self.damping,
            SuspensionKind::Active => {
                let g = SMatrix::<f64, N_CORNERS, N_CORNERS>::from_diagonal(&self.gains.into());
                self.damping - self.actuator_input * g * self.corner_rows
            }
            SuspensionKind::SemiActive => panic!("the semi-active law is not linear"),
        }
    }

    /// State-space matrices x' = A x + B z_p of the linear laws.
    pub fn state_space(&self, kind: SuspensionKind) -> (Mat16, Mat16x4) {
        let m_inv = Mat8::from_diagonal(&self.mass.diagonal().map(|m| 1.0 / m));
        let mut a = Mat16::zeros();
        a.fixed_view_mut::<N_DOF, N_DOF>(0, N_DOF).copy_from(&Mat8::identity());
        a.fixed_view_mut::<N_DOF, N_DOF>(N_DOF, 0).copy_from(&(-m_inv * self.stiffness));
        a.fixed_view_mut::<N_DOF, N_DOF>(N_DOF, N_DOF).copy_from(&(-m_inv * self.closed_loop_damping(kind)));
        let mut b = Mat16x4::zeros();
        b.fixed_view_mut::<N_DOF, N_CORNERS>(N_DOF, 0).copy_from(&(m_inv * self.road_input));
        (a, b)
    }

    /// Undamped natural frequencies, Hz, ascending, with each mode's shape (mass-normalised).
    pub fn natural_modes(&self) -> Vec<(f64, Vec8)> {
        // Symmetric form: M^-1/2 K M^-1/2.
        let m_inv_sqrt = Mat8::from_diagonal(&self.mass.diagonal().map(|m| 1.0 / m.sqrt()));
        let sym = m_inv_sqrt * self.stiffness * m_inv_sqrt;
        let eig = sym.symmetric_eigen();
        let mut modes: Vec<(f64, Vec8)> = (0..N_DOF)
            .map(|i| {
                let omega = eig.eigenvalues[i].max(0.0).sqrt();
                (omega / (2.0 * std::f64::consts::PI), m_inv_sqrt * eig.eigenvectors.column(i))
            })
            .collect();
        modes.sort_by(|a, b| a.0.total_cmp(&b.0));
        modes
    }

    /// Mechanical energy T + V with the road at zero.
    pub fn energy(&self, state: &Vec16) -> f64 {
        let q = state.fixed_rows::<N_DOF>(0);
        let v = state.fixed_rows::<N_DOF>(N_DOF);
        0.5 * (v.transpose() * self.mass * v)[0] + 0.5 * (q.transpose() * self.stiffness * q)[0]
    }
}

/// Exact zero-order-in-A, first-order-hold-in-input discretisation of x' = A x + B u:
/// x_{k+1} = Phi x_k + (Gamma1 - Gamma2) u_k + Gamma2 u_{k+1}, by one matrix exponential of the
/// augmented matrix [[A, B, 0], [0, 0, I/dt], [0, 0, 0]] dt (van Loan).
pub fn discretise_first_order_hold(a: &Mat16, b: &Mat16x4, dt_s: f64) -> (Mat16, Mat16x4, Mat16x4) {
    let n = N_STATE + 2 * N_CORNERS;
    let mut aug = DMatrix::<f64>::zeros(n, n);
    for i in 0..N_STATE {
        for j in 0..N_STATE {
            aug[(i, j)] = a[(i, j)] * dt_s;
        }
        for j in 0..N_CORNERS {
            aug[(i, N_STATE + j)] = b[(i, j)] * dt_s;
        }
    }
    for j in 0..N_CORNERS {
        aug[(N_STATE + j, N_STATE + N_CORNERS + j)] = 1.0;
    }
    let e = aug.exp();
    let phi = Mat16::from_fn(|i, j| e[(i, j)]);
    let gamma1 = Mat16x4::from_fn(|i, j| e[(i, N_STATE + j)]);
    let gamma2 = Mat16x4::from_fn(|i, j| e[(i, N_STATE + N_CORNERS + j)]);
    (phi, gamma1 - gamma2, gamma2)
}
