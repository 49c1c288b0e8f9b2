//! One value per SIMD lane, with element-wise arithmetic: the kernel is written on these so every
//! operation is a short loop over lanes that the compiler turns into vector instructions, the same
//! operations in every lane and every CPU variant.

use super::LANES;

type Lanes = [f64; LANES];
/// One flag per lane.
pub(super) type Mask = [bool; LANES];

/// One value per lane, with element-wise arithmetic: the kernel is written on these so every
/// operation is a short loop over lanes that the compiler turns into vector instructions.
///
/// Aligned to a cache line: a lane vector that straddles two lines costs two loads, and where the
/// stack happened to put the kernels' arrays made the same binary up to 1.5x slower from one run
/// to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(super) struct V(pub(super) Lanes);

// `flat` relies on [V; N] being N * LANES contiguous f64: no padding inside or between lanes.
const _: () = assert!(std::mem::size_of::<V>() == LANES * 8 && std::mem::align_of::<V>() == 64);

impl V {
    pub(super) const ZERO: V = V([0.0; LANES]);

    #[inline(always)]
    pub(super) fn splat(x: f64) -> V {
        V([x; LANES])
    }

    #[inline(always)]
    pub(super) fn map2(self, o: V, f: impl Fn(f64, f64) -> f64) -> V {
        V(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }

    /// self * m + a, rounded once (an IEEE fused multiply-add: the same bits on every CPU).
    #[inline(always)]
    pub(super) fn mul_add(self, m: V, a: V) -> V {
        V(std::array::from_fn(|l| self.0[l].mul_add(m.0[l], a.0[l])))
    }

    /// self * m + a with a scalar m, rounded once.
    #[inline(always)]
    pub(super) fn mul_add_s(self, m: f64, a: V) -> V {
        V(std::array::from_fn(|l| self.0[l].mul_add(m, a.0[l])))
    }

    #[inline(always)]
    pub(super) fn max(self, o: V) -> V {
        self.map2(o, f64::max)
    }

    /// The square root, correctly rounded (IEEE 754: the same bits on every CPU); NaN below 0.
    #[inline(always)]
    pub(super) fn sqrt(self) -> V {
        V(std::array::from_fn(|l| self.0[l].sqrt()))
    }

    /// `if mask { a } else { b }`, lane by lane.
    #[inline(always)]
    pub(super) fn select(mask: Mask, a: V, b: V) -> V {
        V(std::array::from_fn(|l| if mask[l] { a.0[l] } else { b.0[l] }))
    }

    /// The lanes where `f(self, o)` holds.
    #[inline(always)]
    pub(super) fn test(self, o: V, f: impl Fn(f64, f64) -> bool) -> Mask {
        std::array::from_fn(|l| f(self.0[l], o.0[l]))
    }

    /// `if a * b > 0 { self } else { 0 }`, lane by lane.
    #[inline(always)]
    pub(super) fn where_product_positive(self, a: V, b: V) -> V {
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
                V(std::array::from_fn(|l| self.0[l] $op o))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl std::ops::Neg for V {
    type Output = V;
    #[inline(always)]
    fn neg(self) -> V {
        V(std::array::from_fn(|l| -self.0[l]))
    }
}

/// Views lane values as one flat array, so element-wise loops over whole states run over
/// contiguous memory (the compiler vectorises those directly instead of gathering).
#[inline(always)]
pub(super) fn flat<const N: usize>(values: &[V; N]) -> &[f64] {
    // SAFETY: V is repr(C) over [f64; LANES] with no padding (asserted above), so [V; N] is
    // N * LANES contiguous f64, aligned for f64.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<f64>(), N * LANES) }
}

#[inline(always)]
pub(super) fn flat_mut<const N: usize>(values: &mut [V; N]) -> &mut [f64] {
    // SAFETY: as in `flat`.
    unsafe { std::slice::from_raw_parts_mut(values.as_mut_ptr().cast::<f64>(), N * LANES) }
}
