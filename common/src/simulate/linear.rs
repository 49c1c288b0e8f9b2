//! The fast exact path of the linear laws (passive, active): each design's exact discretisation
//! for a road quadratic over each step, then one 16x16 matrix-vector product per step, [`LANES`]
//! designs per vector.
//!
//! - The discretisation (Φ = e^{Ah} and the three input matrices of a road quadratic over each
//!   step, through its samples at both ends and the middle: the points RK4 reads; a road linear
//!   between grid samples cost up to 0.9 % on peaks at 2 ms) is a fixed Taylor series of 18
//!   terms, computed lane by lane. It is used only where a balanced
//!   norm of A h proves the terms left out below 3e-17; any other design (a large dt, say) is
//!   discretised on its own by the reference's matrix exponential. Which route a design takes
//!   depends only on the design, never on its batch.
//! - Steps whose road input is exactly zero at all three points skip the input terms, and a car at rest
//!   skips the road's quiet lead-in, as the RK4 kernel does.
//! - The outputs come from the same force-by-force right-hand side as RK4's, so the channels mean
//!   the same in both integrators.
//!
//! Every operation is written lane-wise with products fused only where the source says `mul_add`,
//! so a design's bits do not depend on its lane, its batch or the CPU variant.

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{FullCarModel, Mat8, N_DOF, N_STATE, dof};
use crate::vehicle::N_CORNERS;

use super::cpu::SimdVariant;
use super::kernel::{
    GridRecord, KernelConsts, LAW_ACTIVE, LAW_PASSIVE, LaneDesigns, LaneResults, NoRecorder, Recorder, State,
    by_batches, lane_response, vector_unit_builds,
};
use super::lanes::{Mask, V};
use super::{LANES, PreparedScenario, Response, Trace};

/// Terms of the Taylor series of e^{Ah} (X^0 / 0! .. X^18 / 18!).
const SERIES_TERMS: usize = 18;
/// Largest balanced norm of A h for which the series is used: the terms left out then sum to at
/// most 1 / 19! e < 3e-17 of it (a design above it takes the reference's route). At dt = 1 ms every
/// design of the default bounds is below 0.6.
const MAX_SCALED_NORM: f64 = 1.0;

/// 16x16 lane matrices, indexed [row][column].
type Square = [[V; N_STATE]; N_STATE];
/// The velocity rows of A h: -h M^-1 K (on positions) and -h M^-1 C (on velocities), [row][column].
type Half = [[V; N_DOF]; N_DOF];

/// The discretised systems of up to [`LANES`] designs:
/// x_{k+1} = Φ x_k + Γ_now u_k + Γ_mid u_{k+1/2} + Γ_next u_{k+1}.
pub(super) struct LaneSystem {
    /// Φ by columns (phi[j][i] = Φ_ij): a step adds column j times x_j into 16 running sums.
    phi: Square,
    /// Γ_now, Γ_mid and Γ_next by columns, one per corner.
    gamma_now: [[V; N_STATE]; N_CORNERS],
    gamma_mid: [[V; N_STATE]; N_CORNERS],
    gamma_next: [[V; N_STATE]; N_CORNERS],
    /// Lanes whose discretisation is not finite: they report NaN.
    broken: [bool; LANES],
}

/// The continuous systems of up to [`LANES`] designs, scalar per lane (for the series, the route
/// choice and the reference's route).
pub(super) struct LaneModels {
    models: Vec<FullCarModel>,
    /// The closed loop's velocity feedback, C (passive) or C - B_a G E (skyhook).
    damping: Vec<Mat8>,
    kind: SuspensionKind,
}

impl LaneModels {
    /// Empty lanes repeat the last design, as in [`LaneDesigns::pack`].
    fn new(prep: &PreparedScenario, kind: SuspensionKind, designs: &[SuspensionDesign]) -> Self {
        assert!(!designs.is_empty() && designs.len() <= LANES);
        let models: Vec<_> =
            (0..LANES).map(|l| FullCarModel::new(&prep.scenario.vehicle, &designs[l.min(designs.len() - 1)])).collect();
        let damping = models.iter().map(|m| m.closed_loop_damping(kind)).collect();
        Self { models, damping, kind }
    }

    /// The velocity rows of A h, lane by lane.
    fn velocity_rows(&self, h: f64) -> (Half, Half) {
        let (m, damping) = (&self.models, &self.damping);
        let pack = |f: &dyn Fn(usize, usize, usize) -> f64| -> Half {
            std::array::from_fn(|i| std::array::from_fn(|k| V(std::array::from_fn(|l| f(l, i, k)))))
        };
        (
            pack(&|l, i, k| -(m[l].stiffness[(i, k)] / m[l].mass[(i, i)]) * h),
            pack(&|l, i, k| -(damping[l][(i, k)] / m[l].mass[(i, i)]) * h),
        )
    }

    /// Whether the series is accurate for lane `l`: [`scaled_norm`] times h is at most
    /// [`MAX_SCALED_NORM`]. Infinite entries fail the test; a NaN entry gives a Φ that is not
    /// finite, so either way such a lane reports NaN.
    fn series_is_accurate(&self, l: usize, h: f64) -> bool {
        scaled_norm(&self.models[l], &self.damping[l]) * h <= MAX_SCALED_NORM
    }

    /// The lanes whose peaks are refined between samples (`dense`).
    fn dense_proven(&self, h: f64) -> Mask {
        std::array::from_fn(|l| super::dense::norm_is_small(&self.models[l], &self.damping[l], h))
    }
}

/// The ∞-norm of A (per second) after scaling the positions by s = sqrt(max row sum of |M^-1 K|),
/// which balances the two blocks: it bounds |λ| of every mode, so times h it says how well a step
/// resolves the design.
pub(super) fn scaled_norm(m: &FullCarModel, damping: &Mat8) -> f64 {
    let row_sum = |mat: &Mat8, i: usize| (0..N_DOF).map(|k| (mat[(i, k)] / m.mass[(i, i)]).abs()).sum::<f64>();
    let stiff: [f64; N_DOF] = std::array::from_fn(|i| row_sum(&m.stiffness, i));
    let s = stiff.iter().copied().fold(0.0, f64::max).sqrt();
    (0..N_DOF).map(|i| stiff[i] / s + row_sum(damping, i)).fold(s, f64::max)
}

/// r = (A h) y for the structured A = [[0, I], [-M^-1 K, -M^-1 C]]: the position rows are h times
/// y's velocity rows, each velocity row sums its 16 terms in column order.
#[inline(always)]
fn times_ah(h: f64, on_positions: &Half, on_velocities: &Half, y: &Square) -> Square {
    let mut r = [[V::ZERO; N_STATE]; N_STATE];
    for i in 0..N_DOF {
        add_column(&mut r[i], &y[N_DOF + i], V::splat(h), true);
        add_column(&mut r[N_DOF + i], &y[0], on_positions[i][0], true);
        for k in 1..N_DOF {
            add_column(&mut r[N_DOF + i], &y[k], on_positions[i][k], false);
        }
        for k in 0..N_DOF {
            add_column(&mut r[N_DOF + i], &y[N_DOF + k], on_velocities[i][k], false);
        }
    }
    r
}

/// 1 / n!, rounded once (n! is exact in f64 for n <= 18).
fn inverse_factorial(n: usize) -> f64 {
    1.0 / (1..=n).map(|i| i as f64).product::<f64>()
}

/// Φ and the Γs of every lane, for a road quadratic over each step through its samples at both
/// ends and the middle (the points RK4 reads). With X = A h, Ψ_j = Σ_k X^k / (k + j)! and
/// Γ_j = Ψ_j B h: Φ = I + X Ψ_1, Γ_now = Γ_1 - 3 Γ_2 + 4 Γ_3, Γ_mid = 4 Γ_2 - 8 Γ_3,
/// Γ_next = 4 Γ_3 - Γ_2 (van Loan's blocks of the augmented exponential, as in
/// `exact::discretise_quadratic_hold`).
#[inline(always)]
fn discretise(prep: &PreparedScenario, models: &LaneModels) -> LaneSystem {
    let h = prep.dt_s();
    let (on_positions, on_velocities) = models.velocity_rows(h);
    let mut psi = [[V::ZERO; N_STATE]; N_STATE];
    for (i, row) in psi.iter_mut().enumerate() {
        row[i] = V::splat(inverse_factorial(SERIES_TERMS));
    }
    let (mut psi2, mut psi3) = (psi, psi);
    for j in (1..SERIES_TERMS).rev() {
        psi = times_ah(h, &on_positions, &on_velocities, &psi);
        for (i, row) in psi.iter_mut().enumerate() {
            row[i] = row[i] + inverse_factorial(j);
        }
        if j == 3 {
            psi3 = psi;
        }
        if j == 2 {
            psi2 = psi;
        }
    }
    let mut phi_rows = times_ah(h, &on_positions, &on_velocities, &psi);
    for (i, row) in phi_rows.iter_mut().enumerate() {
        row[i] = row[i] + 1.0;
    }
    let vehicle = &prep.scenario.vehicle;
    let input = (vehicle.k_tyre / vehicle.m_wheel) * h;
    let column =
        |m: &Square, c: usize| -> [V; N_STATE] { std::array::from_fn(|i| m[i][N_DOF + dof::WHEELS[c]] * input) };
    let gamma1: [[V; N_STATE]; N_CORNERS] = std::array::from_fn(|c| column(&psi, c));
    let gamma2: [[V; N_STATE]; N_CORNERS] = std::array::from_fn(|c| column(&psi2, c));
    let gamma3: [[V; N_STATE]; N_CORNERS] = std::array::from_fn(|c| column(&psi3, c));
    let each = |f: &dyn Fn(V, V, V) -> V| -> [[V; N_STATE]; N_CORNERS] {
        std::array::from_fn(|c| std::array::from_fn(|i| f(gamma1[c][i], gamma2[c][i], gamma3[c][i])))
    };
    let mut system = LaneSystem {
        phi: std::array::from_fn(|j| std::array::from_fn(|i| phi_rows[i][j])),
        gamma_now: each(&|g1, g2, g3| g1 - g2 * 3.0 + g3 * 4.0),
        gamma_mid: each(&|_, g2, g3| g2 * 4.0 - g3 * 8.0),
        gamma_next: each(&|_, g2, g3| g3 * 4.0 - g2),
        broken: [false; LANES],
    };
    for l in 0..LANES {
        if !models.series_is_accurate(l, h) {
            reference_route(&mut system, models, l, h);
        }
        let finite = system
            .phi
            .iter()
            .chain(&system.gamma_now)
            .chain(&system.gamma_mid)
            .chain(&system.gamma_next)
            .all(|c| c.iter().all(|v| v.0[l].is_finite()));
        system.broken[l] = !finite;
    }
    system
}

/// Discretises lane `l` by the reference's matrix exponential (Padé, scaling and squaring).
#[inline(never)]
fn reference_route(system: &mut LaneSystem, models: &LaneModels, l: usize, h: f64) {
    let (a, b) = models.models[l].state_space(models.kind);
    let (phi, gamma_now, gamma_mid, gamma_next) = super::exact::discretise_quadratic_hold(&a, &b, h);
    for j in 0..N_STATE {
        for i in 0..N_STATE {
            system.phi[j][i].0[l] = phi[(i, j)];
        }
    }
    for c in 0..N_CORNERS {
        for i in 0..N_STATE {
            system.gamma_now[c][i].0[l] = gamma_now[(i, c)];
            system.gamma_mid[c][i].0[l] = gamma_mid[(i, c)];
            system.gamma_next[c][i].0[l] = gamma_next[(i, c)];
        }
    }
}

/// One step: Φ x, plus the input terms unless the road is exactly flat at the step's three points
/// (then they are exactly zero and skipped). Row i sums its terms in column order, one rounding
/// each (written over whole lane arrays so the compiler keeps one vector per state).
#[inline(always)]
fn step(system: &LaneSystem, x: &State, u: [&[f64; N_CORNERS]; 3], flat: bool) -> State {
    let [u_now, u_mid, u_next] = u;
    let mut acc = [V::ZERO; N_STATE];
    add_column(&mut acc, &system.phi[0], x[0], true);
    for (column, &x_j) in system.phi.iter().zip(x).skip(1) {
        add_column(&mut acc, column, x_j, false);
    }
    if !flat {
        for (column, &u) in system.gamma_now.iter().zip(u_now) {
            add_column(&mut acc, column, V::splat(u), false);
        }
        for (column, &u) in system.gamma_mid.iter().zip(u_mid) {
            add_column(&mut acc, column, V::splat(u), false);
        }
        for (column, &u) in system.gamma_next.iter().zip(u_next) {
            add_column(&mut acc, column, V::splat(u), false);
        }
    }
    acc
}

/// acc += column * factor, lane by lane, fused (or acc = column * factor for the first column).
/// Written out state by state: as straight-line lane operations the compiler gives each state one
/// vector, where a loop over states gets vectorised across states instead.
#[inline(always)]
fn add_column(acc: &mut State, column: &[V; N_STATE], factor: V, first: bool) {
    macro_rules! each_state {
        ($($i:literal)*) => {
            if first {
                $( acc[$i] = column[$i] * factor; )*
            } else {
                $( acc[$i] = column[$i].mul_add(factor, acc[$i]); )*
            }
        };
    }
    each_state!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
}

/// The whole grid for up to LANES designs; returns the peaks and sums per lane.
#[inline(always)]
fn exact_lanes<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    models: &LaneModels,
    x0: &State,
    rec: &mut R,
) -> LaneResults {
    let system = discretise(prep, models);
    let road = &prep.road_half_steps;
    let mut x = *x0;
    let mut grid = GridRecord::new(prep, rec, models.dense_proven(prep.dt_s()));
    // From exact rest on a road still flat the car stays exactly at rest: skipped, bit for bit.
    let at_rest = x0.iter().all(|s| s.0.iter().all(|v| v.to_bits() == 0));
    let first = if at_rest { prep.quiet_lead_in_steps() } else { 0 };
    grid.at_rest(0..first, &x);
    for k in first..prep.n_steps {
        grid.sample::<LAW, COMFORT>(kc, d, k, &x, &road[2 * k]);
        x = step(&system, &x, [&road[2 * k], &road[2 * k + 1], &road[2 * k + 2]], prep.step_is_flat(k));
    }
    grid.sample::<LAW, COMFORT>(kc, d, prep.n_steps, &x, &road[2 * prep.n_steps]);
    // A discretisation that is not finite fails its lane as a run that blew up does.
    grid.finish(|l| system.broken[l] || !x.iter().all(|s| s.0[l].is_finite()))
}

macro_rules! exact_with_law {
    ($kind:expr, $comfort:expr, $f:ident, $($arg:expr),*) => {
        match ($kind, $comfort) {
            (SuspensionKind::Passive, false) => $f::<LAW_PASSIVE, false, _>($($arg),*),
            (SuspensionKind::Active, false) => $f::<LAW_ACTIVE, false, _>($($arg),*),
            (SuspensionKind::Passive, true) => $f::<LAW_PASSIVE, true, _>($($arg),*),
            (SuspensionKind::Active, true) => $f::<LAW_ACTIVE, true, _>($($arg),*),
            (SuspensionKind::SemiActive, _) => unreachable!("the semi-active law is not linear"),
        }
    };
}

vector_unit_builds!(exact_lanes => exact_lanes_avx512, exact_lanes_avx2, exact_lanes_portable,
    (prep: &PreparedScenario, kc: &KernelConsts, d: &LaneDesigns, models: &LaneModels, x0: &State, rec: &mut R));

/// Runs the build for this thread's vector unit (see the RK4 kernel's dispatch: same bits in all).
#[allow(clippy::too_many_arguments)]
fn dispatch<R: Recorder>(
    kind: SuspensionKind,
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    models: &LaneModels,
    x0: &State,
    rec: &mut R,
) -> LaneResults {
    let comfort = prep.comfort;
    match super::cpu::current() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a variant is only selected or forced once its features were detected.
        SimdVariant::Avx512 => unsafe {
            exact_with_law!(kind, comfort, exact_lanes_avx512, prep, kc, d, models, x0, rec)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdVariant::Avx2 => unsafe { exact_with_law!(kind, comfort, exact_lanes_avx2, prep, kc, d, models, x0, rec) },
        _ => exact_with_law!(kind, comfort, exact_lanes_portable, prep, kc, d, models, x0, rec),
    }
}

/// Simulates many designs of a linear law from rest, [`LANES`] at a time; results in the order of
/// `designs`.
pub(super) fn simulate(prep: &PreparedScenario, kind: SuspensionKind, designs: &[SuspensionDesign]) -> Vec<Response> {
    let kc = KernelConsts::new(&prep.scenario.vehicle);
    let x0 = [V::ZERO; N_STATE];
    by_batches(prep, designs, |chunk| {
        let models = LaneModels::new(prep, kind, chunk);
        dispatch(kind, prep, &kc, &LaneDesigns::pack(chunk), &models, &x0, &mut NoRecorder)
    })
}

/// Simulates one design from `x0`, recording its time histories into `trace`.
pub(super) fn simulate_traced(
    prep: &PreparedScenario,
    kind: SuspensionKind,
    design: &SuspensionDesign,
    x0: &[f64; N_STATE],
    trace: &mut Trace,
) -> Response {
    let kc = KernelConsts::new(&prep.scenario.vehicle);
    let designs = std::slice::from_ref(design);
    let models = LaneModels::new(prep, kind, designs);
    let x0 = x0.map(V::splat);
    let results = dispatch(kind, prep, &kc, &LaneDesigns::pack(designs), &models, &x0, &mut (trace, prep.dt_s()));
    lane_response(prep, &results, 0, true)
}
