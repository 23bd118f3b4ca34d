//! Copies a finished row to the distribution array with non-temporal (streaming) stores.
//!
//! An ordinary store first reads the destination cache line from memory (read-for-ownership),
//! so a lattice step on a grid larger than the caches moves 108 B per cell instead of 72.
//! Streaming stores write whole lines without reading them. They only pay off when the state
//! does not fit in cache, so the solver uses them above a size threshold.

/// Copies `src` into `dst` (same length), streaming the 32-byte-aligned middle when AVX is
/// available; falls back to a plain copy elsewhere.
pub fn copy_streaming(dst: &mut [f32], src: &[f32]) {
    assert_eq!(dst.len(), src.len());
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: AVX was detected at run time.
        unsafe { copy_streaming_avx(dst, src) };
        return;
    }
    dst.copy_from_slice(src);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn copy_streaming_avx(dst: &mut [f32], src: &[f32]) {
    use std::arch::x86_64::{_mm256_loadu_ps, _mm256_stream_ps, _mm_sfence};
    let n = dst.len();
    // Elements before the first 32-byte boundary of dst.
    let head = (dst.as_ptr().align_offset(32)).min(n);
    dst[..head].copy_from_slice(&src[..head]);
    let body = (n - head) / 8 * 8;
    let (d, s) = (dst[head..].as_mut_ptr(), src[head..].as_ptr());
    let mut k = 0;
    while k < body {
        // SAFETY: k + 8 ≤ body ≤ n − head, d + k is 32-byte aligned by construction.
        unsafe { _mm256_stream_ps(d.add(k), _mm256_loadu_ps(s.add(k))) };
        k += 8;
    }
    dst[head + body..].copy_from_slice(&src[head + body..]);
    // Streaming stores are weakly ordered: fence before other threads read the row.
    _mm_sfence();
}

#[cfg(test)]
mod tests {
    #[test]
    fn copies_every_element_at_any_offset() {
        let src: Vec<f32> = (0..1000).map(|i| i as f32 * 0.5).collect();
        for off in 0..9 {
            let mut dst = vec![0.0f32; 1000 + off];
            super::copy_streaming(&mut dst[off..off + 991], &src[..991]);
            assert_eq!(&dst[off..off + 991], &src[..991]);
            assert!(dst[..off].iter().all(|&v| v == 0.0));
        }
    }
}
