//! Both lane kernels (RK4, and the exact path of the linear laws) give the same bits on every
//! vector unit this CPU has (AVX-512, AVX2, portable) and in every batch position: 1,000 random
//! designs of each law and integrator, with and without the comfort metrics, peaks refined
//! between samples (dense output) included; the exact path also at dt = 2 ms and 4 ms, where
//! some designs keep sampled peaks. Workers on unlike CPUs therefore return identical results.

use common::design::{DesignSpace, SuspensionKind};
use common::simulate::cpu::{SimdVariant, current, with_variant};
use common::simulate::{Integrator, Response, Scenario, SimSettings, simulate_batch};

mod support;
use support::uniforms;

/// Every number of a response, as bits (NaN included), the count of peaks that kept their grid
/// value too.
fn bits(r: &Response) -> Vec<u64> {
    r.peaks
        .iter()
        .chain(r.sums.iter().flatten())
        .map(|v| v.to_bits())
        .chain([r.samples as u64, r.peak_fallbacks as u64])
        .collect()
}

/// One law and integrator: every variant against the portable one, then the widest in other batch
/// positions.
fn same_bits_everywhere(kind: SuspensionKind, integrator: Integrator, seed: u64) {
    same_bits_at(kind, integrator, seed, 1e-3);
}

fn same_bits_at(kind: SuspensionKind, integrator: Integrator, seed: u64, dt_s: f64) {
    let variants = SimdVariant::available();
    assert!(variants.contains(&SimdVariant::Portable));
    eprintln!("variants on this CPU: {:?}", variants.iter().map(|v| v.name()).collect::<Vec<_>>());
    let mut state = seed;
    {
        let space = DesignSpace::paper(kind);
        let designs: Vec<_> = (0..1000)
            .map(|_| {
                let u = uniforms(&mut state, space.variables().len());
                let x: Vec<f64> =
                    space.variables().iter().zip(u).map(|(v, u)| v.lower + u * (v.upper - v.lower)).collect();
                space.decode(&x)
            })
            .collect();
        for comfort in [false, true] {
            let scenario =
                Scenario { sim: SimSettings { integrator, dt_s, ..SimSettings::default() }, ..Scenario::default() };
            let prepared = scenario.prepare().expect("the default scenario").with_comfort(comfort);
            let reference: Vec<Vec<u64>> = with_variant(SimdVariant::Portable, || {
                simulate_batch(&prepared, kind, &designs).iter().map(bits).collect()
            });
            assert_eq!(reference.len(), designs.len());
            for &variant in variants.iter().filter(|v| **v != SimdVariant::Portable) {
                let got: Vec<Vec<u64>> = with_variant(variant, || {
                    assert_eq!(current(), variant, "the kernel runs the forced variant");
                    simulate_batch(&prepared, kind, &designs).iter().map(bits).collect()
                });
                let differing = got.iter().zip(&reference).filter(|(a, b)| a != b).count();
                assert_eq!(differing, 0, "{kind}, comfort {comfort}: {} differs from portable", variant.name());
            }
            // Another batch position for every design: reversed, and shifted by three lanes.
            let widest = variants[0];
            let mut shifted = designs.clone();
            shifted.reverse();
            shifted.rotate_left(3);
            let got: Vec<Vec<u64>> =
                with_variant(widest, || simulate_batch(&prepared, kind, &shifted).iter().map(bits).collect());
            let mut expected = reference.clone();
            expected.reverse();
            expected.rotate_left(3);
            assert!(got == expected, "{kind}, comfort {comfort}: a design's bits depend on its batch position");
        }
    }
}

#[test]
fn passive_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_everywhere(SuspensionKind::Passive, Integrator::Rk4, 2026);
}

#[test]
fn active_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_everywhere(SuspensionKind::Active, Integrator::Rk4, 2027);
}

#[test]
fn semi_active_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_everywhere(SuspensionKind::SemiActive, Integrator::Rk4, 2028);
}

#[test]
fn the_exact_path_of_passive_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_everywhere(SuspensionKind::Passive, Integrator::Exact, 2029);
}

#[test]
fn the_exact_path_of_active_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_everywhere(SuspensionKind::Active, Integrator::Exact, 2030);
}

#[test]
fn the_exact_path_at_coarser_steps_gives_the_same_bits_on_every_kernel_variant_and_batch_position() {
    same_bits_at(SuspensionKind::Passive, Integrator::Exact, 2031, 2e-3);
    same_bits_at(SuspensionKind::Active, Integrator::Exact, 2032, 4e-3);
}
