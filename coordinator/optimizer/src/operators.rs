//! Variation operators with bounds: simulated binary crossover (Deb & Agrawal 1995) and
//! polynomial mutation (Deb & Goyal 1996), in the bounded forms of Deb's NSGA-II code and pymoo.
//! Powers are computed portably ([`Power`]) so that children are the same bits everywhere.

use super::random::RandomStream;

/// x^y for a fixed exponent y and x >= 0, the same bits on every platform: integer exponents
/// (eta + 1 for the usual integer distribution indices) by repeated squaring, roots 1/2^k by
/// square roots, others as exp(y ln x), all in plain IEEE or `libm` arithmetic. The exponent is
/// classified once, when the operator starts, not at every power.
#[derive(Clone, Copy, Debug)]
enum Power {
    Integer(i32),
    Root2k(u32),
    General(f64),
}

impl Power {
    fn new(y: f64) -> Self {
        if y == y.trunc() && y.abs() <= 64.0 {
            return Power::Integer(y as i32);
        }
        let inverse = 1.0 / y;
        if inverse == inverse.trunc() && (1.0..=64.0).contains(&inverse) && (inverse as u32).is_power_of_two() {
            return Power::Root2k((inverse as u32).trailing_zeros());
        }
        Power::General(y)
    }

    #[inline]
    fn of(self, x: f64) -> f64 {
        match self {
            Power::Integer(e) => {
                let (mut base, mut n, mut result) = (x, e.unsigned_abs(), 1.0);
                while n > 0 {
                    if n & 1 == 1 {
                        result *= base;
                    }
                    base *= base;
                    n >>= 1;
                }
                if e < 0 { 1.0 / result } else { result }
            }
            Power::Root2k(k) => (0..k).fold(x, |r, _| r.sqrt()),
            Power::General(y) => libm::exp(y * libm::log(x)),
        }
    }
}

/// Simulated binary crossover.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulatedBinaryCrossover {
    /// Distribution index eta_c: larger keeps children closer to their parents. Default 15.
    pub eta: f64,
    /// Probability that a pair of parents is crossed at all. Default 0.9.
    pub probability: f64,
    /// Probability that one variable of a crossed pair is recombined. Default 0.5.
    pub variable_probability: f64,
}

#[cfg(test)]
mod tests {
    use super::Power;

    #[test]
    fn portable_pow_agrees_with_pow() {
        for x in [0.0, 1e-300, 0.3, 0.999, 1.0, 1.7, 123.4] {
            for y in [16.0, 21.0, -16.0, 1.0 / 16.0, 1.0 / 21.0, 0.5, 2.5] {
                let (ours, reference) = (Power::new(y).of(x), x.powf(y));
                assert!(
                    ours == reference || (ours - reference).abs() <= 1e-14 * reference.abs(),
                    "{x}^{y}: {ours} vs {reference}"
                );
            }
        }
    }
}

impl Default for SimulatedBinaryCrossover {
    fn default() -> Self {
        Self { eta: 15.0, probability: 0.9, variable_probability: 0.5 }
    }
}

impl SimulatedBinaryCrossover {
    /// Two children of two parents, within `bounds`.
    pub fn cross(&self, a: &[f64], b: &[f64], bounds: &[(f64, f64)], rng: &mut RandomStream) -> (Vec<f64>, Vec<f64>) {
        let (mut c1, mut c2) = (a.to_vec(), b.to_vec());
        if !rng.chance(self.probability) {
            return (c1, c2);
        }
        let (spread, root) = (Power::new(-(self.eta + 1.0)), Power::new(1.0 / (self.eta + 1.0)));
        for (i, &(lo, hi)) in bounds.iter().enumerate() {
            if !rng.chance(self.variable_probability) {
                continue;
            }
            let (y1, y2) = if a[i] < b[i] { (a[i], b[i]) } else { (b[i], a[i]) };
            let delta = y2 - y1;
            if delta <= 1e-14 || lo == hi {
                continue;
            }
            let u = rng.unit();
            // The spread factor, shrunk near each bound so that children stay inside (Deb's bounded SBX).
            let beta_q = |beta: f64| {
                let alpha = 2.0 - spread.of(beta);
                if u <= 1.0 / alpha { root.of(u * alpha) } else { root.of(1.0 / (2.0 - u * alpha)) }
            };
            let low = 0.5 * ((y1 + y2) - beta_q(1.0 + 2.0 * (y1 - lo) / delta) * delta);
            let high = 0.5 * ((y1 + y2) + beta_q(1.0 + 2.0 * (hi - y2) / delta) * delta);
            let (low, high) = (low.clamp(lo, hi), high.clamp(lo, hi));
            if rng.chance(0.5) {
                (c1[i], c2[i]) = (high, low);
            } else {
                (c1[i], c2[i]) = (low, high);
            }
        }
        (c1, c2)
    }
}

/// Polynomial mutation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolynomialMutation {
    /// Distribution index eta_m: larger makes smaller steps. Default 20.
    pub eta: f64,
    /// Probability that an offspring is mutated at all. Default 0.9 (pymoo's); 1.0 is Deb 2002's.
    pub probability: f64,
    /// Probability that one variable of a mutated offspring changes; `None` means p_m = 1 / n_vars.
    pub variable_probability: Option<f64>,
}

impl Default for PolynomialMutation {
    fn default() -> Self {
        Self { eta: 20.0, probability: 0.9, variable_probability: None }
    }
}

impl PolynomialMutation {
    pub fn mutate(&self, x: &mut [f64], bounds: &[(f64, f64)], rng: &mut RandomStream) {
        if !rng.chance(self.probability) {
            return;
        }
        let p = self.variable_probability.unwrap_or(1.0 / x.len() as f64);
        let (shape, root) = (Power::new(self.eta + 1.0), Power::new(1.0 / (self.eta + 1.0)));
        for (xi, &(lo, hi)) in x.iter_mut().zip(bounds) {
            if !rng.chance(p) || lo == hi {
                continue;
            }
            let span = hi - lo;
            let (d1, d2) = ((*xi - lo) / span, (hi - *xi) / span);
            let u = rng.unit();
            let delta_q = if u <= 0.5 {
                let v = 2.0 * u + (1.0 - 2.0 * u) * shape.of(1.0 - d1);
                root.of(v) - 1.0
            } else {
                let v = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * shape.of(1.0 - d2);
                1.0 - root.of(v)
            };
            *xi = (*xi + delta_q * span).clamp(lo, hi);
        }
    }
}
