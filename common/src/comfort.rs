//! ISO 2631-1 frequency weighting Wk (vertical, seated), as the product of four analog sections
//! (band-limiting high-pass and low-pass, acceleration-velocity transition, upward step;
//! parameters of ISO 8041 via model.md section 6), and its digital form by the bilinear transform.

use std::f64::consts::{PI, SQRT_2};

/// (b, a) of an analog section b2 s^2 + b1 s + b0 over a2 s^2 + a1 s + a0, as [x2, x1, x0].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnalogSection {
    pub b: [f64; 3],
    pub a: [f64; 3],
}

/// The Wk parameters: f1 0.4, f2 100, f3 = f4 12.5 Hz, Q4 0.63, f5 2.37 Hz, Q5 0.91, f6 3.35 Hz, Q6 0.91.
pub fn wk_sections() -> [AnalogSection; 4] {
    let w = |f: f64| 2.0 * PI * f;
    let (w1, w2, w3, w4, w5, w6) = (w(0.4), w(100.0), w(12.5), w(12.5), w(2.37), w(3.35));
    let (q4, q5, q6) = (0.63, 0.91, 0.91);
    [
        // high-pass: 1 / (1 + sqrt2 w1/s + (w1/s)^2)
        AnalogSection { b: [1.0, 0.0, 0.0], a: [1.0, SQRT_2 * w1, w1 * w1] },
        // low-pass: 1 / (1 + sqrt2 s/w2 + (s/w2)^2)
        AnalogSection { b: [0.0, 0.0, w2 * w2], a: [1.0, SQRT_2 * w2, w2 * w2] },
        // acceleration-velocity transition: (1 + s/w3) / (1 + s/(Q4 w4) + (s/w4)^2)
        AnalogSection { b: [0.0, w4 * w4 / w3, w4 * w4], a: [1.0, w4 / q4, w4 * w4] },
        // upward step: (w5/w6)^2 (1 + s/(Q5 w5) + (s/w5)^2) / (1 + s/(Q6 w6) + (s/w6)^2)
        AnalogSection { b: [1.0, w5 / q5, w5 * w5], a: [1.0, w6 / q6, w6 * w6] },
    ]
}

/// |Wk(j 2 pi f)| from the analog sections.
pub fn wk_magnitude(f_hz: f64) -> f64 {
    let w = 2.0 * PI * f_hz;
    let poly = |c: [f64; 3]| {
        let (re, im) = (c[2] - c[0] * w * w, c[1] * w);
        (re * re + im * im).sqrt()
    };
    wk_sections().iter().map(|s| poly(s.b) / poly(s.a)).product()
}

/// A digital biquad, y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) x.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    pub a: [f64; 2],
}

impl Biquad {
    /// The bilinear transform s = (2/dt) (1 - z^-1) / (1 + z^-1) of an analog section.
    pub fn bilinear(s: &AnalogSection, dt_s: f64) -> Self {
        let k = 2.0 / dt_s;
        let map =
            |c: [f64; 3]| [c[0] * k * k + c[1] * k + c[2], 2.0 * (c[2] - c[0] * k * k), c[0] * k * k - c[1] * k + c[2]];
        let (b, a) = (map(s.b), map(s.a));
        Self { b: [b[0] / a[0], b[1] / a[0], b[2] / a[0]], a: [a[1] / a[0], a[2] / a[0]] }
    }
}

/// Wk as four digital biquads for a sample step `dt_s`.
pub fn wk_digital(dt_s: f64) -> [Biquad; 4] {
    wk_sections().map(|s| Biquad::bilinear(&s, dt_s))
}

/// Filters a whole signal through biquads in series (transposed direct form II).
pub fn filter(signal: &[f64], sections: &[Biquad]) -> Vec<f64> {
    let mut out = signal.to_vec();
    for s in sections {
        let (mut z1, mut z2) = (0.0, 0.0);
        for v in out.iter_mut() {
            let x = *v;
            let y = s.b[0] * x + z1;
            z1 = s.b[1] * x - s.a[0] * y + z2;
            z2 = s.b[2] * x - s.a[1] * y;
            *v = y;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// |Wk| of ISO 2631-1 Table 3 (x 1000 in the standard), as model.md lists them.
    const CHECK: [(f64, f64); 10] = [
        (0.5, 0.418),
        (1.0, 0.482),
        (2.0, 0.531),
        (4.0, 0.967),
        (5.0, 1.039),
        (8.0, 1.036),
        (10.0, 0.988),
        (16.0, 0.768),
        (31.5, 0.405),
        (80.0, 0.132),
    ];

    #[test]
    fn the_analog_weighting_matches_the_iso_table() {
        for (f, expected) in CHECK {
            let m = wk_magnitude(f);
            assert!((m - expected).abs() <= 0.0015, "|Wk({f} Hz)| = {m:.4}, table {expected}");
        }
    }

    #[test]
    fn the_digital_weighting_matches_the_table_on_sines() {
        let dt = 1e-3;
        let sections = wk_digital(dt);
        for (f, expected) in CHECK {
            // 60 s of a unit sine; amplitude from the last 20 s (past the start-up transient)
            let n = (60.0 / dt) as usize;
            let signal: Vec<f64> = (0..n).map(|i| (2.0 * PI * f * i as f64 * dt).sin()).collect();
            let out = filter(&signal, &sections);
            let tail = &out[n * 2 / 3..];
            let rms = (tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt();
            let gain = rms * SQRT_2;
            // the bilinear transform warps frequency: within 1 % to 16 Hz, 5 % at 80 Hz
            let tolerance = if f <= 16.0 { 0.01 } else { 0.05 };
            assert!(
                (gain - expected).abs() <= tolerance * expected + 0.002,
                "digital Wk at {f} Hz: {gain:.4} vs {expected}"
            );
        }
    }
}
