//! Sine and cosine: fdlibm's kernels inlined, a rotation for angles near a known one, and the same in
//! lanes.

// NaN must fail every range check, hence the negated comparisons.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::lanes::L4;

/// `(sin x, cos x)`, inlined, within about 1 ulp of the correctly rounded values (tested against the
/// standard library): fdlibm's kernels (as in musl's `__sin`/`__cos`) after a Cody-Waite reduction by
/// `pi/2` in two parts (33 + 53 bits, exact products for `|x| < 2^20`). The standard `sin_cos` call (a
/// library call that also saves and restores the floating-point environment) was a third of the
/// whole-robot step; this is the same arithmetic on every machine (no FMA, no table). `|x| >= 1e5`, NaN
/// and infinities go to the standard library, through a call the compiler cannot hoist
/// ([`sin_cos_far`]).
// The constants are fdlibm's, digit for digit.
#[allow(clippy::excessive_precision)]
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if !(x.abs() < 1.0e5) {
        return sin_cos_far(x);
    }
    const TOINT: f64 = 1.5 / f64::EPSILON;
    const INV_PIO2: f64 = std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
    const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
    const S1: f64 = -1.666_666_666_666_663_243_48e-1;
    const S2: f64 = 8.333_333_333_322_489_461_24e-3;
    const S3: f64 = -1.984_126_982_985_794_931_34e-4;
    const S4: f64 = 2.755_731_370_707_006_767_89e-6;
    const S5: f64 = -2.505_076_025_340_686_341_95e-8;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    const C1: f64 = 4.166_666_666_666_660_190_37e-2;
    const C2: f64 = -1.388_888_888_887_410_957_49e-3;
    const C3: f64 = 2.480_158_728_947_672_941_78e-5;
    const C4: f64 = -2.755_731_435_139_066_330_35e-7;
    const C5: f64 = 2.087_572_321_298_174_827_90e-9;
    const C6: f64 = -1.135_964_755_778_819_482_65e-11;
    // Reduction: x = n pi/2 + (y0 + y1), |y0| <= pi/4.
    let f = (x * INV_PIO2 + TOINT) - TOINT;
    let n = f as i64;
    let r = x - f * PIO2_1;
    let w = f * PIO2_1T;
    let y0 = r - w;
    let y1 = (r - y0) - w;
    // Kernels on [-pi/4, pi/4].
    let z = y0 * y0;
    let zz = z * z;
    let v = z * y0;
    let rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    let sin = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_hz = 1.0 - hz;
    let cos = one_hz + (((1.0 - one_hz) - hz) + (z * rc - y0 * y1));
    match n & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// The standard library's `sin_cos`, for the angles [`sin_cos`] leaves to it, kept out of line. Inlined,
/// it is the `llvm.sin`/`llvm.cos` intrinsics, which LLVM may execute speculatively: it hoisted them out
/// of the breakaway decision's loop and above its "is any shaft held" test, so that every substep paid
/// three library calls (317 of the 5257 instructions of an RK4 step under callgrind) for a branch it
/// never took. A call to a function that is not inlined is never speculated.
#[cold]
#[inline(never)]
pub fn sin_cos_far(x: f64) -> (f64, f64) {
    x.sin_cos()
}

/// The largest `|x - base|` [`sin_cos_near`] rotates by; beyond it, it calls [`sin_cos`].
pub const NEAR_SPAN_RAD: f64 = 1.0 / 1024.0;

/// `(sin x, cos x)` from `(sin base, cos base)` = `sc_base` of a nearby angle, by the angle sum with
/// `delta = x - base`: `sin x = s - (s (1 - cos delta) - c sin delta)`, `cos x = c - (c (1 - cos delta) +
/// s sin delta)`, the two short series `sin delta = delta - delta^3 (1/6 - delta^2/120)` and
/// `1 - cos delta = delta^2 (1/2 - delta^2/24)` exact to far below an ulp for
/// `|delta| <= NEAR_SPAN_RAD` (the first omitted terms are `delta^7/5040` and `delta^6/720`, below
/// 1e-21). Within an ulp or two of the correctly rounded values (tested) when `sc_base` is; an RK4
/// stage's angles are within `h q'` of the step's start (5e-4 rad at 10 rad/s and 50 us). Farther (or
/// non-finite) it is [`sin_cos`]`(x)`. `delta = 0` gives `sc_base` exactly. Each `a b + c` is one fused
/// multiply-add ([`f64::mul_add`]: one rounding, 4 cycles where a product and a sum took 6 on the
/// step's dependency chain); [`sin_cos_near_lanes`] does the same operations for three chains.
#[inline(always)]
pub fn sin_cos_near(x: f64, base: f64, sc_base: (f64, f64)) -> (f64, f64) {
    let delta = x - base;
    if !(delta.abs() <= NEAR_SPAN_RAD) {
        return sin_cos(x);
    }
    let z = delta * delta;
    // Short dependency chains: the products by z and delta side by side.
    let sin_d = (-(delta * z)).mul_add((-z).mul_add(1.0 / 120.0, 1.0 / 6.0), delta);
    let one_minus_cos_d = z * (-z).mul_add(1.0 / 24.0, 0.5);
    let (s, c) = sc_base;
    (
        s - (-c).mul_add(sin_d, s * one_minus_cos_d),
        c - c.mul_add(one_minus_cos_d, s * sin_d),
    )
}

/// [`sin_cos_near`] for the three chains at once, in lanes ([`L4`]): `(sin x_i, cos x_i)` from
/// `(sin base_i, cos base_i)`, the same operations lane-wise, so the same bits as [`sin_cos_near`]
/// chain by chain. When a lane is farther
/// than [`NEAR_SPAN_RAD`] from its base (or not finite), every chain takes the per-chain
/// [`sin_cos_near`] (which calls [`sin_cos`] for that one).
#[inline(always)]
pub fn sin_cos_near_lanes(x: L4, base: L4, sin_base: L4, cos_base: L4) -> (L4, L4) {
    let delta = x - base;
    if !delta.abs_at_most(NEAR_SPAN_RAD) {
        return sin_cos_near_apart(x, base, sin_base, cos_base);
    }
    let z = delta * delta;
    // Short dependency chains: the products by z and delta side by side.
    let sin_d = (delta * z).neg_mul_add(
        z.neg_mul_add(L4::splat(1.0 / 120.0), L4::splat(1.0 / 6.0)),
        delta,
    );
    let one_minus_cos_d = z * z.neg_mul_add(L4::splat(1.0 / 24.0), L4::splat(0.5));
    (
        sin_base - cos_base.neg_mul_add(sin_d, sin_base * one_minus_cos_d),
        cos_base - cos_base.mul_add(one_minus_cos_d, sin_base * sin_d),
    )
}

/// [`sin_cos_near_lanes`] chain by chain, out of line (the rare path: a lane beyond the span).
#[cold]
#[inline(never)]
fn sin_cos_near_apart(x: L4, base: L4, sin_base: L4, cos_base: L4) -> (L4, L4) {
    let (x, base, s, c) = (x.to3(), base.to3(), sin_base.to3(), cos_base.to3());
    L4::sin_cos(&std::array::from_fn(|i| {
        sin_cos_near(x[i], base[i], (s[i], c[i]))
    }))
}
