//! What the AVX2 kernels' unit tests share (`fused_avx2`, `covered_avx2`): the rule for a CPU
//! without AVX2 + FMA, and the random numbers of their sample cells.

/// Whether the AVX2 + FMA kernels can run here. Without them: panics when
/// `ROCKFLOW_REQUIRE_AVX2=1` is set (no AVX2 test may pass unrun there); elsewhere returns
/// false after writing `SKIPPED <test>` to the real stderr, which libtest does not capture,
/// so the skip shows in the test output (as `tests/common::gpu_available` does for the GPU).
pub fn avx2_fma_available() -> bool {
    let detected = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    let require = std::env::var("ROCKFLOW_REQUIRE_AVX2").ok();
    let test = std::thread::current()
        .name()
        .unwrap_or("an AVX2 test")
        .to_string();
    match avx2_rule(detected, require.as_deref()) {
        Avx2Test::Run => true,
        Avx2Test::Fail => panic!(
            "{test}: this CPU lacks AVX2 + FMA, and ROCKFLOW_REQUIRE_AVX2=1 is set, so the \
             AVX2 tests must run"
        ),
        Avx2Test::Skip => {
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr().lock(),
                "SKIPPED {test}: this CPU lacks AVX2 + FMA (ROCKFLOW_REQUIRE_AVX2=1 makes \
                 this a failure)"
            );
            false
        }
    }
}

/// What an AVX2 test does.
#[derive(Debug, PartialEq)]
enum Avx2Test {
    Run,
    Skip,
    Fail,
}

/// The rule of [`avx2_fma_available`], given whether the CPU has AVX2 + FMA and the value
/// of `ROCKFLOW_REQUIRE_AVX2`.
fn avx2_rule(detected: bool, require: Option<&str>) -> Avx2Test {
    match (detected, require == Some("1")) {
        (true, _) => Avx2Test::Run,
        (false, false) => Avx2Test::Skip,
        (false, true) => Avx2Test::Fail,
    }
}

/// Uniform numbers in [0, 1) from a xorshift64 generator started at `seed` (non-zero):
/// reproducible without a dependency.
pub fn xorshift(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Without AVX2 the tests skip, unless ROCKFLOW_REQUIRE_AVX2=1 makes that a failure; with it
/// they run whatever the variable says.
#[test]
fn a_missing_avx2_skips_unless_required() {
    for require in [None, Some("0"), Some("1")] {
        assert_eq!(avx2_rule(true, require), Avx2Test::Run);
    }
    assert_eq!(avx2_rule(false, None), Avx2Test::Skip);
    assert_eq!(avx2_rule(false, Some("0")), Avx2Test::Skip);
    assert_eq!(avx2_rule(false, Some("1")), Avx2Test::Fail);
}
