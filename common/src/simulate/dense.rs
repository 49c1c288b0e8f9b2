//! Dense output for the peaks. A peak is the largest |y| of an output channel (the largest y for
//! actuator power). Between two grid samples y follows the interpolant the integrator implies: a
//! cubic Hermite through the two samples and their time derivatives, the derivatives from the
//! same force-by-force equations as the outputs (RK4: at its own states; the exact path: at its
//! exact states), the road's slope from the parabola both integrators see over each step. A sampled
//! peak is off by O(h^2); the cubic's peak by O(h^4).
//!
//! Cost: the refinement runs only where a sample raised a channel's running peak and the next
//! sample did not (the sample is then bracketed by smaller neighbours); the test is a compare per
//! channel and step, the derivatives are computed only for the three samples around such a peak.
//!
//! Safeguards, each keeping the sampled peak and counting it (`Response::peak_fallbacks`):
//! - a step that does not resolve the design's fastest dynamics (the balanced norm of A h above
//!   [`DENSE_MAX_SCALED_NORM`]; the interpolant's error is then unproven);
//! - a cubic that peaks higher above its sample than the larger drop to a neighbour (a smooth peak
//!   rises at most a quarter of that; more means a jump between samples, as the semi-active law
//!   makes), or a cubic that is not a number.
//!
//! Every operation is lane-wise and fused only where written, so a design's bits do not depend on
//! its lane, its batch or the vector unit; whether a step refines depends on the other lanes,
//! what it writes into a lane only on that lane.

use crate::design::{SuspensionDesign, SuspensionKind};
use crate::model::{FullCarModel, Mat8, N_DOF, N_STATE, dof};
use crate::vehicle::{N_CORNERS, VehicleParams};

use super::kernel::{KernelConsts, LAW_ACTIVE, LAW_PASSIVE, LaneDesigns, Outputs, State, moment};
use super::lanes::{Mask, V, flat, flat_mut};
use super::{LANES, N_CHANNELS, PreparedScenario, channel};

/// Largest balanced norm of A h (see `linear::scaled_norm`) at which the interpolant is trusted.
/// It bounds |lambda h| of every mode; at 2 the cubic Hermite is still far inside RK4's stability
/// region, and every design of the default bounds stays below it up to dt = 3 ms.
pub(super) const DENSE_MAX_SCALED_NORM: f64 = 2.0;

/// Channel values per lane, flat: channel c of lane l at c * LANES + l.
const FLAT: usize = N_CHANNELS * LANES;

/// Whether a step of `h` resolves the design's dynamics under `kind` (both linear laws for the
/// semi-active one, which switches between them).
pub(super) fn is_proven(model: &FullCarModel, kind: SuspensionKind, h: f64) -> bool {
    let laws: &[SuspensionKind] = match kind {
        SuspensionKind::SemiActive => &[SuspensionKind::Passive, SuspensionKind::Active],
        _ => std::slice::from_ref(&kind),
    };
    laws.iter().all(|&law| norm_is_small(model, &model.closed_loop_damping(law), h))
}

/// The dense-output test of one closed loop.
pub(super) fn norm_is_small(model: &FullCarModel, damping: &Mat8, h: f64) -> bool {
    super::linear::scaled_norm(model, damping) * h <= DENSE_MAX_SCALED_NORM
}

/// [`is_proven`] for up to [`LANES`] designs (empty lanes repeat the last one).
pub(super) fn proven_lanes(
    vehicle: &VehicleParams,
    kind: SuspensionKind,
    designs: &[SuspensionDesign],
    h: f64,
) -> Mask {
    std::array::from_fn(|l| is_proven(&FullCarModel::new(vehicle, &designs[l.min(designs.len() - 1)]), kind, h))
}

/// The time derivative of every output channel at a sample with state `x` and derivative `dx`,
/// force by force as in the kernel's right-hand side. Tyre deflections leave out the road's slope
/// (the caller subtracts it per step); the semi-active actuator keeps the branch it has at `x`.
#[inline(always)]
pub(super) fn rates<const LAW: u8>(kc: &KernelConsts, d: &LaneDesigns, x: &State, dx: &State) -> Outputs {
    const VEL: usize = N_DOF;
    let (v_c, v_s, w_pitch, w_roll) = (x[VEL + dof::SEAT], x[VEL + dof::BODY], x[VEL + dof::PITCH], x[VEL + dof::ROLL]);
    let (a_c, a_s, a_pitch, a_roll) =
        (dx[VEL + dof::SEAT], dx[VEL + dof::BODY], dx[VEL + dof::PITCH], dx[VEL + dof::ROLL]);
    let mut r = [V::ZERO; N_CHANNELS];
    let mut force_rate = [V::ZERO; N_CORNERS];
    let (mut power, mut power_rate) = (V::ZERO, V::ZERO);
    for i in 0..N_CORNERS {
        let w = dof::WHEELS[i];
        let v_corner = w_roll.mul_add_s(kc.beta[i], w_pitch.mul_add_s(kc.alpha[i], v_s));
        let a_corner = a_roll.mul_add_s(kc.beta[i], a_pitch.mul_add_s(kc.alpha[i], a_s));
        let v_rel = v_corner - x[VEL + w];
        let a_rel = a_corner - dx[VEL + w];
        let (actuator, actuator_rate) = match LAW {
            LAW_PASSIVE => (V::ZERO, V::ZERO),
            LAW_ACTIVE => (d.g[i] * v_corner, d.g[i] * a_corner),
            _ => {
                let on = v_corner.test(v_rel, |a, b| a * b > 0.0);
                (V::select(on, d.g[i] * v_corner, V::ZERO), V::select(on, d.g[i] * a_corner, V::ZERO))
            }
        };
        force_rate[i] = d.k[i].mul_add(v_rel, d.c[i] * a_rel) + actuator_rate;
        r[channel::SUSPENSION[i]] = v_rel;
        r[channel::TYRE[i]] = x[VEL + w];
        if LAW != LAW_PASSIVE {
            // The channel is the largest power of the four (or 0): its rate is that corner's.
            let p = -(actuator * v_rel);
            let p_rate = -actuator_rate.mul_add(v_rel, actuator * a_rel);
            let higher = p.test(power, |p, q| p > q);
            power = V::select(higher, p, power);
            power_rate = V::select(higher, p_rate, power_rate);
        }
    }
    let v_seat_point = d.r_y.mul_add(w_roll, (-d.r_x).mul_add(w_pitch, v_s));
    let a_seat_point = d.r_y.mul_add(a_roll, (-d.r_x).mul_add(a_pitch, a_s));
    let seat_rate = d.k_seat.mul_add(v_c - v_seat_point, d.c_seat * (a_c - a_seat_point));
    let [f11, f12, f21, f22] = force_rate;
    r[channel::SEAT_ACC] = -seat_rate * kc.inv_m_c;
    r[channel::BODY_ACC] = (seat_rate - (f11 + f12 + f21 + f22)) * kc.inv_m_s;
    r[channel::PITCH_ACC] = moment(&force_rate, &kc.lever_pitch, -(d.r_x * seat_rate)) * kc.inv_i_sy;
    r[channel::ROLL] = w_roll;
    r[channel::PITCH] = w_pitch;
    r[channel::ACTUATOR_POWER] = power_rate;
    r
}

/// The cubic Hermite on τ in [0, 1] through values p0, p1 with slopes m0, m1 (d/dτ, that is the
/// time derivative times the step): its value at its local maximum, and the lanes where that
/// maximum lies strictly inside (0, 1).
#[inline(always)]
pub(super) fn interval_peak(p0: V, m0: V, p1: V, m1: V) -> (V, Mask) {
    // H(τ) = p0 + c τ + b τ² + a τ³; H'(τ) = c + 2b τ + 3a τ².
    let c = m0;
    let b = (p1 - p0) * 3.0 - m0 * 2.0 - m1;
    let a = (p0 - p1) * 2.0 + m0 + m1;
    let root = (b * b - a * c * 3.0).sqrt();
    // The root where H'' < 0, (-b - root) / 3a, in the form that does not cancel (and holds for a = 0).
    let negative_b = b.test(V::ZERO, |b, _| b < 0.0);
    let tau = V::select(negative_b, c / (root - b), (-b - root) / (a * 3.0));
    // NaN (no real root, or 0 / 0) is not inside.
    let inside = tau.test(V::ZERO, |t, _| t > 0.0 && t < 1.0);
    (a.mul_add(tau, b).mul_add(tau, c).mul_add(tau, p0), inside)
}

/// The peak of a bracketed sample z[1] (z[0] < z[1] >= z[2], |y| signed so the peak is positive),
/// from the cubics on the step before it (slopes `left`, at z[0] and z[1]) and after it (`right`,
/// at z[1] and z[2]): the larger interior maximum, at least z[1]; and the lanes where a cubic
/// peaked implausibly high (then z[1], and the caller counts it).
#[inline(always)]
pub(super) fn bracket_peak(z: [V; 3], left: [V; 2], right: [V; 2]) -> (V, Mask) {
    let bound = z[1] + (z[1] - z[0]).max(z[1] - z[2]);
    let (value_left, inside_left) = interval_peak(z[0], left[0], z[1], left[1]);
    let (value_right, inside_right) = interval_peak(z[1], right[0], z[2], right[1]);
    let fits_left = value_left.test(bound, |v, b| v <= b);
    let fits_right = value_right.test(bound, |v, b| v <= b);
    let mut best = z[1];
    let mut rejected = [false; LANES];
    for l in 0..LANES {
        if inside_left[l] {
            if fits_left[l] {
                best.0[l] = best.0[l].max(value_left.0[l]);
            } else {
                rejected[l] = true;
            }
        }
        if inside_right[l] {
            if fits_right[l] {
                best.0[l] = best.0[l].max(value_right.0[l]);
            } else {
                rejected[l] = true;
            }
        }
    }
    (V::select(rejected, z[1], best), rejected)
}

/// The road's slope at both ends of step k (from t_k to t_k + h) under one corner, as both
/// integrators see the road: the parabola through its samples at both ends and the middle.
#[inline(always)]
pub(super) fn road_slopes(road_half_steps: &[[f64; N_CORNERS]], k: usize, corner: usize, h: f64) -> [f64; 2] {
    let (u0, u_half, u1) =
        (road_half_steps[2 * k][corner], road_half_steps[2 * k + 1][corner], road_half_steps[2 * k + 2][corner]);
    [(4.0 * u_half - 3.0 * u0 - u1) / h, (3.0 * u1 - 4.0 * u_half + u0) / h]
}

/// The corner whose tyre deflection channel `c` is, if it is one.
pub(super) fn tyre_corner(c: usize) -> Option<usize> {
    channel::TYRE.iter().position(|&t| t == c)
}

/// The last three grid samples (slot k % 3: state, derivative, outputs, and their rates once
/// computed), which channels raised their running peak at each of the last two, and the count
/// of refinements that kept the sampled peak.
pub(super) struct Ring {
    pub(super) xs: [State; 3],
    pub(super) dxs: [State; 3],
    pub(super) outs: [Outputs; 3],
    rates: [Outputs; 3],
    /// The sample whose rates each slot holds.
    rated: [usize; 3],
    /// Whether sample k raised channel c's peak in lane l, at [k % 2][c * LANES + l].
    grew: [[bool; FLAT]; 2],
    proven: Mask,
    pub(super) fallbacks: V,
}

impl Ring {
    /// Slots start as exact rest: what a simulation from rest skips would have written.
    pub(super) fn new(proven: Mask) -> Self {
        Self {
            xs: [[V::ZERO; N_STATE]; 3],
            dxs: [[V::ZERO; N_STATE]; 3],
            outs: [[V::ZERO; N_CHANNELS]; 3],
            rates: [[V::ZERO; N_CHANNELS]; 3],
            rated: [usize::MAX; 3],
            grew: [[false; FLAT]; 2],
            proven,
            fallbacks: V::ZERO,
        }
    }

    /// Takes sample k's outputs (in slot k % 3) into the peaks; whether some channel raised its
    /// peak at sample k - 1 and not at k (sample k - 1 is then bracketed: refine it).
    #[inline(always)]
    pub(super) fn update_peaks(&mut self, peaks: &mut Outputs, k: usize) -> bool {
        let [even, odd] = &mut self.grew;
        let (now, before) = if k.is_multiple_of(2) { (even, &*odd) } else { (odd, &*even) };
        let (peaks, out) = (flat_mut(peaks), flat(&self.outs[k % 3]));
        // Every channel but the last (actuator power) peaks in absolute value.
        let split = channel::ACTUATOR_POWER * LANES;
        let mut fell = false;
        for i in 0..split {
            let z = out[i].abs();
            let grew = z > peaks[i];
            fell |= before[i] & !grew;
            now[i] = grew;
            peaks[i] = peaks[i].max(z);
        }
        for i in split..FLAT {
            let z = out[i];
            let grew = z > peaks[i];
            fell |= before[i] & !grew;
            now[i] = grew;
            peaks[i] = peaks[i].max(z);
        }
        fell
    }

    /// Refines the peaks of sample m (bracketed by m - 1 and m + 1, all three in the ring) in the
    /// lanes and channels where it raised the peak and m + 1 did not.
    #[inline(always)]
    pub(super) fn refine<const LAW: u8>(
        &mut self,
        kc: &KernelConsts,
        d: &LaneDesigns,
        peaks: &mut Outputs,
        m: usize,
        prep: &PreparedScenario,
    ) {
        let slots = [(m - 1) % 3, m % 3, (m + 1) % 3];
        for (j, &s) in slots.iter().enumerate() {
            let sample = m - 1 + j;
            if self.rated[s] != sample {
                self.rates[s] = rates::<LAW>(kc, d, &self.xs[s], &self.dxs[s]);
                self.rated[s] = sample;
            }
        }
        let h = prep.dt_s();
        let (at_m, at_next) = (&self.grew[m % 2], &self.grew[(m + 1) % 2]);
        for c in 0..N_CHANNELS {
            let fell: Mask = std::array::from_fn(|l| at_m[c * LANES + l] && !at_next[c * LANES + l]);
            if !fell.iter().any(|&f| f) {
                continue;
            }
            let y = slots.map(|s| self.outs[s][c]);
            let rate = slots.map(|s| self.rates[s][c]);
            let (mut left, mut right) = ([rate[0], rate[1]], [rate[1], rate[2]]);
            if let Some(corner) = tyre_corner(c) {
                let before = road_slopes(&prep.road_half_steps, m - 1, corner, h);
                let after = road_slopes(&prep.road_half_steps, m, corner, h);
                left = [left[0] - before[0], left[1] - before[1]];
                right = [right[0] - after[0], right[1] - after[1]];
            }
            // Signed so that the peak is positive: |y| near a sample of either sign.
            let sign = if c == channel::ACTUATOR_POWER {
                V::splat(1.0)
            } else {
                V(std::array::from_fn(|l| 1.0f64.copysign(y[1].0[l])))
            };
            let step = sign * h;
            let (best, rejected) = bracket_peak(y.map(|v| v * sign), left.map(|r| r * step), right.map(|r| r * step));
            for l in 0..LANES {
                if !fell[l] {
                    continue;
                }
                if self.proven[l] && !rejected[l] {
                    peaks[c].0[l] = peaks[c].0[l].max(best.0[l]);
                } else {
                    self.fallbacks.0[l] += 1.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y = cos(ω (t - t0)) sampled at -h, 0, h: the cubic's peak is within O((ωh)^4) of 1.
    #[test]
    fn the_cubic_finds_a_smooth_peak_between_samples() {
        let (omega, h) = (2.0 * std::f64::consts::PI * 11.0, 2e-3);
        for t0 in [-0.9e-3, -0.3e-3, 0.0, 0.4e-3, 0.99e-3] {
            let t = [-h, 0.0, h];
            let z = t.map(|t| V::splat((omega * (t - t0)).cos()));
            let slope = t.map(|t| V::splat(-omega * (omega * (t - t0)).sin() * h));
            let (peak, rejected) = bracket_peak(z, [slope[0], slope[1]], [slope[1], slope[2]]);
            assert!(!rejected[0]);
            let sampled_error = 1.0 - z[1].0[0];
            let error = (1.0 - peak.0[0]).abs();
            assert!(error < 2e-6, "t0 {t0}: peak {} (sampled {})", peak.0[0], z[1].0[0]);
            assert!(t0 == 0.0 || error < sampled_error / 50.0, "t0 {t0}: {error:e} vs sampled {sampled_error:e}");
        }
    }

    #[test]
    fn a_jump_between_samples_keeps_the_sampled_peak_and_says_so() {
        // The samples say the top is at z[1]; slopes that claim a steep rise after it would put a
        // peak far above what the drop to the neighbours allows.
        let z = [V::splat(0.9), V::splat(1.0), V::splat(0.95)];
        let (peak, rejected) = bracket_peak(z, [V::splat(0.1), V::splat(0.0)], [V::splat(5.0), V::splat(-5.0)]);
        assert!(rejected[0]);
        assert_eq!(peak.0[0], 1.0);
        // NaN slopes: no peak inside, the sample stands.
        let (peak, _) = bracket_peak(z, [V::splat(f64::NAN); 2], [V::splat(f64::NAN); 2]);
        assert_eq!(peak.0[0], 1.0);
    }
}
