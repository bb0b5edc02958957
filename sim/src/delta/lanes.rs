//! [`L4`]: three per-chain values in the lanes of one 256-bit vector, with its two backends (AVX2 and FMA
//! intrinsics where they are enabled at compile time, plain arrays elsewhere: the same bits).

/// Three per-chain values in the lanes of one vector, chain `i` in lane `i` (lane 3 is padding and is
/// never read as a result): the layout the 3x3 step computes its per-chain quantities in, so that one
/// vector operation does the work of the three chains. Every operation is lane-wise IEEE arithmetic
/// (`+`, `-`, `*` and the fused [`L4::mul_add`], [`L4::neg_mul_add`], each rounded once as IEEE 754
/// defines it), so the results do not depend on how the lanes are implemented: one 256-bit instruction
/// each where AVX2 and FMA are enabled at compile time, plain arrays and [`f64::mul_add`] elsewhere
/// (a correctly rounded fused multiply-add in software where the CPU has none: slower, the same bits).
/// The cross-chain terms (the adjugate, the Gram matrix of the forearms, the cofactors) take the chains
/// in rotated order ([`L4::r1`], [`L4::r2`]), one shuffle each.
#[derive(Clone, Copy)]
pub struct L4(backend::V);

impl std::fmt::Debug for L4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.to4().fmt(f)
    }
}

impl PartialEq for L4 {
    fn eq(&self, o: &L4) -> bool {
        self.to4() == o.to4()
    }
}

impl L4 {
    /// Lanes `a`.
    #[inline(always)]
    pub fn new(a: [f64; 4]) -> L4 {
        L4(backend::new(a))
    }

    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: f64) -> L4 {
        L4(backend::splat(v))
    }

    /// Lanes `a`, padding 0.
    #[inline(always)]
    pub fn from3(a: &[f64; 3]) -> L4 {
        L4::new([a[0], a[1], a[2], 0.0])
    }

    /// The sines and the cosines of three `(sin, cos)` pairs, each in lanes (padding 0).
    #[inline(always)]
    pub fn sin_cos(sc: &[(f64, f64); 3]) -> (L4, L4) {
        (
            L4::new([sc[0].0, sc[1].0, sc[2].0, 0.0]),
            L4::new([sc[0].1, sc[1].1, sc[2].1, 0.0]),
        )
    }

    /// Lane `I`.
    #[inline(always)]
    pub fn lane<const I: usize>(self) -> f64 {
        backend::lane::<I>(self.0)
    }

    /// The three chains' lanes.
    #[inline(always)]
    pub fn to3(self) -> [f64; 3] {
        [self.lane::<0>(), self.lane::<1>(), self.lane::<2>()]
    }

    /// All four lanes.
    #[inline(always)]
    pub fn to4(self) -> [f64; 4] {
        [
            self.lane::<0>(),
            self.lane::<1>(),
            self.lane::<2>(),
            self.lane::<3>(),
        ]
    }

    /// The chains rotated by one: lane `i` holds chain `i + 1` (mod 3).
    #[inline(always)]
    pub fn r1(self) -> L4 {
        L4(backend::r1(self.0))
    }

    /// The chains rotated by two: lane `i` holds chain `i + 2` (mod 3).
    #[inline(always)]
    pub fn r2(self) -> L4 {
        L4(backend::r2(self.0))
    }

    /// Lane 0 from `a`, the others from `b`.
    #[inline(always)]
    pub fn first_from(a: L4, b: L4) -> L4 {
        L4(backend::first_from(a.0, b.0))
    }

    /// Lane-wise `if mask { a } else { b }`.
    #[inline(always)]
    pub fn select(mask: [bool; 4], a: L4, b: L4) -> L4 {
        L4(backend::select(mask, a.0, b.0))
    }

    /// `self * b + c`, fused (one rounding), lane-wise.
    #[inline(always)]
    pub fn mul_add(self, b: L4, c: L4) -> L4 {
        L4(backend::mul_add(self.0, b.0, c.0))
    }

    /// `c - self * b`, fused (one rounding), lane-wise.
    #[inline(always)]
    pub fn neg_mul_add(self, b: L4, c: L4) -> L4 {
        L4(backend::neg_mul_add(self.0, b.0, c.0))
    }

    /// Whether `|lane| <= bound` in each of lanes 0, 1 and 2 (false for NaN).
    #[inline(always)]
    pub fn abs_at_most(self, bound: f64) -> bool {
        backend::abs_at_most(self.0, bound)
    }

    /// Whether `|lane| >= bound` in each of lanes 0, 1 and 2 (false for NaN).
    #[inline(always)]
    pub fn abs_at_least(self, bound: f64) -> bool {
        backend::abs_at_least(self.0, bound)
    }
}

impl std::ops::Add for L4 {
    type Output = L4;
    #[inline(always)]
    fn add(self, o: L4) -> L4 {
        L4(backend::add(self.0, o.0))
    }
}

impl std::ops::Sub for L4 {
    type Output = L4;
    #[inline(always)]
    fn sub(self, o: L4) -> L4 {
        L4(backend::sub(self.0, o.0))
    }
}

impl std::ops::Mul for L4 {
    type Output = L4;
    #[inline(always)]
    fn mul(self, o: L4) -> L4 {
        L4(backend::mul(self.0, o.0))
    }
}

/// [`L4`]'s operations where AVX2 and FMA are enabled at compile time (`.cargo/config.toml`'s
/// `target-cpu=native` on the development machine): one 256-bit instruction each. LLVM does not
/// vectorize the plain-array form by itself (it scalarizes the arrays and finds no stores to start
/// from: the evaluation stayed scalar, 232 `vmulsd`), so the intrinsics are written out.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
mod backend {
    use std::arch::x86_64::*;

    pub(super) type V = __m256d;

    // SAFETY (every block below): each intrinsic needs AVX, AVX2 or FMA, which this module is only
    // compiled with (`cfg(target_feature = ...)` above, a compile-time property of the whole binary:
    // such a binary does not start on a CPU without them); the intrinsics take and return values, no
    // pointers.

    #[inline(always)]
    pub(super) fn new(a: [f64; 4]) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_setr_pd(a[0], a[1], a[2], a[3]) }
    }

    #[inline(always)]
    pub(super) fn splat(v: f64) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_set1_pd(v) }
    }

    #[inline(always)]
    pub(super) fn lane<const I: usize>(a: V) -> f64 {
        // SAFETY: see the module.
        unsafe {
            match I {
                0 => _mm256_cvtsd_f64(a),
                1 => _mm256_cvtsd_f64(_mm256_permute_pd::<0b0101>(a)),
                2 => _mm_cvtsd_f64(_mm256_extractf128_pd::<1>(a)),
                _ => _mm_cvtsd_f64(_mm_permute_pd::<0b01>(_mm256_extractf128_pd::<1>(a))),
            }
        }
    }

    #[inline(always)]
    pub(super) fn r1(a: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_permute4x64_pd::<0b11_00_10_01>(a) }
    }

    #[inline(always)]
    pub(super) fn r2(a: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_permute4x64_pd::<0b11_01_00_10>(a) }
    }

    #[inline(always)]
    pub(super) fn first_from(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_blend_pd::<0b0001>(b, a) }
    }

    #[inline(always)]
    pub(super) fn select(mask: [bool; 4], a: V, b: V) -> V {
        let m = |i: usize| -i64::from(mask[i]);
        // SAFETY: see the module.
        unsafe {
            let m = _mm256_castsi256_pd(_mm256_setr_epi64x(m(0), m(1), m(2), m(3)));
            _mm256_blendv_pd(b, a, m)
        }
    }

    #[inline(always)]
    pub(super) fn abs_at_most(a: V, bound: f64) -> bool {
        // SAFETY: see the module.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), a);
            let le = _mm256_cmp_pd::<_CMP_LE_OQ>(abs, _mm256_set1_pd(bound));
            _mm256_movemask_pd(le) & 0b0111 == 0b0111
        }
    }

    #[inline(always)]
    pub(super) fn abs_at_least(a: V, bound: f64) -> bool {
        // SAFETY: see the module.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), a);
            let ge = _mm256_cmp_pd::<_CMP_GE_OQ>(abs, _mm256_set1_pd(bound));
            _mm256_movemask_pd(ge) & 0b0111 == 0b0111
        }
    }

    #[inline(always)]
    pub(super) fn add(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_add_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn sub(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_sub_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn mul(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_mul_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn mul_add(a: V, b: V, c: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_fmadd_pd(a, b, c) }
    }

    #[inline(always)]
    pub(super) fn neg_mul_add(a: V, b: V, c: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_fnmadd_pd(a, b, c) }
    }
}

/// [`L4`]'s operations elsewhere: plain arrays, the same lane-wise IEEE operations (so the same bits;
/// `f64::mul_add` is the correctly rounded fused operation on every target).
#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
mod backend {
    pub(super) type V = [f64; 4];

    #[inline(always)]
    pub(super) fn new(a: [f64; 4]) -> V {
        a
    }

    #[inline(always)]
    pub(super) fn splat(v: f64) -> V {
        [v; 4]
    }

    #[inline(always)]
    pub(super) fn lane<const I: usize>(a: V) -> f64 {
        a[I]
    }

    #[inline(always)]
    pub(super) fn r1(a: V) -> V {
        [a[1], a[2], a[0], a[3]]
    }

    #[inline(always)]
    pub(super) fn r2(a: V) -> V {
        [a[2], a[0], a[1], a[3]]
    }

    #[inline(always)]
    pub(super) fn first_from(a: V, b: V) -> V {
        [a[0], b[1], b[2], b[3]]
    }

    #[inline(always)]
    pub(super) fn select(mask: [bool; 4], a: V, b: V) -> V {
        std::array::from_fn(|i| if mask[i] { a[i] } else { b[i] })
    }

    #[inline(always)]
    pub(super) fn abs_at_most(a: V, bound: f64) -> bool {
        a[0].abs() <= bound && a[1].abs() <= bound && a[2].abs() <= bound
    }

    #[inline(always)]
    pub(super) fn abs_at_least(a: V, bound: f64) -> bool {
        a[0].abs() >= bound && a[1].abs() >= bound && a[2].abs() >= bound
    }

    #[inline(always)]
    pub(super) fn add(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] + b[i])
    }

    #[inline(always)]
    pub(super) fn sub(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] - b[i])
    }

    #[inline(always)]
    pub(super) fn mul(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] * b[i])
    }

    #[inline(always)]
    pub(super) fn mul_add(a: V, b: V, c: V) -> V {
        std::array::from_fn(|i| a[i].mul_add(b[i], c[i]))
    }

    #[inline(always)]
    pub(super) fn neg_mul_add(a: V, b: V, c: V) -> V {
        std::array::from_fn(|i| (-a[i]).mul_add(b[i], c[i]))
    }
}
