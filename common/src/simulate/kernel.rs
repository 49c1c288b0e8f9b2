//! The RK4 kernel: the equations of motion of model.md section 3, force by force, for up to
//! [`LANES`] designs at once, with the output channels, peaks and comfort sums recorded on the
//! grid, and the choice of the widest vector unit the CPU has.

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{N_DOF, N_STATE, dof};
use crate::vehicle::{N_CORNERS, VehicleParams};

use super::cpu::SimdVariant;
use super::dense::{Ring, proven_lanes};
use super::lanes::{Mask, V, flat, flat_mut};
use super::{LANES, N_CHANNELS, PreparedScenario, Response, Trace, channel, sums};

/// Vehicle constants the kernel needs, with reciprocals precomputed.
pub(super) struct KernelConsts {
    pub(super) alpha: [f64; N_CORNERS],
    pub(super) beta: [f64; N_CORNERS],
    pub(super) lever_pitch: [f64; N_CORNERS],
    pub(super) lever_roll: [f64; N_CORNERS],
    pub(super) k_tyre: f64,
    pub(super) inv_m_c: f64,
    pub(super) inv_m_s: f64,
    pub(super) inv_i_sy: f64,
    pub(super) inv_i_sx: f64,
    pub(super) inv_m_wheel: f64,
}

impl KernelConsts {
    pub(super) fn new(v: &VehicleParams) -> Self {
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

pub(super) type State = [V; N_STATE];
pub(super) type Outputs = [V; N_CHANNELS];

/// Designs laid out one per lane.
pub(super) struct LaneDesigns {
    pub(super) k: [V; N_CORNERS],
    pub(super) c: [V; N_CORNERS],
    pub(super) g: [V; N_CORNERS],
    pub(super) k_seat: V,
    pub(super) c_seat: V,
    pub(super) r_x: V,
    pub(super) r_y: V,
}

impl LaneDesigns {
    /// Packs up to LANES designs; empty lanes repeat the last design (their results are dropped).
    pub(super) fn pack(designs: &[SuspensionDesign]) -> Self {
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

pub(super) const LAW_PASSIVE: u8 = 0;
pub(super) const LAW_ACTIVE: u8 = 1;
pub(super) const LAW_SEMI_ACTIVE: u8 = 2;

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
    let acc_pitch = moment(&corner_force, &kc.lever_pitch, -(d.r_x * seat_force)) * kc.inv_i_sy;
    let acc_roll = moment(&corner_force, &kc.lever_roll, d.r_y * seat_force) * kc.inv_i_sx;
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

/// The generalised moment of the corner forces about one axis, plus the seat's share. A function
/// marked inline, not a closure: a closure is a function of its own that the compiler may leave
/// outside the vector-unit build, and then its fused multiply-adds run one lane at a time through
/// libm (seen in an experiment with 16 lanes, where that took two thirds of the kernel's time).
#[inline(always)]
pub(super) fn moment(corner_force: &[V; N_CORNERS], lever: &[f64; N_CORNERS], seat: V) -> V {
    let [f11, f12, f21, f22] = *corner_force;
    f22.mul_add_s(lever[3], f21.mul_add_s(lever[2], f12.mul_add_s(lever[1], f11.mul_add_s(lever[0], seat))))
}

/// Receives the state and outputs at every grid point (a trace keeps lane 0).
pub(super) trait Recorder {
    fn record(&mut self, k: usize, x: &State, out: &Outputs);
}

pub(super) struct NoRecorder;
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

/// What a kernel returns per lane: peaks, comfort sums, and the bracketed peaks that kept their
/// sampled value (see `dense`).
pub(super) struct LaneResults {
    pub(super) peaks: Outputs,
    pub(super) sums: [V; sums::COUNT],
    pub(super) fallbacks: V,
}

/// What a kernel keeps of the grid: each point's outputs into the peaks (refined between samples
/// by `dense`), the comfort sums and the recorder, the same in both integrators.
pub(super) struct GridRecord<'p, 'r, R: Recorder> {
    ring: Ring,
    peaks: Outputs,
    comfort: ComfortLanes,
    prep: &'p PreparedScenario,
    rec: &'r mut R,
}

impl<'p, 'r, R: Recorder> GridRecord<'p, 'r, R> {
    /// `proven`: the lanes whose step resolves their dynamics, where peaks are refined.
    #[inline(always)]
    pub(super) fn new(prep: &'p PreparedScenario, rec: &'r mut R, proven: Mask) -> Self {
        Self {
            ring: Ring::new(proven),
            peaks: [V::ZERO; N_CHANNELS],
            comfort: ComfortLanes::new(prep.dt_s()),
            prep,
            rec,
        }
    }

    /// The first grid points a simulation from rest skips: exactly at rest, every output exactly
    /// zero, so only a trace sees them (the ring starts as such points).
    #[inline(always)]
    pub(super) fn at_rest(&mut self, steps: std::ops::Range<usize>, x: &State) {
        let zero = [V::ZERO; N_CHANNELS];
        for k in steps {
            self.rec.record(k, x, &zero);
        }
    }

    /// Grid point k at state x: its outputs into the peaks, the sums and the recorder; the peak
    /// of point k - 1 refined if it is bracketed. Returns x' at the point.
    #[inline(always)]
    pub(super) fn sample<const LAW: u8, const COMFORT: bool>(
        &mut self,
        kc: &KernelConsts,
        d: &LaneDesigns,
        k: usize,
        x: &State,
        road: &[f64; N_CORNERS],
    ) -> &State {
        let slot = k % 3;
        self.ring.xs[slot] = *x;
        rhs::<LAW, true>(kc, d, x, road, &mut self.ring.dxs[slot], &mut self.ring.outs[slot]);
        let bracketed = self.ring.update_peaks(&mut self.peaks, k);
        if COMFORT {
            self.comfort.add(&self.ring.outs[slot]);
        }
        self.rec.record(k, x, &self.ring.outs[slot]);
        if bracketed && k >= 2 && self.prep.dense_peaks {
            self.ring.refine::<LAW>(kc, d, &mut self.peaks, k - 1, self.prep);
        }
        &self.ring.dxs[slot]
    }

    /// The results per lane; a lane that blew up (`failed`) reports NaN, never a plausible-looking
    /// peak.
    #[inline(always)]
    pub(super) fn finish(mut self, failed: impl Fn(usize) -> bool) -> LaneResults {
        for l in (0..LANES).filter(|&l| failed(l)) {
            for v in self.peaks.iter_mut().chain(self.comfort.sums.iter_mut()) {
                v.0[l] = f64::NAN;
            }
        }
        LaneResults { peaks: self.peaks, sums: self.comfort.sums, fallbacks: self.ring.fallbacks }
    }
}

/// RK4 over the whole grid for up to LANES designs; returns the peaks and sums per lane.
#[inline(always)]
fn rk4_lanes<const LAW: u8, const COMFORT: bool, R: Recorder>(
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    proven: &Mask,
    x0: &State,
    rec: &mut R,
) -> LaneResults {
    let h = prep.dt_s();
    let (h2, h6) = (0.5 * h, h / 6.0);
    let mut x = *x0;
    let (mut k2, mut k3, mut k4) = ([V::ZERO; N_STATE], [V::ZERO; N_STATE], [V::ZERO; N_STATE]);
    let mut scratch = [V::ZERO; N_CHANNELS];
    let mut grid = GridRecord::new(prep, rec, *proven);
    let road = &prep.road_half_steps;
    // From exact rest on a road still flat the car stays exactly at rest, every output exactly
    // zero (peaks, filter and sums unchanged): those steps are skipped, bit for bit.
    let at_rest = flat(x0).iter().all(|s| s.to_bits() == 0);
    let first = if at_rest { prep.quiet_lead_in_steps() } else { 0 };
    grid.at_rest(0..first, &x);
    for k in first..prep.n_steps {
        let k1 = grid.sample::<LAW, COMFORT>(kc, d, k, &x, &road[2 * k]);
        rhs::<LAW, false>(kc, d, &axpy(&x, h2, k1), &road[2 * k + 1], &mut k2, &mut scratch);
        rhs::<LAW, false>(kc, d, &axpy(&x, h2, &k2), &road[2 * k + 1], &mut k3, &mut scratch);
        rhs::<LAW, false>(kc, d, &axpy(&x, h, &k3), &road[2 * k + 2], &mut k4, &mut scratch);
        let (f1, f2, f3, f4) = (flat(k1), flat(&k2), flat(&k3), flat(&k4));
        for (i, x) in flat_mut(&mut x).iter_mut().enumerate() {
            *x = h6.mul_add((f2[i] + f3[i]).mul_add(2.0, f1[i] + f4[i]), *x);
        }
    }
    grid.sample::<LAW, COMFORT>(kc, d, prep.n_steps, &x, &road[2 * prep.n_steps]);
    grid.finish(|l| !x.iter().all(|s| s.0[l].is_finite()))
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

/// Defines a kernel's three builds, each calling `$kernel`: `$avx512` and `$avx2` with those
/// vector units enabled (so that the lane loops inlined into them become their instructions), and
/// `$portable` for any CPU.
macro_rules! vector_unit_builds {
    ($kernel:ident => $avx512:ident, $avx2:ident, $portable:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
        fn $avx512<const LAW: u8, const COMFORT: bool, R: Recorder>($($arg: $ty),*) -> LaneResults {
            $kernel::<LAW, COMFORT, R>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn $avx2<const LAW: u8, const COMFORT: bool, R: Recorder>($($arg: $ty),*) -> LaneResults {
            $kernel::<LAW, COMFORT, R>($($arg),*)
        }

        fn $portable<const LAW: u8, const COMFORT: bool, R: Recorder>($($arg: $ty),*) -> LaneResults {
            $kernel::<LAW, COMFORT, R>($($arg),*)
        }
    };
}
pub(super) use vector_unit_builds;

vector_unit_builds!(rk4_lanes => rk4_lanes_avx512, rk4_lanes_avx2, rk4_portable,
    (prep: &PreparedScenario, kc: &KernelConsts, d: &LaneDesigns, proven: &Mask, x0: &State, rec: &mut R));

/// Simulates `designs` [`LANES`] at a time, one run of `batch` per chunk; results in the order of
/// `designs` (a chunk's empty lanes are dropped).
pub(super) fn by_batches(
    prep: &PreparedScenario,
    designs: &[SuspensionDesign],
    mut batch: impl FnMut(&[SuspensionDesign]) -> LaneResults,
) -> Vec<Response> {
    let mut responses = Vec::with_capacity(designs.len());
    for chunk in designs.chunks(LANES) {
        let results = batch(chunk);
        responses.extend((0..chunk.len()).map(|l| lane_response(prep, &results, l, prep.comfort)));
    }
    responses
}

/// Lane `l`'s response from a kernel's per-lane results.
pub(super) fn lane_response(prep: &PreparedScenario, results: &LaneResults, l: usize, with_sums: bool) -> Response {
    Response {
        peaks: std::array::from_fn(|c| results.peaks[c].0[l]),
        sums: with_sums.then(|| std::array::from_fn(|c| results.sums[c].0[l])),
        samples: prep.n_steps + 1,
        dt_s: prep.dt_s(),
        peak_fallbacks: results.fallbacks.0[l] as u32,
    }
}

/// Runs the kernel built for this thread's vector unit ([`super::cpu::current`]: the widest the CPU
/// has, unless forced). The arithmetic is the same in every variant (every product is fused
/// exactly where the source says `mul_add`, and nowhere else), so the results are bit-identical
/// whichever runs.
fn rk4_dispatch<R: Recorder>(
    kind: SuspensionKind,
    prep: &PreparedScenario,
    kc: &KernelConsts,
    d: &LaneDesigns,
    proven: &Mask,
    x0: &State,
    rec: &mut R,
) -> LaneResults {
    let comfort = prep.comfort;
    match super::cpu::current() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a variant is only selected or forced once its features were detected.
        SimdVariant::Avx512 => unsafe { with_law!(kind, comfort, rk4_lanes_avx512, prep, kc, d, proven, x0, rec) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdVariant::Avx2 => unsafe { with_law!(kind, comfort, rk4_lanes_avx2, prep, kc, d, proven, x0, rec) },
        _ => with_law!(kind, comfort, rk4_portable, prep, kc, d, proven, x0, rec),
    }
}

fn lanes_from_state(x0: &[f64; N_STATE]) -> State {
    x0.map(V::splat)
}

/// Simulates many designs from rest, [`LANES`] at a time; results in the order of `designs`.
pub(super) fn simulate(prep: &PreparedScenario, kind: SuspensionKind, designs: &[SuspensionDesign]) -> Vec<Response> {
    let kc = KernelConsts::new(&prep.scenario.vehicle);
    let x0 = [V::ZERO; N_STATE];
    let (vehicle, h) = (&prep.scenario.vehicle, prep.dt_s());
    by_batches(prep, designs, |chunk| {
        let proven = proven_lanes(vehicle, kind, chunk, h);
        rk4_dispatch(kind, prep, &kc, &LaneDesigns::pack(chunk), &proven, &x0, &mut NoRecorder)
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
    let proven = proven_lanes(&prep.scenario.vehicle, kind, designs, prep.dt_s());
    let d = LaneDesigns::pack(designs);
    let results = rk4_dispatch(kind, prep, &kc, &d, &proven, &lanes_from_state(x0), &mut (trace, prep.dt_s()));
    lane_response(prep, &results, 0, true)
}

/// x' of one design, through the kernel's right-hand side.
pub(super) fn derivative(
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
