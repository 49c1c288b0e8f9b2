//! Independent chains of fused multiply-adds in the vector unit the kernels run on: the work
//! whose rate `coordinator bench --part simulator` times as the core's FMA peak (the clock is
//! read there, not here).
//!
//! How many chains reach the peak depends on the unit: an FMA's latency times the FMA ports,
//! in registers (AVX-512: one lane vector is one register, 32 of them; AVX2: two of 16; the
//! portable build: four SSE registers, or a call per FMA). Too few chains wait on latency, too
//! many spill to memory, so the bench tries each of [`FMA_CHAINS`] and keeps the fastest.

use super::LANES;
use super::cpu::SimdVariant;
use super::lanes::V;

/// Chain counts tried, in lane vectors (each [`LANES`] f64 wide).
pub const FMA_CHAINS: [usize; 6] = [2, 3, 4, 6, 8, 16];

#[inline(always)]
fn chains<const N: usize>(rounds: usize) -> f64 {
    let mut acc = std::hint::black_box([V::splat(1.0); N]);
    let (m, a) = std::hint::black_box((V::splat(0.999_999_9), V::splat(1e-7)));
    for _ in 0..rounds {
        for c in acc.iter_mut() {
            *c = c.mul_add(m, a);
        }
    }
    // Used, so the loop is not optimised away.
    acc.iter().map(|v| v.0.iter().sum::<f64>()).sum()
}

#[inline(always)]
fn by_count(n: usize, rounds: usize) -> f64 {
    match n {
        2 => chains::<2>(rounds),
        3 => chains::<3>(rounds),
        4 => chains::<4>(rounds),
        6 => chains::<6>(rounds),
        8 => chains::<8>(rounds),
        16 => chains::<16>(rounds),
        _ => panic!("{n} is not one of FMA_CHAINS {FMA_CHAINS:?}"),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
fn by_count_avx512(n: usize, rounds: usize) -> f64 {
    by_count(n, rounds)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn by_count_avx2(n: usize, rounds: usize) -> f64 {
    by_count(n, rounds)
}

/// Runs `rounds` rounds of `n` (one of [`FMA_CHAINS`]) independent lane FMAs on this thread's
/// variant; returns a value that depends on all of them. Time it: the work is
/// [`fma_chain_flops`] flops.
pub fn run_fma_chains(n: usize, rounds: usize) -> f64 {
    match super::cpu::current() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a variant is only selected or forced once its features were detected.
        SimdVariant::Avx512 => unsafe { by_count_avx512(n, rounds) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdVariant::Avx2 => unsafe { by_count_avx2(n, rounds) },
        _ => by_count(n, rounds),
    }
}

/// Flops of [`run_fma_chains`] (an FMA counts 2).
pub fn fma_chain_flops(n: usize, rounds: usize) -> f64 {
    (rounds * n * LANES * 2) as f64
}
