//! The machine's measured peak of fused multiply-adds on one core, in the vector unit the kernels
//! run on: the yardstick `coordinator bench --part simulator` compares the kernels against.

use super::LANES;
use super::cpu::SimdVariant;
use super::lanes::V;

/// Independent chains: enough to hide an FMA's latency on every current core.
const CHAINS: usize = 16;

#[inline(always)]
fn chains(rounds: usize) -> f64 {
    let mut acc = std::hint::black_box([V::splat(1.0); CHAINS]);
    let (m, a) = std::hint::black_box((V::splat(0.999_999_9), V::splat(1e-7)));
    for _ in 0..rounds {
        macro_rules! each_chain {
            ($($i:literal)*) => { $( acc[$i] = acc[$i].mul_add(m, a); )* };
        }
        each_chain!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
    }
    // Used, so the loop is not optimised away.
    acc.iter().map(|v| v.0.iter().sum::<f64>()).sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
fn chains_avx512(rounds: usize) -> f64 {
    chains(rounds)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn chains_avx2(rounds: usize) -> f64 {
    chains(rounds)
}

/// Flop/s (an FMA counts 2) of `rounds` rounds of [`CHAINS`] independent lane FMAs on this
/// thread's variant, best of `repeat` runs.
pub fn fma_peak_flops(rounds: usize, repeat: usize) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let start = std::time::Instant::now();
        let sink = match super::cpu::current() {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a variant is only selected or forced once its features were detected.
            SimdVariant::Avx512 => unsafe { chains_avx512(rounds) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            SimdVariant::Avx2 => unsafe { chains_avx2(rounds) },
            _ => chains(rounds),
        };
        std::hint::black_box(sink);
        best = best.min(start.elapsed().as_secs_f64());
    }
    (rounds * CHAINS * LANES * 2) as f64 / best
}
