//! The simulator: fixed-step RK4 of the force-by-force equations for all three laws, many designs
//! at once in SIMD lanes, plus the exact matrix-exponential discretisation of the linear laws.
//!
//! The RK4 kernel keeps one design per lane (structure of arrays), so a design's arithmetic does not
//! depend on its lane, its batch or the CPU's vector width: the same design gives the same bits in
//! every batch, on every worker. Products are fused only where written (`mul_add`, rounded once
//! as IEEE 754 requires), never by the compiler, which keeps that true across CPUs.

use serde::{Deserialize, Serialize};

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{FullCarModel, N_DOF, N_STATE, Vec16, discretise_first_order_hold, dof};
use crate::road::RoadProfile;
use crate::vehicle::{N_CORNERS, VehicleParams};

/// Designs simulated together, one per SIMD lane.
pub const LANES: usize = 8;
type Lanes = [f64; LANES];

/// Named output channels sampled at every step.
pub mod channel {
    pub const SEAT_ACC: usize = 0;
    pub const BODY_ACC: usize = 1;
    pub const PITCH_ACC: usize = 2;
    pub const ROLL: usize = 3;
    pub const PITCH: usize = 4;
    /// Suspension deflection z_sij - z_ij per corner.
    pub const SUSPENSION: [usize; 4] = [5, 6, 7, 8];
    /// Tyre deflection z_ij - z_pij per corner.
    pub const TYRE: [usize; 4] = [9, 10, 11, 12];
    /// Largest power any actuator feeds into the car, -F_a V_r (W); never > 0 for semi-active.
    pub const ACTUATOR_POWER: usize = 13;
    pub const COUNT: usize = 14;
    /// Column names of a trace, with units.
    pub const NAMES: [&str; COUNT] = [
        "seat_acc_mps2",
        "body_acc_mps2",
        "pitch_acc_radps2",
        "roll_rad",
        "pitch_rad",
        "susp_defl_11_m",
        "susp_defl_12_m",
        "susp_defl_21_m",
        "susp_defl_22_m",
        "tyre_defl_11_m",
        "tyre_defl_12_m",
        "tyre_defl_21_m",
        "tyre_defl_22_m",
        "actuator_power_w",
    ];
}
use channel::COUNT as N_CHANNELS;

/// How the equations of motion are stepped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Classical fixed-step Runge-Kutta 4 (all laws).
    #[default]
    Rk4,
    /// Exact discretisation by matrix exponential with first-order-hold road input
    /// (passive and active only; the reference the RK4 kernel is checked against).
    Exact,
}

/// Length and step of a simulation (the `[simulation]` table of a config file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Simulated time, s.
    pub t_end_s: f64,
    /// Fixed step, s; peaks are taken on this grid.
    pub dt_s: f64,
    pub integrator: Integrator,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self { t_end_s: 5.0, dt_s: 1e-3, integrator: Integrator::Rk4 }
    }
}

/// Everything a simulation needs besides the design: car, road, speed and time grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub vehicle: VehicleParams,
    pub road: RoadProfile,
    pub speed_mps: f64,
    pub sim: SimSettings,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            vehicle: VehicleParams::default(),
            road: RoadProfile::default_double_bump(),
            speed_mps: 20.0,
            sim: SimSettings::default(),
        }
    }
}

impl Scenario {
    pub fn validate(&self) -> Result<(), String> {
        self.vehicle.validate()?;
        self.road.validate()?;
        let SimSettings { t_end_s, dt_s, .. } = self.sim;
        if !(self.speed_mps.is_finite() && self.speed_mps > 0.0) {
            return Err(format!("speed must be a finite positive number of m/s, got {}", self.speed_mps));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(format!("dt must be > 0, got {dt_s}"));
        }
        if !(t_end_s.is_finite() && t_end_s > dt_s) {
            return Err(format!("t_end must be greater than dt ({dt_s} s), got {t_end_s}"));
        }
        if t_end_s / dt_s > 1e8 {
            return Err(format!("t_end / dt = {} steps is more than 1e8", t_end_s / dt_s));
        }
        Ok(())
    }

    /// Samples the road once for the whole time grid; reuse the result for every design.
    pub fn prepare(&self) -> Result<PreparedScenario, String> {
        self.validate()?;
        let n_steps = (self.sim.t_end_s / self.sim.dt_s - 1e-9).ceil() as usize;
        let half = 0.5 * self.sim.dt_s;
        let sampler = crate::road::RoadSampler::new(&self.road);
        let road_half_steps =
            (0..=2 * n_steps).map(|i| sampler.wheel_heights(&self.vehicle, self.speed_mps, i as f64 * half)).collect();
        Ok(PreparedScenario { scenario: self.clone(), n_steps, road_half_steps, comfort: false })
    }
}

/// A scenario with its road sampled on the half-step grid.
#[derive(Clone, Debug)]
pub struct PreparedScenario {
    pub scenario: Scenario,
    /// Number of steps; the grid is t_k = k dt for k = 0..=n_steps.
    pub n_steps: usize,
    /// Road heights under the wheels at t = i dt / 2, i = 0..=2 n_steps.
    road_half_steps: Vec<[f64; N_CORNERS]>,
    /// Also compute the comfort sums (Wk filter, r.m.s., VDV); about 10 % more work per step.
    pub comfort: bool,
}

impl PreparedScenario {
    pub fn dt_s(&self) -> f64 {
        self.scenario.sim.dt_s
    }

    /// Road heights at grid point k (t = k dt).
    pub fn road_at_step(&self, k: usize) -> [f64; N_CORNERS] {
        self.road_half_steps[2 * k]
    }
}

/// Sums over the time grid behind the comfort metrics (ISO 2631-1).
pub mod sums {
    /// Sum of seat acceleration squared.
    pub const SEAT_ACC_SQ: usize = 0;
    /// Sum of the Wk-weighted seat acceleration squared.
    pub const WEIGHTED_SQ: usize = 1;
    /// Sum of the Wk-weighted seat acceleration to the fourth.
    pub const WEIGHTED_4: usize = 2;
    /// Sums of tyre deflection squared, per corner.
    pub const TYRE_SQ: [usize; 4] = [3, 4, 5, 6];
    pub const COUNT: usize = 7;
}

/// Peaks of the output channels over the time grid: max |value| (max value for actuator power),
/// and (when the scenario asks for comfort metrics) the sums behind r.m.s. and VDV values.
/// All NaN when the simulation did not stay finite.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub peaks: [f64; N_CHANNELS],
    /// None when the scenario did not ask for them.
    pub sums: Option<[f64; sums::COUNT]>,
    /// Grid points summed.
    pub samples: usize,
    pub dt_s: f64,
}

/// Time histories of one simulation.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub channels: Vec<[f64; N_CHANNELS]>,
    pub states: Vec<[f64; N_STATE]>,
}

/// Vehicle constants the kernel needs, with reciprocals precomputed.
struct KernelConsts {
    alpha: [f64; N_CORNERS],
    beta: [f64; N_CORNERS],
    lever_pitch: [f64; N_CORNERS],
    lever_roll: [f64; N_CORNERS],
    k_tyre: f64,
    inv_m_c: f64,
    inv_m_s: f64,
    inv_i_sy: f64,
    inv_i_sx: f64,
    inv_m_wheel: f64,
}

impl KernelConsts {
    fn new(v: &VehicleParams) -> Self {
        Self {
            alpha: v.pitch_levers(),
            beta: v.roll_levers(),
            // Generalised-force levers: theta gets +l_f at the front, -l_r at the rear; phi gets -beta.
            lever_pitch: v.pitch_levers().map(|a| -a),
            lever_roll: v.roll_levers().map(|b| -b),
            k_tyre: v.k_tyre,
            inv_m_c: 1.0 / v.m_c,
            inv_m_s: 1.0 / v.m_s,
            inv_i_sy: 1.0 / v.i_sy,
            inv_i_sx: 1.0 / v.i_sx,
            inv_m_wheel: 1.0 / v.m_wheel,
        }
    }
}

/// One value per lane, with element-wise arithmetic: the kernel is written on these so every
/// operation is a short loop over lanes that the compiler turns into vector instructions.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
struct V(Lanes);

impl V {
    const ZERO: V = V([0.0; LANES]);

    #[inline(always)]
    fn splat(x: f64) -> V {
        V([x; LANES])
    }

    #[inline(always)]
    fn map2(self, o: V, f: impl Fn(f64, f64) -> f64) -> V {
        V(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }

    /// self * m + a, rounded once (an IEEE fused multiply-add: the same bits on every CPU).
    #[inline(always)]
    fn mul_add(self, m: V, a: V) -> V {
        V(std::array::from_fn(|l| self.0[l].mul_add(m.0[l], a.0[l])))
    }

    /// self * m + a with a scalar m, rounded once.
    #[inline(always)]
    fn mul_add_s(self, m: f64, a: V) -> V {
        V(std::array::from_fn(|l| self.0[l].mul_add(m, a.0[l])))
    }

    #[inline(always)]
    fn max(self, o: V) -> V {
        self.map2(o, f64::max)
    }

    /// `if a * b > 0 { self } else { 0 }`, lane by lane.
    #[inline(always)]
    fn where_product_positive(self, a: V, b: V) -> V {
        V(std::array::from_fn(|l| if a.0[l] * b.0[l] > 0.0 { self.0[l] } else { 0.0 }))
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl std::ops::$trait for V {
            type Output = V;
            #[inline(always)]
            fn $method(self, o: V) -> V {
                self.map2(o, |a, b| a $op b)
            }
        }
        impl std::ops::$trait<f64> for V {
            type Output = V;
            #[inline(always)]
            fn $method(self, o: f64) -> V {
                V(self.0.map(|a| a $op o))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);

impl std::ops::Neg for V {
    type Output = V;
    #[inline(always)]
    fn neg(self) -> V {
        V(self.0.map(|a| -a))
    }
}

type State = [V; N_STATE];
type Outputs = [V; N_CHANNELS];

/// Designs laid out one per lane.
struct LaneDesigns {
    k: [V; N_CORNERS],
    c: [V; N_CORNERS],
    g: [V; N_CORNERS],
    k_seat: V,
    c_seat: V,
    r_x: V,
    r_y: V,
}

impl LaneDesigns {
    /// Packs up to LANES designs; empty lanes repeat the last design (their results are dropped).
    fn pack(designs: &[SuspensionDesign]) -> Self {
        assert!(!designs.is_empty() && designs.len() <= LANES);
        let lanes =
            |f: &dyn Fn(&SuspensionDesign) -> f64| V(std::array::from_fn(|l| f(&designs[l.min(designs.len() - 1)])));
        Self {
            k: std::array::from_fn(|i| lanes(&|d| d.k[i])),
            c: std::array::from_fn(|i| lanes(&|d| d.c[i])),
            g: std::array::from_fn(|i| lanes(&|d| d.g[i])),
            k_seat: lanes(&|d| d.k_seat),
            c_seat: lanes(&|d| d.c_seat),
            r_x: lanes(&|d| d.r_x),
            r_y: lanes(&|d| d.r_y),
        }
    }
}

const LAW_PASSIVE: u8 = 0;
const LAW_ACTIVE: u8 = 1;
const LAW_SEMI_ACTIVE: u8 = 2;

/// The equations of motion of model.md section 3, force by force, for every lane:
/// writes x' into `dx` and, when `OUT`, the output channels into `out`.
#[inline(always)]
fn rhs<const LAW: u8, const OUT: bool>(
    kc: &KernelConsts,
    d: &LaneDesigns,
    x: &State,
    road: &[f64; N_CORNERS],
    dx: &mut State,
    out: &mut Outputs,
) {
    const VEL: usize = N_DOF;
    let (z_c, z_s, theta, phi) = (x[dof::SEAT], x[dof::BODY], x[dof::PITCH], x[dof::ROLL]);
    let (v_c, v_s, omega_pitch, omega_roll) =
        (x[VEL + dof::SEAT], x[VEL + dof::BODY], x[VEL + dof::PITCH], x[VEL + dof::ROLL]);
    let mut corner_force = [V::ZERO; N_CORNERS];
    let mut power_in = V::ZERO;
    for i in 0..N_CORNERS {
        let w = dof::WHEELS[i];
        let z_corner = phi.mul_add_s(kc.beta[i], theta.mul_add_s(kc.alpha[i], z_s));
        let v_corner = omega_roll.mul_add_s(kc.beta[i], omega_pitch.mul_add_s(kc.alpha[i], v_s));
        let deflection = z_corner - x[w];
        let v_rel = v_corner - x[VEL + w];
        let spring_damper = d.k[i].mul_add(deflection, d.c[i] * v_rel);
        let actuator = match LAW {
            LAW_PASSIVE => V::ZERO,
            LAW_ACTIVE => d.g[i] * v_corner,
            // Redfield: the skyhook force only where it dissipates (F_a V_r > 0).
            _ => (d.g[i] * v_corner).where_product_positive(v_corner, v_rel),
        };
        let force = spring_damper + actuator;
        corner_force[i] = force;
        let tyre_deflection = x[w] - road[i];
        dx[VEL + w] = tyre_deflection.mul_add_s(-kc.k_tyre, force) * kc.inv_m_wheel;
        if OUT {
            out[channel::SUSPENSION[i]] = deflection;
            out[channel::TYRE[i]] = tyre_deflection;
            if LAW != LAW_PASSIVE {
                power_in = power_in.max(-(actuator * v_rel));
            }
        }
    }
    let z_seat_point = d.r_y.mul_add(phi, (-d.r_x).mul_add(theta, z_s));
    let v_seat_point = d.r_y.mul_add(omega_roll, (-d.r_x).mul_add(omega_pitch, v_s));
    let seat_force = d.k_seat.mul_add(z_c - z_seat_point, d.c_seat * (v_c - v_seat_point));
    let [f11, f12, f21, f22] = corner_force;
    let acc_seat = -seat_force * kc.inv_m_c;
    let acc_body = (seat_force - (f11 + f12 + f21 + f22)) * kc.inv_m_s;
    let moment = |lever: &[f64; N_CORNERS], seat: V| {
        f22.mul_add_s(lever[3], f21.mul_add_s(lever[2], f12.mul_add_s(lever[1], f11.mul_add_s(lever[0], seat))))
    };
    let acc_pitch = moment(&kc.lever_pitch, -(d.r_x * seat_force)) * kc.inv_i_sy;
    let acc_roll = moment(&kc.lever_roll, d.r_y * seat_force) * kc.inv_i_sx;
    dx[VEL + dof::SEAT] = acc_seat;
    dx[VEL + dof::BODY] = acc_body;
    dx[VEL + dof::PITCH] = acc_pitch;
    dx[VEL + dof::ROLL] = acc_roll;
    dx[..N_DOF].copy_from_slice(&x[VEL..]);
    if OUT {
        out[channel::SEAT_ACC] = acc_seat;
        out[channel::BODY_ACC] = acc_body;
        out[channel::PITCH_ACC] = acc_pitch;
        out[channel::ROLL] = phi;
        out[channel::PITCH] = theta;
        out[channel::ACTUATOR_POWER] = power_in;
    }
}

/// Receives the state and outputs at every grid point (a trace keeps lane 0).
trait Recorder {
    fn record(&mut self, k: usize, x: &State, out: &Outputs);
}

struct NoRecorder;
impl Recorder for NoRecorder {
    #[inline(always)]
    fn record(&mut self, _: usize, _: &State, _: &Outputs) {}
}

impl Recorder for (&mut Trace, f64) {
    fn record(&mut self, k: usize, x: &State, out: &Outputs) {
        self.0.t_s.push(k as f64 * self.1);
        self.0.channels.push(std::array::from_fn(|c| out[c].0[0]));
        self.0.states.push(std::array::from_fn(|s| x[s].0[0]));
    }
}

/// Views lane values as one flat array, so element-wise loops over whole states run over
/// contiguous memory (the compiler vectorises those directly instead of gathering).
#[inline(always)]
fn flat<const N: usize>(values: &[V; N]) -> &[f64] {
    // SAFETY: V is repr(transparent) over [f64; LANES], so [V; N] is N * LANES contiguous f64.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<f64>(), N * LANES) }
}

#[inline(always)]
fn flat_mut<const N: usize>(values: &mut [V; N]) -> &mut [f64] {
    // SAFETY: as in `flat`.
    unsafe { std::slice::from_raw_parts_mut(values.as_mut_ptr().cast::<f64>(), N * LANES) }
}

#[inline(always)]
fn update_peaks(peaks: &mut Outputs, out: &Outputs) {
    // Every channel but the last (actuator power) peaks in absolute value.
    let split = channel::ACTUATOR_POWER * LANES;
    let (peaks, out) = (flat_mut(peaks), flat(out));
    for (p, o) in peaks[..split].iter_mut().zip(&out[..split]) {
        *p = p.max(o.abs());
    }
    for (p, o) in peaks[split..].iter_mut().zip(&out[split..]) {
        *p = p.max(*o);
    }
}

/// x + h k, state by state.
#[inline(always)]
fn axpy(x: &State, h: f64, k: &State) -> State {
    let mut r = [V::ZERO; N_STATE];
    for ((r, x), k) in flat_mut(&mut r).iter_mut().zip(flat(x)).zip(flat(k)) {
        *r = h.mul_add(*k, *x);
    }
    r
}

/// The Wk filter's state and the comfort sums, lane by lane.
struct ComfortLanes {
    sections: [crate::comfort::Biquad; 4],
    z: [[V; 2]; 4],
    sums: [V; sums::COUNT],
}

impl ComfortLanes {
    fn new(dt_s: f64) -> Self {
        Self { sections: crate::comfort::wk_digital(dt_s), z: [[V::ZERO; 2]; 4], sums: [V::ZERO; sums::COUNT] }
    }

    /// Adds one grid point (same arithmetic as `comfort::filter`, lane by lane).
    #[inline(always)]
    fn add(&mut self, out: &Outputs) {
        let a = out[channel::SEAT_ACC];
        let mut y = a;
        for (s, z) in self.sections.iter().zip(self.z.iter_mut()) {
            let x = y;
            y = x * s.b[0] + z[0];
            z[0] = x * s.b[1] - y * s.a[0] + z[1];
            z[1] = x * s.b[2] - y * s.a[1];
        }
        let y2 = y * y;
        self.sums[sums::SEAT_ACC_SQ] = self.sums[sums::SEAT_ACC_SQ] + a * a;
        self.sums[sums::WEIGHTED_SQ] = self.sums[sums::WEIGHTED_SQ] + y2;
        self.sums[sums::WEIGHTED_4] = self.sums[sums::WEIGHTED_4] + y2 * y2;
        for (i, &c) in channel::TYRE.iter().enumerate() {
            let t = out[c];
            self.sums[sums::TYRE_SQ[i]] = self.sums[sums::TYRE_SQ[i]] + t * t;
        }
    }
}

/// RK4 over the whole grid for up to LANES designs; returns the peaks and sums per lane.
#[inline(always)]
fn rk4_lanes<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    x0: &State,
    rec: &mut R,
) -> (Outputs, [V; sums::COUNT]) {
    let h = prep.dt_s();
    let (h2, h6) = (0.5 * h, h / 6.0);
    let mut x = *x0;
    let (mut k1, mut k2, mut k3, mut k4) =
        ([V::ZERO; N_STATE], [V::ZERO; N_STATE], [V::ZERO; N_STATE], [V::ZERO; N_STATE]);
    let mut out = [V::ZERO; N_CHANNELS];
    let mut scratch = [V::ZERO; N_CHANNELS];
    let mut peaks = [V::ZERO; N_CHANNELS];
    let mut comfort = ComfortLanes::new(h);
    let road = &prep.road_half_steps;
    for k in 0..prep.n_steps {
        rhs::<LAW, true>(kc, d, &x, &road[2 * k], &mut k1, &mut out);
        update_peaks(&mut peaks, &out);
        if COMFORT {
            comfort.add(&out);
        }
        rec.record(k, &x, &out);
        rhs::<LAW, false>(kc, d, &axpy(&x, h2, &k1), &road[2 * k + 1], &mut k2, &mut scratch);
        rhs::<LAW, false>(kc, d, &axpy(&x, h2, &k2), &road[2 * k + 1], &mut k3, &mut scratch);
        rhs::<LAW, false>(kc, d, &axpy(&x, h, &k3), &road[2 * k + 2], &mut k4, &mut scratch);
        let (f1, f2, f3, f4) = (flat(&k1), flat(&k2), flat(&k3), flat(&k4));
        for (i, x) in flat_mut(&mut x).iter_mut().enumerate() {
            *x = h6.mul_add((f2[i] + f3[i]).mul_add(2.0, f1[i] + f4[i]), *x);
        }
    }
    rhs::<LAW, true>(kc, d, &x, &road[2 * prep.n_steps], &mut k1, &mut out);
    update_peaks(&mut peaks, &out);
    if COMFORT {
        comfort.add(&out);
    }
    rec.record(prep.n_steps, &x, &out);
    // A run that blew up reports NaN, never a plausible-looking peak.
    for l in 0..LANES {
        if !x.iter().all(|s| s.0[l].is_finite()) {
            for v in peaks.iter_mut().chain(comfort.sums.iter_mut()) {
                v.0[l] = f64::NAN;
            }
        }
    }
    (peaks, comfort.sums)
}

macro_rules! with_law {
    ($kind:expr, $comfort:expr, $f:ident, $($arg:expr),*) => {
        match ($kind, $comfort) {
            (SuspensionKind::Passive, false) => $f::<LAW_PASSIVE, false, _>($($arg),*),
            (SuspensionKind::Active, false) => $f::<LAW_ACTIVE, false, _>($($arg),*),
            (SuspensionKind::SemiActive, false) => $f::<LAW_SEMI_ACTIVE, false, _>($($arg),*),
            (SuspensionKind::Passive, true) => $f::<LAW_PASSIVE, true, _>($($arg),*),
            (SuspensionKind::Active, true) => $f::<LAW_ACTIVE, true, _>($($arg),*),
            (SuspensionKind::SemiActive, true) => $f::<LAW_SEMI_ACTIVE, true, _>($($arg),*),
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
fn rk4_lanes_avx512<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    x0: &State,
    rec: &mut R,
) -> (Outputs, [V; sums::COUNT]) {
    rk4_lanes::<LAW, COMFORT, R>(prep, kc, d, x0, rec)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rk4_lanes_avx2<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    x0: &State,
    rec: &mut R,
) -> (Outputs, [V; sums::COUNT]) {
    rk4_lanes::<LAW, COMFORT, R>(prep, kc, d, x0, rec)
}

fn rk4_portable<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    x0: &State,
    rec: &mut R,
) -> (Outputs, [V; sums::COUNT]) {
    rk4_lanes::<LAW, COMFORT, R>(prep, kc, d, x0, rec)
}

/// Picks the widest vector unit this CPU has. The arithmetic is the same in every variant (no
/// fused multiply-add is ever formed), so the results are bit-identical whichever runs.
fn rk4_dispatch<R: Recorder>(
    kind: SuspensionKind,
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    x0: &State,
    rec: &mut R,
) -> (Outputs, [V; sums::COUNT]) {
    let comfort = prep.comfort;
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
            // SAFETY: the features the function is compiled for were just detected.
            return unsafe { with_law!(kind, comfort, rk4_lanes_avx512, prep, kc, d, x0, rec) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { with_law!(kind, comfort, rk4_lanes_avx2, prep, kc, d, x0, rec) };
        }
    }
    with_law!(kind, comfort, rk4_portable, prep, kc, d, x0, rec)
}

fn lanes_from_state(x0: &[f64; N_STATE]) -> State {
    x0.map(V::splat)
}

/// Simulates many designs from rest; results in the order of `designs`.
///
/// Panics if `prep.scenario.sim.integrator` is `Exact` with the semi-active law; callers check
/// that combination with [`check_integrator`] when reading the configuration.
pub fn simulate_batch(prep: &PreparedScenario, kind: SuspensionKind, designs: &[SuspensionDesign]) -> Vec<Response> {
    match prep.scenario.sim.integrator {
        Integrator::Rk4 => {
            let kc = KernelConsts::new(&prep.scenario.vehicle);
            let x0 = [V::ZERO; N_STATE];
            let mut responses = Vec::with_capacity(designs.len());
            for chunk in designs.chunks(LANES) {
                let (peaks, sums) = rk4_dispatch(kind, prep, &kc, &LaneDesigns::pack(chunk), &x0, &mut NoRecorder);
                responses.extend((0..chunk.len()).map(|l| Response {
                    peaks: std::array::from_fn(|c| peaks[c].0[l]),
                    sums: prep.comfort.then(|| std::array::from_fn(|c| sums[c].0[l])),
                    samples: prep.n_steps + 1,
                    dt_s: prep.dt_s(),
                }));
            }
            responses
        }
        Integrator::Exact => designs.iter().map(|d| simulate_exact(prep, kind, d, &[0.0; N_STATE], None)).collect(),
    }
}

/// Refuses an integrator that cannot step the given law.
pub fn check_integrator(kind: SuspensionKind, integrator: Integrator) -> Result<(), String> {
    if kind == SuspensionKind::SemiActive && integrator == Integrator::Exact {
        return Err("the exact integrator needs a linear law; use rk4 for semi-active".into());
    }
    Ok(())
}

/// Simulates one design from the state `x0` and records its time histories.
pub fn simulate_traced(
    prep: &PreparedScenario,
    kind: SuspensionKind,
    design: &SuspensionDesign,
    x0: &[f64; N_STATE],
) -> (Response, Trace) {
    let mut trace = Trace::default();
    // A single traced design always gets every metric.
    let comfortable;
    let prep = if prep.comfort {
        prep
    } else {
        comfortable = PreparedScenario { comfort: true, ..prep.clone() };
        &comfortable
    };
    let response = match prep.scenario.sim.integrator {
        Integrator::Rk4 => {
            let kc = KernelConsts::new(&prep.scenario.vehicle);
            let (peaks, sums) = rk4_dispatch(
                kind,
                prep,
                &kc,
                &LaneDesigns::pack(std::slice::from_ref(design)),
                &lanes_from_state(x0),
                &mut (&mut trace, prep.dt_s()),
            );
            Response {
                peaks: std::array::from_fn(|c| peaks[c].0[0]),
                sums: Some(std::array::from_fn(|c| sums[c].0[0])),
                samples: prep.n_steps + 1,
                dt_s: prep.dt_s(),
            }
        }
        Integrator::Exact => simulate_exact(prep, kind, design, x0, Some(&mut trace)),
    };
    (response, trace)
}

/// Exact discretisation of a linear law: an independent path through the matrices of
/// [`FullCarModel`], used as the reference for the RK4 kernel.
fn simulate_exact(
    prep: &PreparedScenario,
    kind: SuspensionKind,
    design: &SuspensionDesign,
    x0: &[f64; N_STATE],
    mut trace: Option<&mut Trace>,
) -> Response {
    let model = FullCarModel::new(&prep.scenario.vehicle, design);
    let (a, b) = model.state_space(kind);
    let (phi, gamma_now, gamma_next) = discretise_first_order_hold(&a, &b, prep.dt_s());
    let damping = model.closed_loop_damping(kind);
    let mut x = Vec16::from_column_slice(x0);
    let mut peaks = [0.0f64; N_CHANNELS];
    let mut seat_acc = Vec::with_capacity(prep.n_steps + 1);
    let mut tyre_sq = [0.0f64; N_CORNERS];
    for k in 0..=prep.n_steps {
        let u = nalgebra::Vector4::from(prep.road_at_step(k));
        let q = x.fixed_rows::<N_DOF>(0).into_owned();
        let v = x.fixed_rows::<N_DOF>(N_DOF).into_owned();
        let forces = model.road_input * u - model.stiffness * q - damping * v;
        let acc = forces.component_div(&model.mass.diagonal());
        let mut out = [0.0; N_CHANNELS];
        out[channel::SEAT_ACC] = acc[dof::SEAT];
        out[channel::BODY_ACC] = acc[dof::BODY];
        out[channel::PITCH_ACC] = acc[dof::PITCH];
        out[channel::ROLL] = q[dof::ROLL];
        out[channel::PITCH] = q[dof::PITCH];
        let corner_z = model.corner_rows * q;
        let corner_v = model.corner_rows * v;
        for i in 0..N_CORNERS {
            let w = dof::WHEELS[i];
            out[channel::SUSPENSION[i]] = corner_z[i] - q[w];
            out[channel::TYRE[i]] = q[w] - u[i];
            let actuator = if kind == SuspensionKind::Active { model.gains[i] * corner_v[i] } else { 0.0 };
            out[channel::ACTUATOR_POWER] = out[channel::ACTUATOR_POWER].max(-actuator * (corner_v[i] - v[w]));
        }
        for c in 0..N_CHANNELS {
            let value = if c == channel::ACTUATOR_POWER { out[c] } else { out[c].abs() };
            peaks[c] = peaks[c].max(value);
        }
        seat_acc.push(out[channel::SEAT_ACC]);
        for (i, &c) in channel::TYRE.iter().enumerate() {
            tyre_sq[i] += out[c] * out[c];
        }
        if let Some(t) = trace.as_deref_mut() {
            t.t_s.push(k as f64 * prep.dt_s());
            t.channels.push(out);
            t.states.push(std::array::from_fn(|s| x[s]));
        }
        if k < prep.n_steps {
            let u_next = nalgebra::Vector4::from(prep.road_at_step(k + 1));
            x = phi * x + gamma_now * u + gamma_next * u_next;
        }
    }
    let weighted = crate::comfort::filter(&seat_acc, &crate::comfort::wk_digital(prep.dt_s()));
    let mut sums = [0.0; sums::COUNT];
    sums[sums::SEAT_ACC_SQ] = seat_acc.iter().map(|a| a * a).sum();
    sums[sums::WEIGHTED_SQ] = weighted.iter().map(|a| a * a).sum();
    sums[sums::WEIGHTED_4] = weighted.iter().map(|a| a.powi(4)).sum();
    for i in 0..N_CORNERS {
        sums[sums::TYRE_SQ[i]] = tyre_sq[i];
    }
    if !x.iter().all(|v| v.is_finite()) {
        peaks = [f64::NAN; N_CHANNELS];
        sums = [f64::NAN; sums::COUNT];
    }
    Response { peaks, sums: Some(sums), samples: prep.n_steps + 1, dt_s: prep.dt_s() }
}

/// x' of one design at state `x` with road heights `road`, through the simulator's own kernel
/// (for tests and for checking the kernel against the matrices of [`FullCarModel`]).
pub fn state_derivative(
    kind: SuspensionKind,
    vehicle: &VehicleParams,
    design: &SuspensionDesign,
    x: &[f64; N_STATE],
    road: &[f64; N_CORNERS],
) -> [f64; N_STATE] {
    let kc = KernelConsts::new(vehicle);
    let d = LaneDesigns::pack(std::slice::from_ref(design));
    let (mut dx, mut out) = ([V::ZERO; N_STATE], [V::ZERO; N_CHANNELS]);
    let x = lanes_from_state(x);
    match kind {
        SuspensionKind::Passive => rhs::<LAW_PASSIVE, false>(&kc, &d, &x, road, &mut dx, &mut out),
        SuspensionKind::Active => rhs::<LAW_ACTIVE, false>(&kc, &d, &x, road, &mut dx, &mut out),
        SuspensionKind::SemiActive => rhs::<LAW_SEMI_ACTIVE, false>(&kc, &d, &x, road, &mut dx, &mut out),
    }
    dx.map(|v| v.0[0])
}
