//! An ISO 8608 road has its class's displacement PSD: a Welch estimate of a generated profile,
//! averaged over bands, matches G_d(n) = G_d(n0) (n/n0)^-2 within tolerance, for every class.

use common::road::{RandomRoad, RoadProfile, RoadSampler};

/// In-place radix-2 FFT of (re, im).
fn fft(re: &mut [f64], im: &mut [f64]) {
    let n = re.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let angle = -2.0 * std::f64::consts::PI / len as f64;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (w_re, w_im) = ((angle * k as f64).cos(), (angle * k as f64).sin());
                let (a, b) = (start + k, start + k + len / 2);
                let (t_re, t_im) = (re[b] * w_re - im[b] * w_im, re[b] * w_im + im[b] * w_re);
                re[b] = re[a] - t_re;
                im[b] = im[a] - t_im;
                re[a] += t_re;
                im[a] += t_im;
            }
        }
        len <<= 1;
    }
}

/// One-sided PSD (m^3) by Welch's method with Hann windows and 50 % overlap; (n, G) pairs.
fn welch(samples: &[f64], dx: f64, segment: usize) -> Vec<(f64, f64)> {
    let window: Vec<f64> =
        (0..segment).map(|i| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * i as f64 / segment as f64).cos())).collect();
    let power: f64 = window.iter().map(|w| w * w).sum();
    let mut sum = vec![0.0; segment / 2];
    let mut count = 0;
    let mut start = 0;
    while start + segment <= samples.len() {
        let mut re: Vec<f64> = samples[start..start + segment].iter().zip(&window).map(|(s, w)| s * w).collect();
        let mut im = vec![0.0; segment];
        fft(&mut re, &mut im);
        for (k, acc) in sum.iter_mut().enumerate() {
            *acc += 2.0 * dx * (re[k] * re[k] + im[k] * im[k]) / power;
        }
        count += 1;
        start += segment / 2;
    }
    sum.iter().enumerate().map(|(k, s)| (k as f64 / (segment as f64 * dx), s / count as f64)).collect()
}

#[test]
fn generated_roads_have_the_psd_of_their_class() {
    let dx = 0.05;
    for class in ['A', 'C', 'E', 'H'] {
        let road = RoadProfile {
            random: Some(RandomRoad { harmonics: 1000, length_m: 1e4, ..RandomRoad::of_class(class, 3) }),
            ..Default::default()
        };
        let sampler = RoadSampler::new(&road);
        let samples: Vec<f64> = (0..1 << 15).map(|i| sampler.track_height(0, 10.0 + i as f64 * dx)).collect();
        let psd = welch(&samples, dx, 2048);
        let random = road.random.as_ref().unwrap();
        for (lo, hi) in [(0.05, 0.1), (0.1, 0.2), (0.2, 0.5), (0.5, 1.0), (1.0, 2.0)] {
            let bins: Vec<&(f64, f64)> = psd.iter().filter(|(n, _)| *n >= lo && *n < hi).collect();
            let measured: f64 = bins.iter().map(|(_, g)| g).sum::<f64>() / bins.len() as f64;
            let expected: f64 = bins.iter().map(|(n, _)| random.psd(*n)).sum::<f64>() / bins.len() as f64;
            let ratio = measured / expected;
            assert!(
                (0.8..1.25).contains(&ratio),
                "class {class}, band {lo}-{hi} cycles/m: measured/expected = {ratio}"
            );
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_road_on_every_run() {
    // Golden heights, fixed for every machine: the road is built from plain IEEE arithmetic and libm.
    let road = RoadProfile::iso8608("iso8608:C", 42).unwrap().unwrap();
    let sampler = RoadSampler::new(&road);
    let heights: Vec<f64> = [12.5, 60.0, 150.25].iter().map(|&x| sampler.track_height(0, x)).collect();
    let again: Vec<f64> = [12.5, 60.0, 150.25].iter().map(|&x| RoadSampler::new(&road).track_height(0, x)).collect();
    assert_eq!(heights, again);
    let bits: Vec<u64> = heights.iter().map(|h| h.to_bits()).collect();
    assert_eq!(bits, [13799283304951397798, 4555640702090286552, 13798957826884475332], "heights {heights:?}");
    assert!(heights.iter().all(|h| h.abs() < 0.2 && *h != 0.0));
}
