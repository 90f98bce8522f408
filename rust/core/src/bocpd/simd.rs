//! Explicit 8-lane f64 vectors for the kernels: one AVX-512 register, two AVX2 registers, or a
//! plain array. Written out because the compiler, left alone, vectorises the loops over a
//! column *across* elements with gathers instead of using one vector per element.

use super::model::{LANES, Lanes};

/// Eight f64 lanes. Every method is `unsafe`: the caller guarantees the CPU features of the
/// implementation (checked once by `detect_simd`).
pub trait Vector: Copy {
    unsafe fn load(p: &Lanes) -> Self;
    unsafe fn store(self, p: &mut Lanes);
    unsafe fn splat(v: f64) -> Self;
    unsafe fn add(self, o: Self) -> Self;
    unsafe fn sub(self, o: Self) -> Self;
    unsafe fn mul(self, o: Self) -> Self;
    unsafe fn div(self, o: Self) -> Self;
    /// `self * b + c`.
    unsafe fn fma(self, b: Self, c: Self) -> Self;
    /// `self` with lane `lane` replaced by `v`.
    unsafe fn with_lane(self, lane: usize, v: f64) -> Self;
    /// Lane `lane` in every lane.
    unsafe fn broadcast_lane(self, lane: usize) -> Self;
    /// `self` with the lanes below `lane` taken from `old`.
    unsafe fn keep_below(self, lane: usize, old: Self) -> Self;
    /// Lane 0.
    unsafe fn first(self) -> f64;
    /// The sum of the lanes.
    unsafe fn sum(self) -> f64;
}

/// The portable fallback.
#[derive(Clone, Copy)]
pub struct Portable([f64; LANES]);

impl Portable {
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = [0.0; LANES];
        for ((r, a), b) in out.iter_mut().zip(self.0).zip(o.0) {
            *r = f(a, b);
        }
        Portable(out)
    }
}

impl Vector for Portable {
    #[inline(always)]
    unsafe fn load(p: &Lanes) -> Self {
        Portable(p.0)
    }
    #[inline(always)]
    unsafe fn store(self, p: &mut Lanes) {
        p.0 = self.0;
    }
    #[inline(always)]
    unsafe fn splat(v: f64) -> Self {
        Portable([v; LANES])
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
    #[inline(always)]
    unsafe fn div(self, o: Self) -> Self {
        self.zip(o, |a, b| a / b)
    }
    #[inline(always)]
    unsafe fn fma(self, b: Self, c: Self) -> Self {
        let mut out = [0.0; LANES];
        for (((r, a), b), c) in out.iter_mut().zip(self.0).zip(b.0).zip(c.0) {
            *r = a * b + c;
        }
        Portable(out)
    }
    #[inline(always)]
    unsafe fn with_lane(self, lane: usize, v: f64) -> Self {
        let mut out = self.0;
        out[lane] = v;
        Portable(out)
    }
    #[inline(always)]
    unsafe fn broadcast_lane(self, lane: usize) -> Self {
        Portable([self.0[lane]; LANES])
    }
    #[inline(always)]
    unsafe fn keep_below(self, lane: usize, old: Self) -> Self {
        let mut out = self.0;
        out[..lane].copy_from_slice(&old.0[..lane]);
        Portable(out)
    }
    #[inline(always)]
    unsafe fn first(self) -> f64 {
        self.0[0]
    }
    #[inline(always)]
    unsafe fn sum(self) -> f64 {
        let a = self.0;
        ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Lanes, Vector};
    use std::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub struct Avx512(__m512d);

    impl Vector for Avx512 {
        #[inline(always)]
        unsafe fn load(p: &Lanes) -> Self {
            unsafe { Avx512(_mm512_load_pd(p.0.as_ptr())) }
        }
        #[inline(always)]
        unsafe fn store(self, p: &mut Lanes) {
            unsafe { _mm512_store_pd(p.0.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        unsafe fn splat(v: f64) -> Self {
            unsafe { Avx512(_mm512_set1_pd(v)) }
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            unsafe { Avx512(_mm512_add_pd(self.0, o.0)) }
        }
        #[inline(always)]
        unsafe fn sub(self, o: Self) -> Self {
            unsafe { Avx512(_mm512_sub_pd(self.0, o.0)) }
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            unsafe { Avx512(_mm512_mul_pd(self.0, o.0)) }
        }
        #[inline(always)]
        unsafe fn div(self, o: Self) -> Self {
            unsafe { Avx512(_mm512_div_pd(self.0, o.0)) }
        }
        #[inline(always)]
        unsafe fn fma(self, b: Self, c: Self) -> Self {
            unsafe { Avx512(_mm512_fmadd_pd(self.0, b.0, c.0)) }
        }
        #[inline(always)]
        unsafe fn with_lane(self, lane: usize, v: f64) -> Self {
            unsafe { Avx512(_mm512_mask_mov_pd(self.0, 1 << lane, _mm512_set1_pd(v))) }
        }
        #[inline(always)]
        unsafe fn broadcast_lane(self, lane: usize) -> Self {
            unsafe {
                Avx512(_mm512_permutexvar_pd(
                    _mm512_set1_epi64(lane as i64),
                    self.0,
                ))
            }
        }
        #[inline(always)]
        unsafe fn keep_below(self, lane: usize, old: Self) -> Self {
            unsafe {
                Avx512(_mm512_mask_mov_pd(
                    self.0,
                    ((1u32 << lane) - 1) as u8,
                    old.0,
                ))
            }
        }
        #[inline(always)]
        unsafe fn first(self) -> f64 {
            unsafe { _mm512_cvtsd_f64(self.0) }
        }
        #[inline(always)]
        unsafe fn sum(self) -> f64 {
            // The portable order: halves, then quarters, then the pair.
            unsafe {
                let h = _mm256_add_pd(
                    _mm512_castpd512_pd256(self.0),
                    _mm512_extractf64x4_pd(self.0, 1),
                );
                let q = _mm_add_pd(_mm256_castpd256_pd128(h), _mm256_extractf128_pd(h, 1));
                _mm_cvtsd_f64(q) + _mm_cvtsd_f64(_mm_unpackhi_pd(q, q))
            }
        }
    }

    #[derive(Clone, Copy)]
    pub struct Avx2(__m256d, __m256d);

    impl Vector for Avx2 {
        #[inline(always)]
        unsafe fn load(p: &Lanes) -> Self {
            unsafe {
                let ptr = p.0.as_ptr();
                Avx2(_mm256_load_pd(ptr), _mm256_load_pd(ptr.add(4)))
            }
        }
        #[inline(always)]
        unsafe fn store(self, p: &mut Lanes) {
            unsafe {
                let ptr = p.0.as_mut_ptr();
                _mm256_store_pd(ptr, self.0);
                _mm256_store_pd(ptr.add(4), self.1);
            }
        }
        #[inline(always)]
        unsafe fn splat(v: f64) -> Self {
            unsafe { Avx2(_mm256_set1_pd(v), _mm256_set1_pd(v)) }
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_add_pd(self.0, o.0), _mm256_add_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn sub(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_sub_pd(self.0, o.0), _mm256_sub_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_mul_pd(self.0, o.0), _mm256_mul_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn div(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_div_pd(self.0, o.0), _mm256_div_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn fma(self, b: Self, c: Self) -> Self {
            unsafe {
                Avx2(
                    _mm256_fmadd_pd(self.0, b.0, c.0),
                    _mm256_fmadd_pd(self.1, b.1, c.1),
                )
            }
        }
        #[inline(always)]
        unsafe fn with_lane(self, lane: usize, v: f64) -> Self {
            let mut out = [0.0f64; 8];
            unsafe {
                _mm256_storeu_pd(out.as_mut_ptr(), self.0);
                _mm256_storeu_pd(out.as_mut_ptr().add(4), self.1);
                out[lane] = v;
                Avx2(
                    _mm256_loadu_pd(out.as_ptr()),
                    _mm256_loadu_pd(out.as_ptr().add(4)),
                )
            }
        }
        #[inline(always)]
        unsafe fn broadcast_lane(self, lane: usize) -> Self {
            unsafe {
                let half = if lane < 4 { self.0 } else { self.1 };
                let i = 2 * (lane % 4) as i32;
                let idx = _mm256_setr_epi32(i, i + 1, i, i + 1, i, i + 1, i, i + 1);
                let b = _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(half), idx));
                Avx2(b, b)
            }
        }
        #[inline(always)]
        unsafe fn keep_below(self, lane: usize, old: Self) -> Self {
            let (mut out, mut kept) = ([0.0f64; 8], [0.0f64; 8]);
            unsafe {
                _mm256_storeu_pd(out.as_mut_ptr(), self.0);
                _mm256_storeu_pd(out.as_mut_ptr().add(4), self.1);
                _mm256_storeu_pd(kept.as_mut_ptr(), old.0);
                _mm256_storeu_pd(kept.as_mut_ptr().add(4), old.1);
                out[..lane].copy_from_slice(&kept[..lane]);
                Avx2(
                    _mm256_loadu_pd(out.as_ptr()),
                    _mm256_loadu_pd(out.as_ptr().add(4)),
                )
            }
        }
        #[inline(always)]
        unsafe fn first(self) -> f64 {
            unsafe { _mm256_cvtsd_f64(self.0) }
        }
        #[inline(always)]
        unsafe fn sum(self) -> f64 {
            // The portable order: halves, then quarters, then the pair.
            unsafe {
                let h = _mm256_add_pd(self.0, self.1);
                let q = _mm_add_pd(_mm256_castpd256_pd128(h), _mm256_extractf128_pd(h, 1));
                _mm_cvtsd_f64(q) + _mm_cvtsd_f64(_mm_unpackhi_pd(q, q))
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};
