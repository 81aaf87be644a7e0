//! The CPU twin's bilinear blend with AVX2 (x86_64, chosen at run time: `Simd::Avx2` in the parent
//! module): 8-bit pixels eight at a time ([`block`]), 16-bit pixels two at a time ([`pair16`]).
//!
//! For 8-bit pixels each 2x2 neighbourhood is fetched as two 8-byte words, one per row (a pixel of one
//! to four samples and its right neighbour's first bytes; bytes beyond those are discarded), by four
//! 64-bit gathers for the eight pixels, then blended with exactly the integer operations of the
//! per-pixel SSE2 path (`sse2::bilinear_u8`): 11-bit weights, the horizontal blend shifted down by 4
//! bits, the vertical one rounded off. 16-bit pixels get the portable path's f32 blend (`pixel16`),
//! the same operations in the same order, one sample per 32-bit lane. The bytes are therefore
//! identical to the other paths', and the unit tests of the parent module check it on every pixel
//! type and lens model.

use std::arch::x86_64::*;

use super::{SpanScratch, Task, WEIGHT_BITS, WEIGHT_ONE};

/// Pixels blended per call of [`block`].
pub(super) const BLOCK: usize = 8;

/// Horizontal blend of one row of the 2x2 neighbourhoods. `first` holds the 8 bytes at the source
/// offsets of pixels 0, 1, 4 and 5 (a pixel of one to four samples and its right neighbour's first
/// bytes), `second` those of pixels 2, 3, 6 and 7; `w` holds each pixel's `(1 - wx, wx)` as two 16-bit
/// weights, pixel `i` in lane `i`. Returns four vectors; vector `k` holds pixel `k` in its low half and
/// pixel `k + 4` in its high half, one sample per 32-bit lane, shifted down by 4 bits (under 2^15).
#[inline]
#[target_feature(enable = "avx2")]
fn horizontal<const C: usize>(first: __m256i, second: __m256i, w: __m256i) -> [__m256i; 4] {
    // (sample c, its right neighbour's sample c) as zero-extended 16-bit pairs for c = 0..4, from the
    // 8 bytes at `base` of each 128-bit half (bytes past a pixel's C samples give discarded lanes).
    let pairs_at = |base: i8| {
        let mut m = [-1i8; 16];
        for c in 0..4 {
            m[4 * c] = base + c as i8;
            m[4 * c + 2] = base + (c + C) as i8;
        }
        both_halves(m)
    };
    let (low, high) = (pairs_at(0), pairs_at(8));
    let pairs = [
        _mm256_shuffle_epi8(first, low),
        _mm256_shuffle_epi8(first, high),
        _mm256_shuffle_epi8(second, low),
        _mm256_shuffle_epi8(second, high),
    ];
    let weights = [
        _mm256_shuffle_epi32::<0x00>(w),
        _mm256_shuffle_epi32::<0x55>(w),
        _mm256_shuffle_epi32::<0xaa>(w),
        _mm256_shuffle_epi32::<0xff>(w),
    ];
    [0, 1, 2, 3].map(|k| _mm256_srai_epi32::<4>(_mm256_madd_epi16(pairs[k], weights[k])))
}

/// A byte shuffle (or any 16 bytes) repeated in both 128-bit halves.
#[inline]
#[target_feature(enable = "avx2")]
fn both_halves(m: [i8; 16]) -> __m256i {
    // SAFETY: reads the 16 bytes of `m`.
    unsafe { _mm256_broadcastsi128_si256(_mm_loadu_si128(m.as_ptr() as *const __m128i)) }
}

/// The 8 bytes at each of eight offsets, as two vectors of four: those of pixels 0, 1, 4, 5 and
/// those of pixels 2, 3, 6, 7 (the order [`horizontal`] takes).
///
/// # Safety
/// Every offset must be non-negative and leave 8 bytes inside the buffer at `base`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn fetch(base: *const i64, offsets: __m256i) -> (__m256i, __m256i) {
    let order = _mm256_permutevar8x32_epi32(offsets, _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7));
    // SAFETY: by the contract above.
    unsafe {
        (
            _mm256_i32gather_epi64::<1>(base, _mm256_castsi256_si128(order)),
            _mm256_i32gather_epi64::<1>(base, _mm256_extracti128_si256::<1>(order)),
        )
    }
}

/// Each lane's weight pair `(1 - w, w)` as two 16-bit halves, from fixed-point positions.
#[inline]
#[target_feature(enable = "avx2")]
fn weight_pairs(fixed: __m256i) -> __m256i {
    let w = _mm256_and_si256(fixed, _mm256_set1_epi32(WEIGHT_ONE as i32 - 1));
    let one = _mm256_set1_epi32(WEIGHT_ONE as i32);
    _mm256_or_si256(_mm256_sub_epi32(one, w), _mm256_slli_epi32::<16>(w))
}

/// Blends output pixels `i .. i + 8` of the span in `s` into `out` (`8 * C` bytes). Returns false,
/// writing nothing, when a neighbourhood lies too near the end of the frame for 4-byte fetches
/// (`Task::gather_limit`); the caller then takes those pixels one at a time.
///
/// # Safety
/// The CPU must have AVX2; `t.gather_limit` must be `Some` only when every fetch it admits lies in
/// `t.data` and every offset fits an `i32`; `i + 8 <= SPAN`.
#[inline]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn block<const C: usize>(
    t: &Task<'_>,
    s: &SpanScratch,
    i: usize,
    out: &mut [u8],
) -> bool {
    debug_assert!(out.len() == BLOCK * C && (1..=4).contains(&C));
    let Some(limit) = t.gather_limit else {
        return false;
    };
    // SAFETY (whole body): the loads read `i .. i + 8` of 64-element arrays; the gathers read 4
    // bytes at offsets at most `limit + row + C`, inside `t.data` by the contract of `gather_limit`;
    // the stores write exactly `8 * C` bytes of `out`.
    unsafe {
        let offset = _mm256_loadu_si256(s.offset.as_ptr().add(i) as *const __m256i);
        let limit = _mm256_set1_epi32(limit as i32);
        // Unsigned offset <= limit for every lane.
        let fits = _mm256_cmpeq_epi32(_mm256_max_epu32(offset, limit), limit);
        if _mm256_movemask_epi8(fits) != -1 {
            return false;
        }
        let fixed_x = _mm256_loadu_si256(s.fixed_x.as_ptr().add(i) as *const __m256i);
        let fixed_y = _mm256_loadu_si256(s.fixed_y.as_ptr().add(i) as *const __m256i);
        // The right neighbour and the row below are always fetched: on the last column (row) the
        // weight is exactly 0 (a source at most `w - 1` rounds to a whole pixel there), so what they
        // hold does not change the result, and `limit` keeps them inside the frame.
        let base = t.data.as_ptr() as *const i64;
        let (top_a, top_b) = fetch(base, offset);
        let below = _mm256_add_epi32(offset, _mm256_set1_epi32(t.src_row as i32));
        let (bottom_a, bottom_b) = fetch(base, below);
        let wx = weight_pairs(fixed_x);
        let wy = weight_pairs(fixed_y);
        let top = horizontal::<C>(top_a, top_b, wx);
        let bottom = horizontal::<C>(bottom_a, bottom_b, wx);
        let wys = [
            _mm256_shuffle_epi32::<0x00>(wy),
            _mm256_shuffle_epi32::<0x55>(wy),
            _mm256_shuffle_epi32::<0xaa>(wy),
            _mm256_shuffle_epi32::<0xff>(wy),
        ];
        let round = _mm256_set1_epi32(1 << (2 * WEIGHT_BITS - 5));
        let v = [0, 1, 2, 3].map(|k| {
            // (top, bottom) 16-bit pairs: both are non-negative and under 2^15.
            let tb = _mm256_or_si256(top[k], _mm256_slli_epi32::<16>(bottom[k]));
            let v = _mm256_add_epi32(_mm256_madd_epi16(tb, wys[k]), round);
            _mm256_srli_epi32::<{ 2 * WEIGHT_BITS as i32 - 4 }>(v)
        });
        // Back to one pixel per 32-bit lane, in order: pixels 0-3 in the low half, 4-7 in the high.
        let words01 = _mm256_packus_epi32(v[0], v[1]);
        let words23 = _mm256_packus_epi32(v[2], v[3]);
        let pixels = _mm256_packus_epi16(words01, words23);
        // Pixels without a source are 0.
        let inside =
            _mm256_cvtepu8_epi32(_mm_loadl_epi64(s.inside.as_ptr().add(i) as *const __m128i));
        let pixels = _mm256_and_si256(pixels, _mm256_cmpgt_epi32(inside, _mm256_setzero_si256()));
        let dst = out.as_mut_ptr();
        if C == 4 {
            _mm256_storeu_si256(dst as *mut __m256i, pixels);
            return true;
        }
        // Drop the bytes beyond each pixel's C samples, then close the gap between the halves.
        let mut keep = [-1i8; 16];
        for p in 0..4 {
            for c in 0..C {
                keep[p * C + c] = (4 * p + c) as i8;
            }
        }
        let keep = both_halves(keep);
        let packed = _mm256_shuffle_epi8(pixels, keep);
        let words = match C {
            1 => _mm256_setr_epi32(0, 4, 0, 0, 0, 0, 0, 0),
            2 => _mm256_setr_epi32(0, 1, 4, 5, 0, 0, 0, 0),
            _ => _mm256_setr_epi32(0, 1, 2, 4, 5, 6, 0, 0),
        };
        let packed = _mm256_permutevar8x32_epi32(packed, words);
        let low = _mm256_castsi256_si128(packed);
        match C {
            1 => _mm_storel_epi64(dst as *mut __m128i, low),
            2 => _mm_storeu_si128(dst as *mut __m128i, low),
            _ => {
                _mm_storeu_si128(dst as *mut __m128i, low);
                _mm_storel_epi64(
                    dst.add(16) as *mut __m128i,
                    _mm256_extracti128_si256::<1>(packed),
                );
            }
        }
        true
    }
}

/// Pixels blended per call of [`pair16`].
pub(super) const PAIR: usize = 2;

/// Blends output pixels `i` and `i + 1` of 16-bit samples into `out` (`2 * C` samples), one sample
/// per 32-bit lane, with exactly the portable path's f32 operations (`pixel16`): the rows' blends
/// `a (1 - wx) + b wx`, then `upper (1 - wy) + lower wy`, plus 1/2, truncated. Returns false,
/// writing nothing, when a fetch would leave the frame (`Task::gather_limit`).
///
/// # Safety
/// The CPU must have AVX2; `t.gather_limit` must be `Some` only when every fetch it admits (8 bytes
/// at the offset, at one pixel right of it, and a row below both) lies in `t.data`; `i + 2 <= SPAN`.
#[inline]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn pair16<const C: usize>(
    t: &Task<'_>,
    s: &SpanScratch,
    i: usize,
    out: &mut [u8],
) -> bool {
    debug_assert!(out.len() == PAIR * C * 2 && (1..=4).contains(&C));
    let Some(limit) = t.gather_limit else {
        return false;
    };
    let (o0, o1) = (s.offset[i] as usize, s.offset[i + 1] as usize);
    if o0 > limit || o1 > limit {
        return false;
    }
    // SAFETY (whole body): every load reads 8 bytes at most a row and a pixel (2C <= 8 bytes) past
    // an offset at most `limit`, inside `t.data` by the contract of `gather_limit`.
    unsafe {
        let data = t.data.as_ptr();
        let load = |o: usize| _mm_loadl_epi64(data.add(o) as *const __m128i);
        // Four samples of each pixel as f32 (exact), pixel i in lanes 0-3 and pixel i + 1 in 4-7.
        let samples = |a: usize, b: usize| {
            _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_unpacklo_epi64(load(a), load(b))))
        };
        let (right, row) = (2 * C, t.src_row);
        let tl = samples(o0, o1);
        let tr = samples(o0 + right, o1 + right);
        let bl = samples(o0 + row, o1 + row);
        let br = samples(o0 + row + right, o1 + row + right);
        let lanes = |a: f32, b: f32| _mm256_setr_ps(a, a, a, a, b, b, b, b);
        let (wx, wy) = (s.wx[i], s.wy[i]);
        let (wx1, wy1) = (s.wx[i + 1], s.wy[i + 1]);
        let (ix, iy) = (lanes(1.0 - wx, 1.0 - wx1), lanes(1.0 - wy, 1.0 - wy1));
        let (wx, wy) = (lanes(wx, wx1), lanes(wy, wy1));
        let upper = _mm256_add_ps(_mm256_mul_ps(tl, ix), _mm256_mul_ps(tr, wx));
        let lower = _mm256_add_ps(_mm256_mul_ps(bl, ix), _mm256_mul_ps(br, wx));
        let blend = _mm256_add_ps(_mm256_mul_ps(upper, iy), _mm256_mul_ps(lower, wy));
        let v = _mm256_cvttps_epi32(_mm256_add_ps(blend, _mm256_set1_ps(0.5)));
        // Pixels without a source are 0.
        let masks = |a: i32, b: i32| _mm256_setr_epi32(a, a, a, a, b, b, b, b);
        let keep = |inside: bool| if inside { -1 } else { 0 };
        let v = _mm256_and_si256(v, masks(keep(s.inside[i]), keep(s.inside[i + 1])));
        // Each half's four 32-bit samples to 16 bits (the values are at most 65535).
        let words = _mm256_packus_epi32(v, v);
        let mut bytes = [0u8; 16];
        _mm_storel_epi64(
            bytes.as_mut_ptr() as *mut __m128i,
            _mm256_castsi256_si128(words),
        );
        _mm_storel_epi64(
            bytes.as_mut_ptr().add(8) as *mut __m128i,
            _mm256_extracti128_si256::<1>(words),
        );
        out[..2 * C].copy_from_slice(&bytes[..2 * C]);
        out[2 * C..].copy_from_slice(&bytes[8..8 + 2 * C]);
        true
    }
}
